"""Algorithms on the shared trainer: each is an `Algorithm` built by its config's `build`.

The registry of names is `jaxswarm.config.ALGORITHMS` (the algorithm sections of
`TrainConfig`).
"""

from jaxswarm.algos.base import Algorithm, AlgorithmConfig, TeamBatch
from jaxswarm.algos.maddpg import MADDPGConfig, make_maddpg
from jaxswarm.algos.mfac import MFACConfig, make_mfac
from jaxswarm.algos.mfq import MFQConfig, make_mfq
from jaxswarm.algos.qmix import QMIXConfig, make_qmix
from jaxswarm.algos.smfmarl import SMFMARLConfig, make_smfmarl
from jaxswarm.algos.sqddpg import SQDDPGConfig, make_sqddpg

__all__ = [
    "Algorithm",
    "AlgorithmConfig",
    "MADDPGConfig",
    "MFACConfig",
    "MFQConfig",
    "QMIXConfig",
    "SMFMARLConfig",
    "SQDDPGConfig",
    "TeamBatch",
    "make_maddpg",
    "make_mfac",
    "make_mfq",
    "make_qmix",
    "make_smfmarl",
    "make_sqddpg",
]
