"""Algorithms on the shared trainer: each is an `Algorithm` built by its config's `build`.

The registry of names is `jaxswarm.training.config.ALGORITHMS` (the algorithm sections of
`TrainConfig`).
"""

from jaxswarm.algos.base import Algorithm, AlgorithmConfig, TeamBatch
from jaxswarm.algos.coma import COMAConfig, make_coma
from jaxswarm.algos.maddpg import MADDPGConfig, make_maddpg
from jaxswarm.algos.mappo import IPPOConfig, MAPPOConfig, make_mappo
from jaxswarm.algos.mfac import MFACConfig, make_mfac
from jaxswarm.algos.mfq import MFQConfig, make_mfq
from jaxswarm.algos.qmix import QMIXConfig, make_qmix
from jaxswarm.algos.smfmarl import SMFMARLConfig, make_smfmarl
from jaxswarm.algos.sqddpg import SQDDPGConfig, make_sqddpg

__all__ = [
    "Algorithm",
    "AlgorithmConfig",
    "COMAConfig",
    "IPPOConfig",
    "MADDPGConfig",
    "MAPPOConfig",
    "MFACConfig",
    "MFQConfig",
    "QMIXConfig",
    "SMFMARLConfig",
    "SQDDPGConfig",
    "TeamBatch",
    "make_coma",
    "make_maddpg",
    "make_mappo",
    "make_mfac",
    "make_mfq",
    "make_qmix",
    "make_smfmarl",
    "make_sqddpg",
]
