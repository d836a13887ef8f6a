"""`jaxswarm.run`: a whole training run, as `jaxswarm train` runs it.

    result = jaxswarm.run(TrainConfig(total_env_steps=400_000, out="runs/quick"))
    result.final["eval"]["random"]["win_rate"]   # what final.json holds
    policy, params = result.policy()             # the output policy, as `load_policy` gives

A run initialises (or, with `resume`, restores) the train state of every seed and appends to
`sessions.jsonl` what this session runs on (`session_record`), then per chunk:
the compiled collect-and-learn chunk (`jaxswarm.train`), an evaluation against the frozen
opponent and the reference policies, the selection of candidates (`jaxswarm.selection`), one
line per seed in `metrics.jsonl`, and every `checkpoint_every` chunks an orbax checkpoint. At
the end: the re-selection among the kept candidates, the final evaluation of the output policy
on fresh episodes, `final.json` and `curves.png`. This module does the run's file I/O; every
file is written atomically or appended line by line, so an interrupted run leaves no
half-written file and resumes exactly from its last checkpoint.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm import opponents, selection, sharding
from jaxswarm.checkpoint import Checkpointer
from jaxswarm.config import TrainConfig, config_from_dict, config_to_dict
from jaxswarm.evaluate import make_evaluate
from jaxswarm.train import Trainer, TrainState, make_train

FILES = (
    "config.json",
    "sessions.jsonl",
    "metrics.jsonl",
    "curves.png",
    "final.json",
    "checkpoints/",
)
PACKAGES = ("jax", "jaxlib", "flax", "optax", "chex", "distrax", "flashbax", "orbax-checkpoint")
FINAL_STREAM, RESELECT_STREAM = 20_000, 30_000  # seed offsets of the end-of-run episodes


def _stream_keys(config: TrainConfig, offset: int) -> jax.Array:
    """One key per seed for the episodes of the stream at `offset`: the same episodes for an
    uninterrupted run and a resumed one."""
    return jax.random.split(jax.random.key(config.seed + offset), config.num_seeds)


@dataclasses.dataclass(frozen=True)
class RunResult:
    """What a run leaves: its directory's `final.json` as a dict, the final train state and
    the output policy's params (seeds on a leading axis of both)."""

    config: TrainConfig
    final: dict
    state: TrainState
    policy_params: Any
    policy_fn: Callable

    def policy(self, seed_index: int = 0) -> tuple[Callable, Any]:
        """(policy_fn, params) of one seed's output policy, like `jaxswarm.load_policy`."""
        return self.policy_fn, jax.tree.map(lambda x: x[seed_index], self.policy_params)


class _Programs:
    """The compiled functions of a run, each vmapped over seeds; with a `mesh`, the train
    state is split over it (`jaxswarm.sharding`)."""

    def __init__(self, trainer: Trainer, mesh: jax.sharding.Mesh | None = None):
        config, algo = trainer.config, trainer.algo
        how = config.select.score
        ev = lambda n: make_evaluate(trainer.env, trainer.params, algo.policy, n)
        evaluate, final = ev(config.select.eval_episodes), ev(config.select.final_eval_episodes)
        init, chunk = jax.vmap(trainer.init), jax.vmap(trainer.chunk)
        self.place = lambda state: state  # a restored state onto the devices
        # A chunk updates its input state in place (donated): one train state in memory, not
        # two. XLA copies a state something else still reads (a checkpoint being written).
        if mesh is None:
            self.init, self.chunk = jax.jit(init), jax.jit(chunk, donate_argnums=0)
        else:
            sharding.check_divides(config, mesh, algo.on_policy)
            keys = jax.eval_shape(lambda: jax.random.split(jax.random.key(0), config.num_seeds))
            shard = sharding.split(config, mesh)
            placed = sharding.state_shardings(jax.eval_shape(init, keys), mesh, shard)
            self.init = jax.jit(init, out_shardings=placed)
            self.chunk = jax.jit(
                chunk, in_shardings=(placed,), out_shardings=(placed, None), donate_argnums=0
            )
            self.place = lambda state: sharding.put(state, placed)
        self.finite = jax.jit(jax.vmap(_all_finite))  # per seed: every float in the algo state
        self.evaluate = jax.jit(
            jax.vmap(
                lambda a, pool, key: evaluate(algo.policy_params(a), opponents.latest(pool), key)
            )
        )
        self.final = jax.jit(jax.vmap(lambda p, pool, key: final(p, opponents.latest(pool), key)))

        def keep(cands, algo_state, ev, chunk):
            value = selection.score(selection.reference_win_rates(ev), how)
            return selection.keep(cands, algo.policy_params(algo_state), value, chunk)

        self.keep = jax.jit(jax.vmap(keep, in_axes=(0, 0, 0, None)))
        reselect = selection.make_reselect(
            trainer.env, trainer.params, algo.policy, how, config.select.final_eval_episodes
        )
        self.reselect = jax.jit(jax.vmap(reselect))
        if config.select.candidates == 0:
            self.output = jax.vmap(trainer.policy)
        else:
            self.output = jax.vmap(lambda ts: selection.best(ts.candidates))


