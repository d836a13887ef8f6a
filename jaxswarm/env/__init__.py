"""The pursuit-evasion environment: pure, jit- and vmap-able JAX (docs/model.md §1)."""

from jaxswarm.env.pursuit_evasion import GLOBAL_DIM, PursuitEvasion
from jaxswarm.env.types import (
    N_OBS,
    N_OBS_ALLIES,
    TEAM_SIZE,
    EnvParams,
    EnvState,
    density_scaled,
    validate_params,
)
from jaxswarm.env.vec import VecEnv
from jaxswarm.env.wrappers import AutoReset

__all__ = [
    "AutoReset",
    "EnvParams",
    "EnvState",
    "GLOBAL_DIM",
    "N_OBS",
    "N_OBS_ALLIES",
    "TEAM_SIZE",
    "PursuitEvasion",
    "VecEnv",
    "density_scaled",
    "validate_params",
]
