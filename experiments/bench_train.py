"""End-to-end training throughput: collection + learning as one compiled chunk.

Every variant's chunk is compiled and run once first; then all are timed in `--repeats`
interleaved rounds (`--chunk-env-steps` env steps a chunk, learning on from the start), best
round each. "collect only" runs the same chunk with no updates, so the learning share is the
difference. Variants: the `--preset` config (default "default", `TrainConfig()`) with K
(coalition samples) in `--ks`, and as peers in the same run the preset with a member head of
width 64, MFAC on the same preset and the "paper" preset, and the preset's chunk vmapped over
one seed ("vmap, 1 seed": the program `jaxswarm train` runs, which vmaps over its seeds; the
other rows run one seed's chunk unbatched). Figures are env-steps/s of the whole program.

    python experiments/bench_train.py                  # the default config, K in 1 2 5 10
    python experiments/bench_train.py --ks 5 --repeats 2 --out docs/bench_train.json
"""

from __future__ import annotations

import dataclasses
import json
import platform
import time

import jax
import tyro

from jaxswarm.training.config import TrainConfig, override
from jaxswarm.training.presets import preset
from jaxswarm.training.replay import buffer_bytes
from jaxswarm.training.train import make_train

PEER_HEAD_WIDTH = 64


@dataclasses.dataclass(frozen=True)
class Args:
    preset: str = "default"
    ks: tuple[int, ...] = (1, 2, 5, 10)
    peers: bool = True  # also head width 64, MFAC on the same preset and the "paper" preset
    chunk_env_steps: int = 16_384
    repeats: int = 3
    out: str | None = None  # optional JSON file for the figures


def prepare(config: TrainConfig, vmapped: bool = False):
    """Compiles a chunk and runs it once; returns (config, chunk, state, first-run seconds).
    `vmapped`: the chunk vmapped over one seed, as `jaxswarm train` runs it."""
    trainer = make_train(config)
    run, init, key = trainer.chunk, trainer.init, jax.random.key(0)
    if vmapped:
        run, init, key = jax.vmap(run), jax.vmap(init), key[None]
    chunk = jax.jit(run)
    state = init(key)
    t0 = time.perf_counter()
    state, metrics = chunk(state)
    jax.block_until_ready(metrics)
    return [config, chunk, state, time.perf_counter() - t0]


def main(args: Args) -> dict:
    def timed(name: str) -> TrainConfig:
        """The named preset, learning from the start, in chunks of the benchmark's size."""
        changes = {"chunk_env_steps": args.chunk_env_steps, "collect.warmup_env_steps": 0}
        return override(preset(name), changes)

    base = timed(args.preset)
    print(f"devices: {jax.devices()}; {platform.processor() or platform.machine()}")
    print(
        f"preset {args.preset}: {base.collect.num_envs} envs x {base.collect.rollout_len} steps, "
        f"{base.replay.updates_per_rollout} updates of {base.replay.batch_size} per rollout, "
        f"{base.smfmarl.critic_view} view, K={base.smfmarl.num_coalitions}, "
        f"chunk {base.steps_per_chunk} env steps"
    )
    variants = {"collect only": override(base, {"replay.updates_per_rollout": 0})}
    for k in args.ks:
        variants[f"K={k}"] = override(base, {"smfmarl.num_coalitions": k})
    if args.peers:
        width = PEER_HEAD_WIDTH
        if base.smfmarl.head_width != width:
            variants[f"K={base.smfmarl.num_coalitions}, head {width}"] = override(
                base, {"smfmarl.head_width": width}
            )
        variants["MFAC"] = override(base, {"algo": "mfac"})
        variants["paper preset"] = timed("paper")
    # Compile everything first, then time in interleaved rounds (best round each), so that a
    # drifting shared CPU affects every variant alike.
    cli = f"K={base.smfmarl.num_coalitions}, vmap, 1 seed"
    variants[cli] = base
    prepared = {name: prepare(config, name == cli) for name, config in variants.items()}
    best = {name: float("inf") for name in variants}
    for _ in range(args.repeats):
        for name, entry in prepared.items():
            config, chunk, state, _ = entry
            t0 = time.perf_counter()
            state, metrics = chunk(state)
            jax.block_until_ready(metrics)
            best[name] = min(best[name], time.perf_counter() - t0)
            entry[2] = state
    results = {}
    collect_s = best["collect only"]
    for name, (config, _, state, first) in prepared.items():
        r = {
            "env_steps_per_s": config.steps_per_chunk / best[name],
            "updates_per_s": config.iterations_per_chunk
            * config.replay.updates_per_rollout
            / best[name],
            "chunk_s": best[name],
            "first_chunk_s (compile + run)": first,
            "replay_mib": buffer_bytes(state.buffer) / 2**20,
            "collect_share": collect_s / best[name],
            "minutes_for_4M": 4e6 / (config.steps_per_chunk / best[name]) / 60,
        }
        if config.replay.updates_per_rollout:
            updates = config.iterations_per_chunk * config.replay.updates_per_rollout
            r["ms_per_update"] = 1000 * (best[name] - collect_s) / updates
        results[name] = r
        print(
            f"{name:17s} {r['env_steps_per_s']:7.0f} env-steps/s, {r['updates_per_s']:5.1f} "
            f"updates/s ({r.get('ms_per_update', 0):.0f} ms each), collection "
            f"{100 * r['collect_share']:.0f}% of the time, 4M env steps in "
            f"{r['minutes_for_4M']:.1f} min, replay {r['replay_mib']:.0f} MiB"
        )
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"args": dataclasses.asdict(args), "results": results}, f, indent=2)
    return results


if __name__ == "__main__":
    main(tyro.cli(Args))
