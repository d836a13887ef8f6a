"""Soak: does a long run's memory or disk use grow? A `jaxswarm train` run (default config,
1M env steps) in a child process, its resident memory (RSS, from /proc, Linux) and the size
of its run directory and checkpoints sampled every `--every` seconds.

Prints the RSS after warm-up (the end of the `--warmup-chunks`-th chunk, by when the programs
are compiled and the replay buffer's storage is allocated), at the end, its growth in between
per hour and per chunk, and the largest checkpoint folder; writes the samples as JSON and a plot.

    python experiments/soak.py --out runs/soak --json docs/soak.json --plot docs/soak.png
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import subprocess
import sys
import time

import tyro

from jaxswarm.runs.rundir import RunDir


@dataclasses.dataclass(frozen=True)
class Args:
    out: str = "runs/soak"  # the run directory (a run there is replaced: --overwrite)
    total_env_steps: int = 1_000_000
    every: float = 5.0  # seconds between samples
    warmup_chunks: int = 2
    json: str | None = None
    plot: str | None = None


def rss_mib(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except FileNotFoundError:
        return None
    return None


def du_mib(path: str) -> float:
    total = 0
    for root, _, files in os.walk(path):
        for name in files:
            try:
                total += os.path.getsize(os.path.join(root, name))
            except FileNotFoundError:  # a checkpoint being replaced
                pass
    return total / 2**20


def chunks_done(out: str) -> int:
    return len(RunDir(out).read_metrics())  # one seed: a line a chunk


def main(args: Args) -> dict:
    command = [sys.executable, "-m", "jaxswarm", "train", "--out", args.out, "--overwrite",
               "--total-env-steps", str(args.total_env_steps)]  # fmt: skip
    RunDir(args.out).delete_run()  # a run there: its chunks are not this one's
    child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0, samples = time.perf_counter(), []
    while child.poll() is None:
        rss = rss_mib(child.pid)
        if rss is not None:
            samples.append({
                "seconds": time.perf_counter() - t0,
                "rss_mib": rss,
                "chunks": chunks_done(args.out),
                "run_dir_mib": du_mib(args.out),
                "checkpoints_mib": du_mib(os.path.join(args.out, "checkpoints")),
            })  # fmt: skip
            last = samples[-1]
            print(f"{last['seconds']:7.0f} s  chunk {last['chunks']:3d}  RSS {rss:7.0f} MiB  "
                  f"checkpoints {last['checkpoints_mib']:6.1f} MiB", flush=True)  # fmt: skip
        time.sleep(args.every)
    if child.returncode:
        raise SystemExit(f"the run failed with status {child.returncode}")
    warm = next(s for s in samples if s["chunks"] >= args.warmup_chunks)
    end = [s for s in samples if s["chunks"] == samples[-1]["chunks"]][0]  # before the finish
    hours = (end["seconds"] - warm["seconds"]) / 3600
    result = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "command": " ".join(command[1:]),
        "env_steps": args.total_env_steps,
        "warm": warm,
        "end": end,
        "rss_growth_mib_per_hour": (end["rss_mib"] - warm["rss_mib"]) / hours if hours else 0,
        "rss_growth_mib_per_chunk": (end["rss_mib"] - warm["rss_mib"])
        / max(1, end["chunks"] - warm["chunks"]),
        "peak_rss_mib": max(s["rss_mib"] for s in samples),
        "max_checkpoints_mib": max(s["checkpoints_mib"] for s in samples),
        "final_run_dir_mib": du_mib(args.out),
        "samples": samples,
    }
    print(
        f"RSS after chunk {warm['chunks']}: {warm['rss_mib']:.0f} MiB; after chunk "
        f"{end['chunks']}: {end['rss_mib']:.0f} MiB; growth "
        f"{result['rss_growth_mib_per_hour']:.1f} MiB/h "
        f"({result['rss_growth_mib_per_chunk']:.2f} MiB a chunk); peak "
        f"{result['peak_rss_mib']:.0f} MiB; checkpoints at most "
        f"{result['max_checkpoints_mib']:.0f} MiB, run directory {result['final_run_dir_mib']:.0f}"
        " MiB at the end"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
    if args.plot:
        plot(result, args.plot)
    return result


def plot(result: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    samples = result["samples"]
    minutes = [s["seconds"] / 60 for s in samples]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    top.plot(minutes, [s["rss_mib"] for s in samples], label="resident memory (RSS)")
    top.axvline(result["warm"]["seconds"] / 60, color="grey", ls="--", label="end of warm-up")
    top.set_ylabel("MiB")
    top.set_title(f"Soak: jaxswarm train, default config, {result['env_steps']:,} env steps")
    top.legend()
    bottom.plot(minutes, [s["run_dir_mib"] for s in samples], label="run directory", lw=3)
    bottom.plot(minutes, [s["checkpoints_mib"] for s in samples], label="checkpoints/")
    bottom.set_xlabel("minutes")
    bottom.set_ylabel("MiB on disk")
    bottom.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main(tyro.cli(Args))
