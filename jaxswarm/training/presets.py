"""Named starting points for a training run: `jaxswarm train --preset NAME [overrides]`.

- "default": `TrainConfig()`, the settings under which SMFMARL learns the 15v15 game by
  self-play (docs/design.md, "Defaults"; what `jaxswarm train` runs without `--preset`).
- "paper": docs/model.md §2.4 as the paper gives it: the team-view Shapley critic with K = 5,
  2 updates of 256 team transitions per 512 env steps, 256-256 networks on raw observations,
  one critic, γ = 0.99, eq. 18 as written, a single frozen opponent, every episode in
  formation, and the last chunk's policy as the output. It does not learn the game on this trainer
  (docs/benchmarks.md).

Every field can still be overridden on the command line, after the preset is applied.
"""

from __future__ import annotations

from jaxswarm.algos import (
    COMAConfig,
    IPPOConfig,
    MADDPGConfig,
    MAPPOConfig,
    MFACConfig,
    MFQConfig,
    QMIXConfig,
    SMFMARLConfig,
    SQDDPGConfig,
)
from jaxswarm.training.config import (
    EnvConfig,
    ReplayConfig,
    SelectConfig,
    SelfPlayConfig,
    TrainConfig,
)

_PAPER_NETWORKS = dict(
    gamma=0.99,
    actor_hidden=(256, 256),
    critic_hidden=(256, 256),
    egocentric=False,
    num_critics=1,
    target_noise=0.0,
)
_PAPER_VALUE_NETWORKS = dict(gamma=0.99, hidden=(256, 256), egocentric=False)
_PAPER_POLICY_NETWORKS = dict(
    gamma=0.99, actor_hidden=(256, 256), critic_hidden=(256, 256), egocentric=False
)


def paper() -> TrainConfig:
    return TrainConfig(
        env=EnvConfig(advantage_range=0.0),
        replay=ReplayConfig(batch_size=256, updates_per_rollout=2),
        selfplay=SelfPlayConfig(pool=1, exploring_starts=0.0),
        select=SelectConfig(eval_episodes=64, candidates=0),
        smfmarl=SMFMARLConfig(
            critic_view="team", num_coalitions=5, head_width=64, member_weight=1.0,
            **_PAPER_NETWORKS,
        ),
        mfac=MFACConfig(**_PAPER_NETWORKS),
        maddpg=MADDPGConfig(**_PAPER_NETWORKS),
        sqddpg=SQDDPGConfig(num_coalitions=5, **_PAPER_NETWORKS),
        qmix=QMIXConfig(**_PAPER_VALUE_NETWORKS),
        mfq=MFQConfig(**_PAPER_VALUE_NETWORKS),
        coma=COMAConfig(**_PAPER_POLICY_NETWORKS),
        mappo=MAPPOConfig(**_PAPER_POLICY_NETWORKS),
        ippo=IPPOConfig(**_PAPER_POLICY_NETWORKS),
    )  # fmt: skip


PRESETS = {"default": TrainConfig, "paper": paper}


def preset(name: str) -> TrainConfig:
    """The named preset's TrainConfig (a clear ValueError for an unknown name)."""
    if name not in PRESETS:
        raise ValueError(f"--preset {name!r} is not a preset; choose from {sorted(PRESETS)}")
    return PRESETS[name]()


__all__ = ["PRESETS", "paper", "preset"]
