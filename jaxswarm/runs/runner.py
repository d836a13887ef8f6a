"""`jaxswarm.run`: a whole training run, as `jaxswarm train` runs it.

    result = jaxswarm.run(TrainConfig(total_env_steps=400_000, out="runs/quick"))
    result.final["eval"]["random"]["win_rate"]   # what final.json holds
    policy, params = result.policy()             # the output policy, as `load_policy` gives

A run initialises (or, with `resume`, restores) the run state of every seed and records in
`sessions.jsonl` what this session runs on, then per chunk: the compiled collect-and-learn
chunk (`jaxswarm.training.train`), an evaluation against the frozen opponent and the
reference policies, the selection of candidates (`jaxswarm.training.selection`), one line per
seed in `metrics.jsonl`, and every `checkpoint_every` chunks an orbax checkpoint. At the end:
the re-selection among the kept candidates, the final evaluation of the output policy on
fresh episodes, `final.json` and `curves.png`. Every file goes through
`jaxswarm.runs.rundir`, so an interrupted run leaves no half-written file and resumes exactly
from its last checkpoint.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import time
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from jaxswarm.algos.base import CRITIC_LOSS
from jaxswarm.runs.checkpoint import Checkpointer
from jaxswarm.runs.programs import Programs, RunState, compiled, program_key
from jaxswarm.runs.rundir import FILES, RunDir
from jaxswarm.runs.tracking import Tracking, require_wandb
from jaxswarm.training import sharding
from jaxswarm.training.config import EVAL_STREAM, FINAL_STREAM, RESELECT_STREAM, TrainConfig
from jaxswarm.training.progress import listening


def _stream_keys(config: TrainConfig, offset: int) -> jax.Array:
    """One key per seed for the episodes of the stream at `offset`: the same episodes for an
    uninterrupted run and a resumed one."""
    return jax.random.split(jax.random.key(config.seed + offset), config.num_seeds)


@dataclasses.dataclass(frozen=True)
class RunResult:
    """What a run leaves: its directory's `final.json` as a dict, the final run state and the
    output policy's params (seeds on a leading axis of both)."""

    config: TrainConfig
    final: dict
    state: RunState
    policy_params: Any
    policy_fn: Callable

    def policy(self, seed_index: int = 0) -> tuple[Callable, Any]:
        """(policy_fn, params) of one seed's output policy, like `jaxswarm.load_policy`."""
        return self.policy_fn, jax.tree.map(lambda x: x[seed_index], self.policy_params)


class DivergedError(FloatingPointError):
    """A run stopped because a loss, a metric or a parameter became NaN or infinite."""


def _non_finite(config: TrainConfig, metrics: dict, params_finite: np.ndarray) -> str | None:
    """What became non-finite in a chunk ("critic_loss is nan for seed 3"), or None."""
    seeds = np.arange(config.seed, config.seed + config.num_seeds)
    for name in sorted(metrics):
        value = np.asarray(metrics[name])
        if np.issubdtype(value.dtype, np.floating) and not np.all(np.isfinite(value)):
            bad = ~np.isfinite(value)
            return f"{name} is {value[bad][0]} for seed {seeds[bad][0]}"
    if not np.all(params_finite):
        return f"the parameters are not all finite for seed {seeds[~params_finite][0]}"
    return None


