"""Training throughput against device count: `jaxswarm train`'s compiled chunk (the runner's
own programs, `jaxswarm.training.sharding`) on 1, 2 and 4 devices.

Each (devices, seeds) case runs in a fresh process; on a CPU the process gets that many fake
devices (`--xla_force_host_platform_device_count`), which share the machine's cores, so the
figures say what the partitioning costs, not what more hardware gains. One seed is split data
parallel over envs, replay and batches; `--seeds` seeds (divisible by every count) are split
a device per seed group. Each case: the default 15v15 config, learning from the first
iteration, a chunk of `--chunk-env-steps` compiled and run once, then the best of
`--repeats` timed chunks.

    python experiments/bench_devices.py --out docs/bench_devices.json
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import subprocess
import sys

import tyro


@dataclasses.dataclass(frozen=True)
class Args:
    devices: tuple[int, ...] = (1, 2, 4)
    seeds: int = 4
    chunk_env_steps: int = 4_096
    repeats: int = 2
    out: str | None = None  # optional JSON file for the figures


def case(devices: int, seeds: int, chunk_env_steps: int, repeats: int) -> dict:
    """One case, in this process (which has `devices` devices)."""
    from bench_gpu import time_chunk

    from jaxswarm.training import sharding
    from jaxswarm.training.config import TrainConfig, override

    config = TrainConfig(devices=devices, num_seeds=seeds, chunk_env_steps=chunk_env_steps)
    config = override(config, {"collect.warmup_env_steps": 0})
    first, best = time_chunk(config, repeats)
    steps = config.steps_per_chunk * seeds
    return {
        "devices": devices,
        "seeds": seeds,
        "split": sharding.split(config, sharding.run_mesh(config)) or "one device",
        "env_steps_per_s": steps / best,
        "chunk_seconds": best,
        "compile_and_first_chunk_seconds": first,
    }


def main(args: Args) -> list[dict]:
    rows = []
    for seeds in (1, args.seeds):
        for devices in args.devices:
            flags = os.environ.get("XLA_FLAGS", "")
            env = dict(os.environ, XLA_FLAGS=f"{flags} --xla_force_host_platform_device_count="
                       f"{devices}".strip())  # fmt: skip
            call = f"case({devices}, {seeds}, {args.chunk_env_steps}, {args.repeats})"
            code = f"import json, bench_devices as b; print(json.dumps(b.{call}))"
            proc = subprocess.run(
                [sys.executable, "-c", code],
                cwd=os.path.dirname(os.path.abspath(__file__)),
                env=env,
                capture_output=True,
                text=True,
            )
            if proc.returncode:
                raise SystemExit(f"devices={devices} seeds={seeds}: {proc.stderr.strip()}")
            row = json.loads(proc.stdout.strip().splitlines()[-1])
            rows.append(row)
            print(
                f"{devices} device(s), {seeds} seed(s), {row['split']:>10}: "
                f"{row['env_steps_per_s']:8.0f} env steps/s "
                f"(chunk {row['chunk_seconds']:.2f} s, compile + first "
                f"{row['compile_and_first_chunk_seconds']:.0f} s)",
                flush=True,
            )
    if args.out:
        import jax

        with open(args.out, "w") as f:
            json.dump(
                {"machine": platform.processor() or platform.machine(),
                 "backend": jax.default_backend(), "jax": jax.__version__,
                 "chunk_env_steps": args.chunk_env_steps, "rows": rows},
                f, indent=2,
            )  # fmt: skip
    return rows


if __name__ == "__main__":
    main(tyro.cli(Args))
