"""End-to-end training throughput: collection + learning as one compiled chunk.

For each variant, one chunk is compiled and run once, then timed over `--repeats` chunks
(`--chunk-env-steps` env steps each, learning on from the start). "collect only" runs the same
chunk with no updates, so the learning share is the difference. Variants: the default config,
and K (coalition samples) in `--ks`. Figures are env-steps/s of the whole program.

    python experiments/bench_train.py                  # default config, K in 1 5 10
    python experiments/bench_train.py --ks 5 --repeats 2 --out docs/bench_train.json
"""

from __future__ import annotations

import dataclasses
import json
import platform
import time

import jax
import tyro

from jaxswarm.replay import buffer_bytes
from jaxswarm.train import TrainConfig, make_train


@dataclasses.dataclass(frozen=True)
class Args:
    ks: tuple[int, ...] = (1, 5, 10)
    chunk_env_steps: int = 16_384
    repeats: int = 3
    out: str | None = None  # optional JSON file for the figures


def time_chunk(config: TrainConfig, repeats: int) -> dict:
    trainer = make_train(config)
    chunk = jax.jit(trainer.chunk)
    state = trainer.init(jax.random.key(0))
    t0 = time.perf_counter()
    state, metrics = chunk(state)
    jax.block_until_ready(metrics)
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        state, metrics = chunk(state)
        jax.block_until_ready(metrics)
        times.append(time.perf_counter() - t0)
    best = min(times)
    return {
        "env_steps_per_s": config.steps_per_chunk / best,
        "updates_per_s": config.iterations_per_chunk * config.updates_per_rollout / best,
        "chunk_s": best,
        "first_chunk_s (compile + run)": first,
        "replay_mib": buffer_bytes(state.buffer) / 2**20,
    }


def main(args: Args) -> dict:
    base = TrainConfig(chunk_env_steps=args.chunk_env_steps, warmup_env_steps=0)
    print(f"devices: {jax.devices()}; {platform.processor() or platform.machine()}")
    print(
        f"default config: {base.num_envs} envs x {base.rollout_len} steps, "
        f"{base.updates_per_rollout} updates of {base.batch_size} per rollout, "
        f"K={base.smfmarl.num_coalitions}, chunk {base.steps_per_chunk} env steps"
    )
    results = {}
    collect = time_chunk(dataclasses.replace(base, updates_per_rollout=0), args.repeats)
    results["collect only"] = collect
    print(f"collect only         {collect['env_steps_per_s']:9.0f} env-steps/s")
    for k in args.ks:
        config = dataclasses.replace(
            base, smfmarl=dataclasses.replace(base.smfmarl, num_coalitions=k)
        )
        r = time_chunk(config, args.repeats)
        collect_s = config.steps_per_chunk / collect["env_steps_per_s"]
        r["collect_share"] = collect_s / r["chunk_s"]
        r["minutes_for_4M"] = 4e6 / r["env_steps_per_s"] / 60
        results[f"K={k}"] = r
        print(
            f"collect + learn K={k:<3d} {r['env_steps_per_s']:9.0f} env-steps/s, "
            f"{r['updates_per_s']:5.1f} updates/s, collection {100 * r['collect_share']:.0f}% "
            f"of the time, 4M env steps in {r['minutes_for_4M']:.1f} min "
            f"(replay {r['replay_mib']:.0f} MiB)"
        )
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"args": dataclasses.asdict(args), "results": results}, f, indent=2)
    return results


if __name__ == "__main__":
    main(tyro.cli(Args))