class DivergedError(FloatingPointError):
    """A run stopped because a loss, a metric or a parameter became NaN or infinite."""


def _all_finite(tree) -> jax.Array:
    finite = jnp.array(True)
    for x in jax.tree.leaves(tree):
        if jnp.issubdtype(x.dtype, jnp.floating):
            finite &= jnp.all(jnp.isfinite(x))
    return finite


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


def _program_key(config: TrainConfig) -> TrainConfig:
    """The config with the fields that change no program blanked: runs that differ only in
    their directory, resumption, first seed or checkpoint interval share their programs."""
    return dataclasses.replace(config, out="", resume=False, seed=0, checkpoint_every=1)


@functools.lru_cache(maxsize=4)
def _compiled(config: TrainConfig) -> tuple[Trainer, _Programs]:
    """The trainer and programs of a config, built (and so traced and compiled) once a
    process: running a config again, or resuming it, in the same process reuses them."""
    mesh = sharding.run_mesh(config)
    trainer = make_train(config, sharding.batch_constraint(mesh, sharding.split(config, mesh)))
    return trainer, _Programs(trainer, mesh)


def run(config: TrainConfig, progress: bool = True, overwrite: bool = False) -> RunResult:
    """Runs (or with `config.resume`, continues) the training run of `config` in `config.out`
    and returns its result; `progress` shows a progress bar and a summary on the terminal;
    `overwrite` deletes the run in `out` first (its `FILES`, nothing else there).
    A later run in the same process whose config differs only in `out`, `resume`, `seed` or
    `checkpoint_every` reuses the compiled programs instead of tracing and compiling again.

    Raises FileExistsError when `out` already holds a run (and neither `resume` nor
    `overwrite` is on),
    FileNotFoundError when `resume` finds no run, ValueError when the run there has another
    config or its checkpoint does not match, and DivergedError when a chunk's metrics or the
    algorithm's parameters became NaN or infinite: that chunk's metrics line is written, its
    state is not checkpointed, and the run's latest checkpoint is the last one before it.
    """
    if overwrite and config.resume:
        raise ValueError(
            "overwrite and resume exclude each other: one replaces the run, one continues it"
        )
    trainer, programs = _compiled(_program_key(config))  # builds; compiles at first call
    _open_run_dir(config, overwrite)
    progress = progress and sharding.is_writer()
    seeds = np.arange(config.seed, config.seed + config.num_seeds)
    state = programs.init(jax.vmap(jax.random.key)(seeds))
    ckpt = Checkpointer(config.out, keep=2)
    try:
        start = 0
        if config.resume and ckpt.latest_step() is not None:
            start, state = ckpt.restore(state)
            state = programs.place(state)
        metrics_path = os.path.join(config.out, "metrics.jsonl")
        if sharding.is_writer():
            _keep_records(metrics_path, start)
            _append_session(config, start)
        if progress:
            print(_header(config, state, start))
        state, reselected, seconds = _loop(config, programs, ckpt, state, start, progress)
        ckpt.wait()
        final = _finish(config, trainer, programs, state, reselected, seconds)
    finally:
        ckpt.close()
    from jaxswarm.plots import plot_curves

    if sharding.is_writer():
        plot_curves(metrics_path, os.path.join(config.out, "curves.png"))
    if progress:
        print(_summary(config, final))
    return RunResult(config, final, state, programs.output(state), trainer.algo.policy)


