"""What the paper's experiment scripts share: the three profiles, training (or reusing) the
runs of a results folder, the pooled tournament and the CSV writer.

Every script takes `--profile tiny|quick|paper` and `--results DIR` (default `results/<profile>`).
Compiled programs are kept in `DIR/xla-cache` (JAX's persistent compilation cache): runs of
one algorithm share their evaluation programs, and a script run again loads what it compiled.
Runs live in `DIR/runs/<name>`: a script reuses a finished run (its `final.json` exists),
resumes an interrupted one, and trains a missing one, so the scripts of one profile share
their runs and each can also be run alone from a clean clone.

- tiny: 3v3 episodes of 40 steps, 2,000 env steps: seconds a run, to try a script (or its
  changes); its numbers mean nothing.
- quick: 5v5, 60k env steps in 10k-step chunks, two seeds vmapped (one for the ablation's
  nine runs), 40-episode pairings; each script runs in at most 20 minutes on a 2-core CPU. It
  checks the pipeline; its numbers are not the paper's experiment.
- paper: the paper's scale, 15v15 for 4M env steps (40,000 episodes of 100 steps) with every
  algorithm's defaults, three seeds vmapped, 200-episode pairings; hours per run on a CPU.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
import time
from typing import Literal

import tyro

import jaxswarm
from jaxswarm.runs.rundir import RunDir, write_text
from jaxswarm.training.config import TrainConfig, override

QUICK = {
    "total_env_steps": 60_000,
    "chunk_env_steps": 10_000,
    "num_seeds": 2,
    "env.team_size": 5,
    "env.n_obs": 3,
    "env.n_obs_allies": 2,
    "collect.num_envs": 32,
    "collect.warmup_env_steps": 5_000,
    "replay.buffer_size": 100_000,
    "selfplay.interval": 20_000,
    "select.eval_episodes": 16,
    "select.final_eval_episodes": 40,
    "select.candidates": 2,
}
TINY = {  # the quick profile, smaller still
    **QUICK,
    "total_env_steps": 2_000,
    "chunk_env_steps": 1_000,
    "env.team_size": 3,
    "env.n_obs": 2,
    "env.n_obs_allies": 1,
    "env.max_steps": 40,
    "collect.num_envs": 8,
    "collect.warmup_env_steps": 200,
    "replay.buffer_size": 4_000,
    "replay.batch_size": 16,
    "replay.updates_per_rollout": 2,
    "selfplay.interval": 500,
    "selfplay.pool": 2,
    "select.eval_episodes": 4,
    "select.final_eval_episodes": 4,
}
PROFILES = {
    "tiny": dict(settings=TINY, episodes=4, ablation_seeds=1),
    "quick": dict(settings=QUICK, episodes=40, ablation_seeds=1),
    "paper": dict(
        settings={"total_env_steps": 4_000_000, "num_seeds": 3}, episodes=200, ablation_seeds=3
    ),
}
REFERENCES = ("random", "pursuit")
# the paper's comparison (Fig. 2, 3): SMFMARL and its three baselines, each with its defaults
# but COMA, which runs its better screened variant, half the envs against the initial policy
# (docs/benchmarks.md, "Which variant the comparison runs")
ALGORITHMS = {name: (name, {}) for name in ("smfmarl", "qmix", "maddpg")}
ALGORITHMS["coma"] = ("coma", {"selfplay.pool": 2})


@dataclasses.dataclass(frozen=True)
class Args:
    """A script of `experiments/paper/`."""

    profile: Literal["tiny", "quick", "paper"] = "quick"
    """tiny: seconds, to try a script; quick: a 5v5 check of the pipeline in minutes; paper:
    the paper's 15v15 4M-step scale."""
    results: str = ""
    """results folder (default: results/<profile>); runs are kept in its runs/."""
    seed: int = 0
    """the first training seed, and the seed of the tournament's and renders' episodes."""
    jobs: int = 2
    """training runs at a time, each in its own process (compiling uses one core a run)."""

    @property
    def folder(self) -> str:
        return self.results or os.path.join("results", self.profile)

    @property
    def episodes(self) -> int:
        return PROFILES[self.profile]["episodes"]


