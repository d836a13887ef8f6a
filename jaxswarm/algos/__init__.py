"""Algorithms on the shared trainer: each is an `Algorithm` built from its config."""

from jaxswarm.algos.base import Algorithm, TeamBatch
from jaxswarm.algos.mfac import MFACConfig, make_mfac
from jaxswarm.algos.smfmarl import SMFMARLConfig, make_smfmarl

# name -> (config class, builder(config, obs_dim, state_dim, team_size) -> Algorithm)
ALGORITHMS = {
    "smfmarl": (SMFMARLConfig, make_smfmarl),
    "mfac": (MFACConfig, make_mfac),
}

__all__ = [
    "ALGORITHMS",
    "Algorithm",
    "MFACConfig",
    "SMFMARLConfig",
    "TeamBatch",
    "make_mfac",
    "make_smfmarl",
]
