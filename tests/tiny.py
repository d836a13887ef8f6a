"""The tiny training config the trainer, runner and CLI tests share."""

from jaxswarm.algos import SMFMARLConfig
from jaxswarm.training.config import (
    CollectConfig,
    EnvConfig,
    ReplayConfig,
    SelectConfig,
    SelfPlayConfig,
    TrainConfig,
)

NETS = dict(actor_hidden=(8,), critic_hidden=(8,))

TINY = TrainConfig(
    total_env_steps=4 * 96,
    chunk_env_steps=96,
    env=EnvConfig(team_size=2, n_obs=2, n_obs_allies=1),
    collect=CollectConfig(num_envs=4, rollout_len=4, warmup_env_steps=32),
    replay=ReplayConfig(buffer_size=512, batch_size=8, updates_per_rollout=1),
    selfplay=SelfPlayConfig(interval=64, pool=2),
    select=SelectConfig(eval_episodes=2, final_eval_episodes=4, candidates=2),
    smfmarl=SMFMARLConfig(head_width=4, embed_dim=3, **NETS),
)

# the same run as command-line flags (tests/test_cli.py)
TINY_ARGS = [
    "--total-env-steps", "384", "--chunk-env-steps", "96",
    "--env.team-size", "2", "--env.n-obs", "2", "--env.n-obs-allies", "1",
    "--collect.num-envs", "4", "--collect.rollout-len", "4", "--collect.warmup-env-steps", "32",
    "--replay.buffer-size", "512", "--replay.batch-size", "8", "--replay.updates-per-rollout", "1",
    "--selfplay.interval", "64", "--selfplay.pool", "2",
    "--select.eval-episodes", "2", "--select.final-eval-episodes", "4", "--select.candidates", "2",
    "--smfmarl.head-width", "4", "--smfmarl.embed-dim", "3",
    "--smfmarl.actor-hidden", "8", "--smfmarl.critic-hidden", "8",
]  # fmt: skip