def run(
    config: TrainConfig, progress: bool = True, overwrite: bool = False, track: bool = False
) -> RunResult:
    """Runs (or with `config.resume`, continues) the training run of `config` in `config.out`
    and returns its result; `progress` shows a progress bar and a summary on the terminal;
    `overwrite` deletes the run in `out` first (its `FILES`, nothing else there); `track` logs
    the metrics to Weights & Biases too (TensorBoard always: `jaxswarm.runs.tracking`).
    A later run in the same process whose config differs only in `out`, `resume`, `seed` or
    `checkpoint_every` reuses the compiled programs instead of tracing and compiling again.

    The process holds `out`'s lock (`RunDir.lock`) from before it reads the directory to the
    end. Raises RunDirInUse (a BlockingIOError) when another process holds it,
    FileExistsError when `out` already holds a run (and neither `resume` nor `overwrite` is
    on) or `overwrite` finds files of no jaxswarm run, FileNotFoundError when `resume` finds
    no run, ValueError when the run there has another config or its checkpoint does not
    match or belongs to another run, RunInterrupted (a KeyboardInterrupt naming the resume
    command) on Ctrl-C, and DivergedError when a
    chunk's metrics or the algorithm's parameters became NaN or infinite: that chunk's
    metrics line is written, its state is not checkpointed, and the run's latest checkpoint
    is the last one before it.
    """
    if overwrite and config.resume:
        raise ValueError(
            "overwrite and resume exclude each other: one replaces the run, one continues it"
        )
    if track:
        require_wandb()
    trainer, programs = compiled(program_key(config))  # builds; compiles at first call
    run_dir = RunDir(config.out)
    if sharding.is_writer() and not config.resume:
        os.makedirs(config.out, exist_ok=True)
    with run_dir.lock() if sharding.is_writer() else contextlib.nullcontext():
        open_run_dir(run_dir, config, overwrite)
        progress = progress and sharding.is_writer()
        if progress:
            print(_header(config), flush=True)
            print("compiling the training program...", flush=True)
        seeds = np.arange(config.seed, config.seed + config.num_seeds)
        state = programs.init(jax.vmap(jax.random.key)(seeds))
        ckpt = run_dir.checkpointer(keep=2, config=config)
        start, trackers = 0, None
        try:
            if config.resume and ckpt.latest_step() is not None:
                start, state = ckpt.restore(state)
                state = programs.place(state)
                if sharding.is_writer():
                    ckpt.drop_after(start)  # damaged ones passed over
            if sharding.is_writer():
                run_dir.keep_metrics(start)
                if start < config.num_chunks:  # a run extended past its end
                    run_dir.discard_final()
                run_dir.append_session(start)
                trackers = Tracking(run_dir.path, config, start, track, run_dir.run_id())
            seconds = programs.compile_chunk(state.train)
            if progress:
                print(_compiled(state, start, seconds), flush=True)
            state, reselected, seconds = _loop(
                run_dir, config, programs, ckpt, state, start, progress, trackers
            )
            ckpt.wait()
            final = _finish(run_dir, config, trainer, programs, state, reselected, seconds)
        except KeyboardInterrupt:
            ckpt.wait()
            raise RunInterrupted(config, run_dir.chunks_done(), ckpt.latest_step()) from None
        finally:
            ckpt.close()
            if trackers is not None:
                trackers.close()
        if sharding.is_writer():
            run_dir.plot_curves()
    if progress:
        print(_summary(config, final))
    return RunResult(config, final, state, programs.output(state), trainer.algo.policy)


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) stopped a run; its message says where it can be resumed from."""

    def __init__(self, config: TrainConfig, done: int, checkpoint: int | None):
        kept = f"chunk {checkpoint}'s checkpoint" if checkpoint else "no checkpoint yet"
        super().__init__(
            f"interrupted after chunk {done} of {config.num_chunks} (the run keeps {kept}); "
            f"resume with: jaxswarm train --resume --out {config.out}"
        )


def _loop(
    run_dir: RunDir,
    config: TrainConfig,
    programs: Programs,
    ckpt: Checkpointer,
    state: RunState,
    start: int,
    progress: bool,
    trackers: Tracking | None,
):
    """The chunks after `start`: train, evaluate, select, record, checkpoint. Returns the
    state, the re-selection's (scores, win rates) if it ran here, and the loop's seconds."""
    from tqdm import tqdm

    seeds, steps = config.num_seeds, config.steps_per_chunk
    bar = tqdm(
        total=config.num_chunks * steps * seeds,
        initial=start * steps * seeds,
        unit="step",
        unit_scale=True,
        dynamic_ncols=True,
        mininterval=0.2 if sys.stderr.isatty() else 10,  # a log file: a line per 10 s
        desc="env steps",
        disable=not progress,
    )
    to_bar = lambda env_steps: bar.update(max(env_steps * seeds - bar.n, 0))
    try:  # closed however the loop ends, so that an error's line starts a line of its own
        with listening(to_bar):  # each iteration's env steps, from inside the chunk
            return _chunks(run_dir, config, programs, ckpt, state, start, bar, trackers)
    finally:
        bar.close()


def _chunks(run_dir, config, programs: Programs, ckpt, state, start: int, bar, trackers):
    """`_loop`'s chunks, showing progress on `bar`."""
    seeds, steps = config.num_seeds, config.steps_per_chunk
    eval_key = jax.random.key(config.seed + EVAL_STREAM)
    reselect_keys = _stream_keys(config, RESELECT_STREAM)
    reselected = None
    t_start = time.perf_counter()
    for c in range(start, config.num_chunks):
        t0 = time.perf_counter()
        train, metrics = programs.chunk(state.train)
        state = state.replace(train=train)
        metrics = sharding.to_host(metrics)
        t_chunk = time.perf_counter() - t0
        keys = jax.random.split(jax.random.fold_in(eval_key, c), seeds)
        ev = programs.evaluate(train.algo, train.opponents, keys)
        if config.select.candidates:
            cands = programs.keep(state.candidates, train.algo, ev, c + 1)
            if config.select.candidates > 1 and c + 1 == config.num_chunks:
                # before the last checkpoint, so that it holds the re-selected order
                cands, *reselected = programs.reselect(cands, reselect_keys)
            state = state.replace(candidates=cands)
        ev = sharding.to_host(ev)
        best = sharding.to_host(state.candidates.chunk[:, 0]) if config.select.candidates else None
        if sharding.is_writer():
            records = _records(config, c + 1, t_chunk, metrics, ev, best)
            run_dir.append_metrics(records)
            trackers.log(records)
        diverged = _non_finite(config, metrics, sharding.to_host(programs.finite(train.algo)))
        if diverged:  # no checkpoint of this state: the last one written stays the latest
            ckpt.wait()
            kept = ckpt.latest_step()
            keeps = f"keeps chunk {kept}'s checkpoint in {run_dir.checkpoints}"
            keeps = keeps if kept else "has no checkpoint"
            raise DivergedError(f"chunk {c + 1}: {diverged}; the run stopped and {keeps}")
        if (c + 1) % config.checkpoint_every == 0 or c + 1 == config.num_chunks:
            ckpt.save(c + 1, state, programs.output(state))
            ckpt.wait()  # written before the next chunk, which then updates it in place
        bar.update((c + 1) * steps * seeds - bar.n)
        bar.set_postfix(
            win_pursuit=f"{float(np.mean(ev['pursuit']['win_rate'])):.2f}",
            win_random=f"{float(np.mean(ev['random']['win_rate'])):.2f}",
            critic=f"{float(np.mean(metrics[CRITIC_LOSS])):.3f}",
        )
    return state, reselected, time.perf_counter() - t_start


