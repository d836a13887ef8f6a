"""One device, one table: env throughput up to 65,536 envs, training throughput, and the wall
time of a paper-scale run, with the device's name. Written for one GPU; it runs unchanged on
any device JAX has (`--profile tiny` checks it on a CPU: tests/test_end_to_end.py).

    python experiments/bench_gpu.py                       # on a GPU: the full profile
    python experiments/bench_gpu.py --run-env-steps 0 --out bench_gpu.json  # no 4M run
    python experiments/bench_gpu.py --profile tiny        # a CPU check of the script

- env: `VecEnv` 15v15 rollouts of 100 steps with random actions (experiments/bench_env.py)
  at each width, compiled apart, best of `--repeats`;
- train: the compiled chunk `jaxswarm train` runs (the default config, learning from the
  first iteration in the full profile) with 64 envs (the default), 256 and 1,024, best of
  `--repeats` after one compiled run; the updates per collection phase stay 16, so wider
  collection learns less per env step;
- run: `jaxswarm.run` of the same config (the 64-env chunk's) for `--run-env-steps` (the
  paper's 4M by default) into a temporary directory, evaluation, selection and checkpoints
  included: about the wall time of `jaxswarm train --total-env-steps 4000000` (which also
  warms up for 10k env steps).
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import tempfile
import time
from typing import Literal

import jax
import tyro

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_env import jaxswarm_rollout  # noqa: E402

import jaxswarm  # noqa: E402
from jaxswarm.runs.programs import compiled  # noqa: E402
from jaxswarm.training.config import TrainConfig, override  # noqa: E402

TINY = {  # the tiny profile's config: tests/tiny.py's, whose programs the tests have compiled
    "env.team_size": 2, "env.n_obs": 2, "env.n_obs_allies": 1, "collect.num_envs": 4,
    "collect.rollout_len": 4, "collect.warmup_env_steps": 32, "replay.buffer_size": 512,
    "replay.batch_size": 8, "replay.updates_per_rollout": 1, "selfplay.interval": 64,
    "selfplay.pool": 2, "select.eval_episodes": 2, "select.final_eval_episodes": 4,
    "select.candidates": 2, "smfmarl.actor_hidden": (8,), "smfmarl.critic_hidden": (8,),
    "smfmarl.head_width": 4, "smfmarl.embed_dim": 3,
}  # fmt: skip
PROFILES = {
    "full": dict(
        n=15,
        env_widths=(1_024, 4_096, 16_384, 65_536),
        env_steps=100,
        train_envs=(64, 256, 1_024),
        chunk_env_steps=TrainConfig().chunk_env_steps,
        run_env_steps=4_000_000,
        changes={"collect.warmup_env_steps": 0},  # learning from the first iteration
    ),
    "tiny": dict(  # seconds on a CPU: the script's every path, its numbers mean nothing
        n=2,
        env_widths=(8,),
        env_steps=10,
        train_envs=(4,),
        chunk_env_steps=96,
        run_env_steps=384,
        changes=TINY,
    ),
}


@dataclasses.dataclass(frozen=True)
class Args:
    profile: Literal["full", "tiny"] = "full"
    run_env_steps: int | None = None
    """env steps of the timed `jaxswarm.run` (default: the profile's, 4M for full; 0: none)."""
    repeats: int = 3
    out: str | None = None
    """optional JSON file for the table."""


def seconds(fn) -> float:
    """Wall seconds of `fn()`, until its results are computed."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    return time.perf_counter() - t0


def time_chunk(config: TrainConfig, repeats: int) -> tuple[float, float]:
    """(seconds of the first call, compilation included; best seconds of `repeats` more) of
    the chunk `jaxswarm train` runs for `config`: the runner's programs, over its seeds."""
    _, programs = compiled(config)
    state = programs.init(jax.random.split(jax.random.key(0), config.num_seeds)).train
    times = []
    for _ in range(1 + repeats):  # each chunk takes the last one's state (it donates its input)
        t0 = time.perf_counter()
        state, _ = jax.block_until_ready(programs.chunk(state))
        times.append(time.perf_counter() - t0)
    return times[0], min(times[1:])


def main(args: Args) -> list[dict]:
    p = PROFILES[args.profile]
    run_env_steps = p["run_env_steps"] if args.run_env_steps is None else args.run_env_steps
    device = jax.devices()[0]
    rows = []

    def row(part, setting, rate, unit, first):
        rows.append(dict(part=part, setting=setting, rate=rate, unit=unit, first_s=first))
        print(f"{part:5s} {setting:30s} {rate:12,.0f} {unit:11s} (first call {first:.1f} s)")

    print(f"device: {device.device_kind} ({jax.default_backend()}), jax {jax.__version__}")
    for width in p["env_widths"]:
        rollout = jaxswarm_rollout(p["n"], width, p["env_steps"])
        first = seconds(lambda: rollout(jax.random.key(0)))  # compiles
        best = min(seconds(lambda: rollout(jax.random.key(0))) for _ in range(args.repeats))
        row("env", f"{p['n']}v{p['n']}, {width:,} envs", width * p["env_steps"] / best,
            "env steps/s", first)  # fmt: skip
    # the run's config: the first training row compiles the run's own programs
    base = override(TrainConfig(), {**p["changes"], "chunk_env_steps": p["chunk_env_steps"],
                                    "total_env_steps": max(run_env_steps, 1),
                                    "collect.num_envs": p["train_envs"][0]})  # fmt: skip
    for envs in p["train_envs"]:
        config = override(base, {"collect.num_envs": envs})
        first, best = time_chunk(config, args.repeats)
        row("train", f"{config.algo}, {envs:,} envs", config.steps_per_chunk / best,
            "env steps/s", first)  # fmt: skip
    if run_env_steps:
        with tempfile.TemporaryDirectory() as out:
            config = override(base, {"total_env_steps": run_env_steps, "out": out})
            t0 = time.perf_counter()
            result = jaxswarm.run(config, progress=True)
            wall = time.perf_counter() - t0
        row("run", f"{config.algo}, {run_env_steps:,} env steps", wall, "s wall", wall)
        rows[-1]["final_win_rates"] = {
            k: float(v["win_rate"][0]) for k, v in result.final["eval"].items()
        }
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"device": device.device_kind, "backend": jax.default_backend(),
                       "profile": args.profile, "rows": rows}, f, indent=2)  # fmt: skip
    return rows


if __name__ == "__main__":
    main(tyro.cli(Args))