def parse(description: str) -> Args:
    args = tyro.cli(Args, description=description)
    if args.jobs < 1:
        raise SystemExit(f"--jobs must be >= 1, got {args.jobs}")
    use_cache(cache_dir(args))
    return args


def cache_dir(args: Args) -> str:
    return os.path.abspath(os.path.join(args.folder, "xla-cache"))


def use_cache(path: str) -> None:
    """JAX's persistent compilation cache in `path` (this process and its workers)."""
    import jax

    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def run_config(args: Args, name: str, algo: str, changes: dict | None = None) -> TrainConfig:
    """The config of run `name`: the profile's settings, then the variant's `changes`."""
    out = os.path.join(args.folder, "runs", name)
    settings = {**PROFILES[args.profile]["settings"], "seed": args.seed, "out": out, "algo": algo}
    return override(TrainConfig(), {**settings, **(changes or {})})


def _train_one(config: TrainConfig) -> float:
    """One run in a worker process (silent: the parent reports progress); its seconds."""
    start = time.perf_counter()
    jaxswarm.run(config, progress=False)
    return time.perf_counter() - start


def _chunks_done(run_dir: str) -> int:
    return RunDir(run_dir).chunks_done()


def train(args: Args, variants: dict[str, tuple[str, dict]]) -> dict[str, str]:
    """Trains each variant {name: (algo, changes)} that the results folder lacks (resuming an
    interrupted one), `args.jobs` runs at a time in worker processes, and returns {name: run
    directory}. Prints every run's chunks done every 30 seconds."""
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from multiprocessing import get_context

    dirs, todo = {}, {}
    for name, (algo, changes) in variants.items():
        config = run_config(args, name, algo, changes)
        dirs[name] = config.out
        if RunDir(config.out).finished():
            print(f"{name}: reusing {config.out}", flush=True)
            continue
        resume = RunDir(config.out).is_run()
        todo[name] = dataclasses.replace(config, resume=resume)
        print(f"{name}: {'resuming' if resume else 'training'} in {config.out}", flush=True)
    if not todo:
        return dirs
    start = time.perf_counter()
    workers = ProcessPoolExecutor(
        args.jobs, get_context("spawn"), initializer=use_cache, initargs=(cache_dir(args),)
    )
    with workers as pool:
        running = {pool.submit(_train_one, config): name for name, config in todo.items()}
        while running:
            finished, _ = wait(running, timeout=30, return_when=FIRST_COMPLETED)
            for future in finished:
                name = running.pop(future)
                print(f"{name}: done in {future.result():.0f} s", flush=True)
            elapsed = time.perf_counter() - start
            steps = {n: c.num_chunks * c.steps_per_chunk * c.num_seeds for n, c in todo.items()}
            done_steps = sum(
                steps[n] if n not in running.values()
                else _chunks_done(c.out) * c.steps_per_chunk * c.num_seeds
                for n, c in todo.items()
            )  # fmt: skip
            rate = done_steps / elapsed
            eta = f", ETA {(sum(steps.values()) - done_steps) / rate:.0f} s" if rate > 0 else ""
            chunks = ", ".join(
                f"{n} {_chunks_done(todo[n].out)}/{todo[n].num_chunks}" for n in running.values()
            )
            print(
                f"[{elapsed:.0f} s] {len(todo) - len(running)}/{len(todo)} runs done, "
                f"{done_steps:,} of {sum(steps.values()):,} env steps, {rate:.0f} steps/s{eta}"
                + (f"; chunks {chunks}" if chunks else ""),
                flush=True,
            )
    return dirs


