"""jaxswarm: multi-UAV pursuit-evasion and Shapley mean-field MARL in JAX.

    import jaxswarm
    result = jaxswarm.run(jaxswarm.TrainConfig(out="runs/quick"))  # what `jaxswarm train` does
    policy, params = jaxswarm.load_policy("runs/quick")

The packages are the layers, each importing only those listed before it (docs/design.md):
`env` (the game), `algos` (the learning methods), `evaluation` (policies playing policies),
`training` (the compiled self-play trainer), `runs` (a run and its directory), `analysis`
(what is read from finished runs) and `interop` (PettingZoo and JaxMARL views).
"""

from jaxswarm.algos import shapley
from jaxswarm.evaluation import policies
from jaxswarm.runs.load import load_learner, load_policy
from jaxswarm.runs.runner import RunResult, run
from jaxswarm.training.config import TrainConfig, override

__version__ = "0.1.0"

__all__ = [
    "RunResult",
    "TrainConfig",
    "load_learner",
    "load_policy",
    "override",
    "policies",
    "run",
    "shapley",
]
