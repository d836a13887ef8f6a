"""jaxswarm: multi-UAV pursuit-evasion and Shapley mean-field MARL in JAX.

import jaxswarm
result = jaxswarm.run(jaxswarm.TrainConfig(out="runs/quick"))   # what `jaxswarm train` does
policy, params = jaxswarm.load_policy("runs/quick")
"""

from jaxswarm.config import TrainConfig, override
from jaxswarm.runner import RunResult, run

__version__ = "0.1.0"

__all__ = ["RunResult", "TrainConfig", "load_policy", "override", "run"]


def load_policy(run_dir: str, seed_index: int = 0):
    """(policy_fn, params) of a trained run directory; see `jaxswarm.checkpoint.load_policy`."""
    from jaxswarm.checkpoint import load_policy as _load

    return _load(run_dir, seed_index)