def _finish(run_dir, config, trainer, programs: Programs, state: RunState, reselected, seconds):
    """The final evaluation and `final.json` (its contents are returned)."""
    keys = _stream_keys(config, FINAL_STREAM)
    host = sharding.to_host
    train = state.train
    score = lambda p: _jsonable(host(programs.final(p, train.opponents, keys)))
    final = {
        "env_steps": int(host(train.env_steps)[0]),
        "updates": int(host(train.updates)[0]),
        "seconds_this_session": seconds,
        "eval_episodes": config.select.final_eval_episodes,
        "seeds": list(range(config.seed, config.seed + config.num_seeds)),
        "eval": score(programs.output(state)),
    }
    chunks, chunk_scores = host((state.candidates.chunk, state.candidates.score))
    if config.select.candidates:
        # what selection changed: the last chunk's policy on the same episodes
        final["output_chunk"] = chunks[:, 0].tolist()
        final["eval_last_policy"] = score(jax.vmap(trainer.policy)(train))
    if config.select.candidates > 1:
        if reselected is None:  # resumed after the last checkpoint: the same episodes again
            keys = _stream_keys(config, RESELECT_STREAM)
            _, *reselected = programs.reselect(state.candidates, keys)
        scores, rates = host(reselected)
        final["candidates"] = {  # per seed, in the re-selection's order
            "chunks": chunks.tolist(),
            "chunk_scores": chunk_scores.tolist(),
            "score": config.select.score,
            "reselect_episodes": config.select.final_eval_episodes,
            "reselect_scores": np.asarray(scores).tolist(),
            "reselect_win_rates": _jsonable(rates),
        }
    if sharding.is_writer():
        run_dir.write_final(final)
    return final


