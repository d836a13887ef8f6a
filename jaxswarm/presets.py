"""Named starting points for a training run: `jaxswarm train --preset NAME [overrides]`.

- "paper": the dataclass defaults, SPEC §2.4 as the paper gives them (team-view Shapley critic,
  K = 5, 2 updates of 256 per 512 env steps, 256-256 networks, γ = 0.99, eq. 18 as written,
  a single frozen opponent).
- "tuned" (the CLI's default): the settings under which this project measured SMFMARL and MFAC
  learning the 15v15 game in self-play (docs/benchmarks.md, "Third round"): 16 updates of 64
  team transitions per 512 env steps, 64-64 actor and 128-128 critic, egocentric features, twin
  critics with target smoothing, γ = 0.95, the radar range in the advantage reward's last
  factor, a pool of 4 frozen opponents keeping the initial policy; SMFMARL with the agent-view
  coalition value (K = 2) with agent i's own term only (`member_weight 0`) and a member head
  of width 32 (`head_width`; a sixth off a chunk against 64, docs/benchmarks.md, "Tenth
  round"). Evaluation during training plays 32 episodes per opponent a chunk (the final
  evaluation stays at 200), and the run's output policy is the best-evaluated chunk's
  (`select_best`; the final evaluation also plays the last chunk's policy), re-selected at the
  end among the eight best chunks on 200 fresh episodes per reference policy
  (`select_candidates 8`), a chunk's score being its smallest margin over the win rates issue
  3 asks for, 0.95 against `random` and 0.60 against `pursuit` (`select_score min`,
  `select_targets 0.95 0.6`). Half the training episodes start scattered (`exploring_starts
  0.5`; docs/benchmarks.md, "Eighth round" and "Ninth round").

Every field can still be overridden on the command line, after the preset is applied.
"""

from __future__ import annotations

from jaxswarm.algos import MFACConfig, SMFMARLConfig
from jaxswarm.train import TrainConfig

_NETWORKS = dict(
    egocentric=True,
    num_critics=2,
    target_noise=0.2,
    actor_hidden=(64, 64),
    critic_hidden=(128, 128),
    gamma=0.95,
)


def tuned() -> TrainConfig:
    return TrainConfig(
        batch_size=64,
        updates_per_rollout=16,
        advantage_range=400.0,
        opponent_pool=4,
        keep_initial_opponent=True,
        eval_episodes=32,
        select_best=True,
        select_candidates=8,
        select_score="min",
        select_targets=(0.95, 0.6),
        exploring_starts=0.5,
        smfmarl=SMFMARLConfig(
            critic_view="agent",
            num_coalitions=2,
            member_weight=0.0,
            head_width=32,
            **_NETWORKS,
        ),
        mfac=MFACConfig(**_NETWORKS),
    )


PRESETS = {"paper": TrainConfig, "tuned": tuned}
DEFAULT_PRESET = "tuned"


def preset(name: str) -> TrainConfig:
    """The named preset's TrainConfig (a clear ValueError for an unknown name)."""
    if name not in PRESETS:
        raise ValueError(f"--preset {name!r} is not a preset; choose from {sorted(PRESETS)}")
    return PRESETS[name]()
