"""The pursuit-evasion environment: pure, jit- and vmap-able JAX (SPEC §1)."""

from jaxswarm.env.pursuit_evasion import GLOBAL_DIM, PursuitEvasion
from jaxswarm.env.types import EnvParams, EnvState, density_scaled, validate_params
from jaxswarm.env.vec import VecEnv
from jaxswarm.env.wrappers import AutoReset

__all__ = [
    "AutoReset",
    "EnvParams",
    "EnvState",
    "GLOBAL_DIM",
    "PursuitEvasion",
    "VecEnv",
    "density_scaled",
    "validate_params",
]