def pooled_tournament(args: Args, dirs: dict[str, str], out: str) -> list[dict]:
    """Every seed of every run against every other and the reference policies
    (`jaxswarm tournament`, in `out/`), then each pair of runs' results pooled over their
    seeds: one row per ordered pair of entrants (runs by name, and the references), with the
    Wilson interval of the pooled win rate. Writes `out/pooled.csv`, `.md` and `.png` and
    prints the first run's results against each other entrant."""
    from jaxswarm.analysis import tournament
    from jaxswarm.evaluation.evaluate import wilson_interval

    cfg = tournament.TournamentConfig(
        runs=tuple(dirs.values()), episodes=args.episodes, references=REFERENCES,
        seed=args.seed, out=out,
    )  # fmt: skip
    rows = tournament.tournament(cfg)
    group = {}  # entrant -> run name (every seed of a run is one group)
    for entrant in {r["first"] for r in rows}:
        base = os.path.basename(entrant.split("/seed")[0]) if "/seed" in entrant else entrant
        group[entrant] = base
    names = [*dirs, *REFERENCES]
    pooled = {}
    for r in rows:
        a, b = group[r["first"]], group[r["second"]]
        if a == b:
            continue
        total = pooled.setdefault((a, b), {"episodes": 0, "wins": 0, "losses": 0, "draws": 0})
        for field in total:
            total[field] += r[field]
    out_rows = []
    for a in names:
        for b in names:
            if a == b:
                continue
            t = pooled[(a, b)]
            low, high = wilson_interval(t["wins"], t["episodes"])
            out_rows.append({
                "first": a, "second": b, **t, "win_rate": t["wins"] / t["episodes"],
                "win_rate_low": low, "win_rate_high": high,
            })  # fmt: skip
    write_csv(os.path.join(out, "pooled.csv"), out_rows)
    summary = tournament.markdown(out_rows, names)
    write_text(os.path.join(out, "pooled.md"), summary)
    tournament.plot(out_rows, names, os.path.join(out, "pooled.png"))
    print("pooled over seeds:\n" + summary)
    for r in out_rows:
        if r["first"] == names[0]:
            print(
                f"{names[0]} against {r['second']}: {r['wins']} / {r['losses']} / {r['draws']} "
                f"of {r['episodes']}, win rate {r['win_rate']:.3f} ({r['win_rate_low']:.2f}-"
                f"{r['win_rate_high']:.2f}), loss rate {r['losses'] / r['episodes']:.3f}"
            )
    done([os.path.join(out, f"pooled.{ext}") for ext in ("png", "csv", "md")])
    return out_rows


def write_csv(path: str, rows: list[dict]) -> None:
    table = io.StringIO()
    writer = csv.DictWriter(table, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    write_text(path, table.getvalue())


def metrics(run_dir: str) -> list[dict]:
    return RunDir(run_dir).read_metrics()


def done(paths: list[str]) -> None:
    print("wrote:\n" + "\n".join(f"  {p}" for p in paths))


def engagement(args: Args, red_run: str, blue_run: str):
    """(env, params, trajectory) of one episode, seed `args.seed`, of the first seed's output
    policy of `red_run` (red) against `blue_run`'s (blue), both greedy, formation start."""
    import jax

    from jaxswarm.analysis.tournament import load_game
    from jaxswarm.evaluation.rollout import play_episode

    env, params, _ = load_game((red_run, blue_run))
    red, blue = (jaxswarm.load_policy(run) for run in (red_run, blue_run))
    traj = jax.jit(lambda key: play_episode(env, params, red, blue, key))(jax.random.key(args.seed))
    return env, params, jax.device_get(traj)


OUTCOME = {0: "red won", 1: "blue won", -1: "draw", -2: "not over"}


def trajectory_rows(env, traj, steps) -> list[dict]:
    """One row per (step, UAV): camp, position, heading, alive, and whether it caught (Γ = 2)."""
    rows = []
    for t in steps:
        for i in range(env.n_agents):
            caught = t > 0 and bool((traj.locks[t - 1, i] == 2).any())
            rows.append({
                "step": int(t), "uav": i, "camp": "red" if i < env.n_red else "blue",
                "x": float(traj.states.pos[t, i, 0]), "y": float(traj.states.pos[t, i, 1]),
                "heading": float(traj.states.heading[t, i]),
                "alive": bool(traj.states.alive[t, i]), "caught_this_step": caught,
            })  # fmt: skip
    return rows
