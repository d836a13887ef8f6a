"""Adapters at the edge: per-agent dict views of the stacked-array environment.

- `PettingZooParallelEnv`: a PettingZoo `ParallelEnv` (NumPy in, NumPy out; needs pettingzoo).
- `JaxMARLEnv`: JaxMARL's `MultiAgentEnv` interface (pure JAX, dict-keyed, auto-reset), which
  runs under JaxMARL's wrappers such as `LogWrapper`. Needs nothing beyond jaxswarm.
"""

from jaxswarm.interop.jaxmarl_env import JaxMARLEnv, agent_names

__all__ = ["JaxMARLEnv", "PettingZooParallelEnv", "agent_names"]


def __getattr__(name):
    if name == "PettingZooParallelEnv":
        from jaxswarm.interop.pettingzoo_env import PettingZooParallelEnv

        return PettingZooParallelEnv
    raise AttributeError(name)
