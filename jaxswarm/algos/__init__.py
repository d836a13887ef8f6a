"""Algorithms on the shared trainer: each is an `Algorithm` built from its config."""

from jaxswarm.algos.base import Algorithm, TeamBatch
from jaxswarm.algos.smfmarl import SMFMARLConfig, make_smfmarl

# name -> (config class, builder(config, obs_dim, state_dim, team_size) -> Algorithm)
ALGORITHMS = {"smfmarl": (SMFMARLConfig, make_smfmarl)}

__all__ = ["ALGORITHMS", "Algorithm", "SMFMARLConfig", "TeamBatch", "make_smfmarl"]