def _loop(config, programs: _Programs, ckpt: Checkpointer, state, start: int, progress: bool):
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
        desc="env steps",
        disable=not progress,
    )
    eval_key = jax.random.key(config.seed + 10_000)
    reselect_keys = _stream_keys(config, RESELECT_STREAM)
    reselected = None
    t_start = time.perf_counter()
    for c in range(start, config.num_chunks):
        t0 = time.perf_counter()
        state, metrics = programs.chunk(state)
        metrics = sharding.to_host(metrics)
        t_chunk = time.perf_counter() - t0
        keys = jax.random.split(jax.random.fold_in(eval_key, c), seeds)
        ev = programs.evaluate(state.algo, state.opponents, keys)
        if config.select.candidates:
            state = state.replace(candidates=programs.keep(state.candidates, state.algo, ev, c + 1))
            if config.select.candidates > 1 and c + 1 == config.num_chunks:
                # before the last checkpoint, so that it holds the re-selected order
                cands, *reselected = programs.reselect(state.candidates, reselect_keys)
                state = state.replace(candidates=cands)
        ev = sharding.to_host(ev)
        best = sharding.to_host(state.candidates.chunk[:, 0]) if config.select.candidates else None
        if sharding.is_writer():
            _append_records(config, c + 1, t_chunk, metrics, ev, best)
        diverged = _non_finite(config, metrics, sharding.to_host(programs.finite(state.algo)))
        if diverged:  # no checkpoint of this state: the last one written stays the latest
            bar.close()
            ckpt.wait()
            kept, folder = ckpt.latest_step(), os.path.join(config.out, "checkpoints")
            keeps = f"keeps chunk {kept}'s checkpoint in {folder}" if kept else "has no checkpoint"
            raise DivergedError(f"chunk {c + 1}: {diverged}; the run stopped and {keeps}")
        if (c + 1) % config.checkpoint_every == 0 or c + 1 == config.num_chunks:
            ckpt.save(c + 1, state, programs.output(state))
            ckpt.wait()  # written before the next chunk, which then updates it in place
        bar.update(steps * seeds)
        bar.set_postfix(
            win_pursuit=f"{float(np.mean(ev['pursuit']['win_rate'])):.2f}",
            win_random=f"{float(np.mean(ev['random']['win_rate'])):.2f}",
            critic=f"{float(np.mean(metrics['critic_loss'])):.3f}",
        )
    bar.close()
    return state, reselected, time.perf_counter() - t_start


def _finish(config, trainer, programs: _Programs, state, reselected, seconds: float) -> dict:
    """The final evaluation and `final.json` (its contents are returned)."""
    keys = _stream_keys(config, FINAL_STREAM)
    host = sharding.to_host
    score = lambda p: _jsonable(host(programs.final(p, state.opponents, keys)))
    final = {
        "env_steps": int(host(state.env_steps)[0]),
        "updates": int(host(state.updates)[0]),
        "seconds_this_session": seconds,
        "eval_episodes": config.select.final_eval_episodes,
        "seeds": list(range(config.seed, config.seed + config.num_seeds)),
        "eval": score(programs.output(state)),
    }
    chunks, chunk_scores = host((state.candidates.chunk, state.candidates.score))
    if config.select.candidates:
        # what selection changed: the last chunk's policy on the same episodes
        final["output_chunk"] = chunks[:, 0].tolist()
        final["eval_last_policy"] = score(jax.vmap(trainer.policy)(state))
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
        write_json(os.path.join(config.out, "final.json"), final)
    return final


def _open_run_dir(config: TrainConfig, overwrite: bool = False) -> None:
    """Creates the run directory with its config.json (deleting the run there first with
    `overwrite`), or checks the one there on resume."""
    path = os.path.join(config.out, "config.json")
    saved = config_to_dict(config)
    saved.pop("resume")  # how this session starts the run is not part of the run's config
    if config.resume:
        if not os.path.exists(path):
            raise FileNotFoundError(f"--resume: no run in {config.out} (config.json missing)")
        with open(path) as f:
            previous = json.load(f)
        previous.pop("resume", None)
        config_from_dict(previous)  # validates the saved file
        # where the run lives and on how many devices are not part of its config: a moved
        # run directory resumes, on any devices
        placement = ("out", "devices")
        diff = _differences(previous, json.loads(json.dumps(saved)), skip=placement)
        if diff:
            raise ValueError(
                f"--resume: config differs from the run in {config.out}: {'; '.join(diff)}"
            )
    elif not overwrite and any(os.path.exists(os.path.join(config.out, name)) for name in FILES):
        raise FileExistsError(
            f"{config.out} already holds a run: pass --resume to continue it, --overwrite to "
            "replace it, or another --out"
        )
    sharding.barrier(f"checked {config.out}")  # every process, before process 0 writes
    if sharding.is_writer():
        if overwrite:
            _delete_run(config.out)
        os.makedirs(config.out, exist_ok=True)
        write_json(path, saved)
    sharding.barrier(f"opened {config.out}")


