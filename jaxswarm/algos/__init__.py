"""Algorithms on the shared trainer: each is an `Algorithm` built by its config's `build`.

The registry of names is `jaxswarm.config.ALGORITHMS` (the algorithm sections of
`TrainConfig`).
"""

from jaxswarm.algos.base import Algorithm, AlgorithmConfig, TeamBatch
from jaxswarm.algos.maddpg import MADDPGConfig, make_maddpg
from jaxswarm.algos.mfac import MFACConfig, make_mfac
from jaxswarm.algos.smfmarl import SMFMARLConfig, make_smfmarl
from jaxswarm.algos.sqddpg import SQDDPGConfig, make_sqddpg

__all__ = [
    "Algorithm",
    "AlgorithmConfig",
    "MADDPGConfig",
    "MFACConfig",
    "SMFMARLConfig",
    "SQDDPGConfig",
    "TeamBatch",
    "make_maddpg",
    "make_mfac",
    "make_smfmarl",
    "make_sqddpg",
]
