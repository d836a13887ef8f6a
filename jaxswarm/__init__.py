"""jaxswarm: multi-UAV pursuit-evasion and Shapley mean-field MARL in JAX."""

__version__ = "0.1.0"

__all__ = ["load_policy"]


def load_policy(run_dir: str, seed_index: int = 0):
    """(policy_fn, params) of a trained run directory; see `jaxswarm.checkpoint.load_policy`."""
    from jaxswarm.checkpoint import load_policy as _load

    return _load(run_dir, seed_index)