def session_record(start_chunk: int = 0) -> dict:
    """What a session of a run ran on: its start, the software (package versions, the git
    revision of a source checkout, None for an installed package), the JAX backend and
    devices, and the command line."""
    import importlib.metadata
    import platform
    import sys

    versions = {}
    for name in ("jaxswarm", *PACKAGES):
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "start_chunk": start_chunk,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "packages": versions,
        "git": _git_revision(),
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "argv": sys.argv,
    }


def _git_revision() -> dict | None:
    """{"revision", "dirty"} of the git checkout jaxswarm is imported from, or None."""
    import subprocess

    source = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    git = lambda *args: subprocess.run(
        ["git", "-C", source, *args], capture_output=True, text=True, timeout=10, check=True
    ).stdout.strip()
    try:
        if os.path.realpath(git("rev-parse", "--show-toplevel")) != os.path.realpath(source):
            return None  # an installed copy inside some other repository
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
        return {"revision": git("rev-parse", "HEAD"), "dirty": dirty}
    except (OSError, subprocess.SubprocessError):
        return None


def _append_session(config: TrainConfig, start: int) -> None:
    with open(os.path.join(config.out, "sessions.jsonl"), "a") as f:
        f.write(json.dumps(session_record(start)) + "\n")


def _delete_run(run_dir: str) -> None:
    """Deletes the files a run writes (and their temporary copies), nothing else."""
    import shutil

    for name in FILES:
        path = os.path.join(run_dir, name.rstrip("/"))
        if name.endswith("/"):
            shutil.rmtree(path, ignore_errors=True)
        for file in (path, path + ".tmp"):
            if os.path.isfile(file):
                os.remove(file)


def _differences(run: dict, given: dict, prefix: str = "", skip: tuple = ()) -> list[str]:
    """'field: run X, given Y' for each (nested, dotted) field whose values differ."""
    diff = []
    for k in sorted((set(run) | set(given)) - set(skip)):
        a, b = run.get(k), given.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            diff += _differences(a, b, f"{prefix}{k}.")
        elif a != b:
            diff.append(f"{prefix}{k}: run {a!r}, given {b!r}")
    return diff


def _append_records(config, chunk: int, seconds: float, metrics, ev, best) -> None:
    """One metrics.jsonl line per seed for this chunk (`best`: each seed's best-scored
    candidate's chunk, or None without candidates)."""
    lines = []
    for i, seed in enumerate(range(config.seed, config.seed + config.num_seeds)):
        record = {"chunk": chunk, "seed": seed, "train_seconds": seconds}
        record.update(_jsonable(_seed_slice(metrics, i)))
        for name, res in _jsonable(_seed_slice(ev, i)).items():
            record.update({f"eval_{name}_{k}": v for k, v in res.items()})
        if best is not None:
            record["best_chunk"] = int(best[i])
        lines.append(json.dumps(record) + "\n")
    with open(os.path.join(config.out, "metrics.jsonl"), "a") as f:
        f.writelines(lines)


def _keep_records(path: str, last_chunk: int) -> None:
    """Drops metrics of chunks after `last_chunk` (written before an interruption, but not
    covered by a checkpoint), atomically."""
    if not os.path.exists(path):
        return
    with open(path) as f:
        lines = [line for line in f if line.strip() and json.loads(line)["chunk"] <= last_chunk]
    write_text(path, "".join(lines))


def write_text(path: str, text: str) -> None:
    """Writes a file atomically (a temporary file renamed into place): a reader never sees a
    half-written file."""
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def write_json(path: str, data: dict) -> None:
    """Writes JSON atomically (`write_text`)."""
    write_text(path, json.dumps(data, indent=2))


def _jsonable(tree) -> dict:
    return {
        k: _jsonable(v) if isinstance(v, dict) else np.asarray(v).tolist() for k, v in tree.items()
    }


def _seed_slice(tree, i: int) -> dict:
    return {k: _seed_slice(v, i) if isinstance(v, dict) else v[i] for k, v in tree.items()}


def _header(config: TrainConfig, state, start: int) -> str:
    from jaxswarm.replay import buffer_bytes

    mib = buffer_bytes(state.buffer) / 2**20
    replay = f"replay {mib:.0f} MiB" if mib else "on policy, no replay"
    return (
        f"jaxswarm train: {config.algo}, {config.num_seeds} seed(s), {config.num_chunks} chunks "
        f"of {config.steps_per_chunk} env steps x {config.collect.num_envs} envs; {replay}; "
        f"out {config.out}" + (f"; resuming after chunk {start}" if start else "")
    )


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
    lines.append(f"run directory: {config.out} ({', '.join(FILES)})")
    return "\n".join(lines)