def open_run_dir(run_dir: RunDir, config: TrainConfig, overwrite: bool = False) -> None:
    """Creates the run directory with its config.json (deleting the run there first with
    `overwrite`), or checks the one there on resume."""
    if config.resume:
        run_dir.check_resumes(config)
    elif overwrite:
        run_dir.check_overwrite()
    elif run_dir.holds_run():
        raise FileExistsError(
            f"{config.out} already holds a run: pass --resume to continue it, --overwrite to "
            "replace it, or another --out"
        )
    sharding.barrier(f"checked {config.out}")  # every process, before process 0 writes
    if sharding.is_writer():
        if overwrite:
            run_dir.delete_run()
        run_dir.create(config, new=not config.resume)
    sharding.barrier(f"opened {config.out}")


def _records(config, chunk: int, seconds: float, metrics, ev, best) -> list[dict]:
    """One metrics.jsonl record per seed for this chunk (`best`: each seed's best-scored
    candidate's chunk, or None without candidates)."""
    records, now = [], time.strftime("%Y-%m-%dT%H:%M:%S%z")
    for i, seed in enumerate(range(config.seed, config.seed + config.num_seeds)):
        record = {"chunk": chunk, "seed": seed, "time": now, "train_seconds": seconds}
        record.update(_jsonable(_seed_slice(metrics, i)))
        for name, res in _jsonable(_seed_slice(ev, i)).items():
            record.update({f"eval_{name}_{k}": v for k, v in res.items()})
        if best is not None:
            record["best_chunk"] = int(best[i])
        records.append(record)
    return records


def _jsonable(tree) -> dict:
    return {
        k: _jsonable(v) if isinstance(v, dict) else np.asarray(v).tolist() for k, v in tree.items()
    }


def _seed_slice(tree, i: int) -> dict:
    return {k: _seed_slice(v, i) if isinstance(v, dict) else v[i] for k, v in tree.items()}


def _header(config: TrainConfig) -> str:
    return (
        f"jaxswarm train: {config.algo}, {config.num_seeds} seed(s), "
        f"{config.total_env_steps:,} env steps in {config.num_chunks} chunks of "
        f"{config.steps_per_chunk:,} ({config.collect.num_envs} envs); out {config.out}"
    )


def _compiled(state: RunState, start: int, seconds: float) -> str:
    from jaxswarm.training.replay import buffer_bytes

    mib = buffer_bytes(state.train.buffer) / 2**20
    replay = f"replay {mib:.0f} MiB" if mib else "on policy, no replay"
    done = f" in {seconds:.0f} s" if seconds else " (already)"
    return f"compiled{done}; {replay}" + (f"; resuming after chunk {start}" if start else "")


def _summary(config: TrainConfig, final: dict) -> str:
    lines = []
    if "output_chunk" in final:
        chunks = ", ".join(str(c) for c in final["output_chunk"])
        how = "re-selected" if "candidates" in final else "best-evaluated"
        lines.append(f"output policy ({how}): the policy after chunk {chunks}")
    for name in ("random", "pursuit", "opponent"):
        rates = ", ".join(f"{r:.3f}" for r in np.atleast_1d(final["eval"][name]["win_rate"]))
        lines.append(f"final win rate vs {name} ({final['eval_episodes']} episodes): {rates}")
        if "eval_last_policy" in final:
            last = np.atleast_1d(final["eval_last_policy"][name]["win_rate"])
            lines.append(
                "  the last chunk's policy instead: " + ", ".join(f"{r:.3f}" for r in last)
            )
    there = [name for name in FILES if os.path.exists(os.path.join(config.out, name))]
    lines.append(f"run directory: {config.out} ({', '.join(there)})")
    return "\n".join(lines)
