"""The compiled programs of a run: what `jaxswarm.run` calls around each chunk, every one
vmapped over seeds.

A run's state is the trainer's (`TrainState`: everything the compiled chunk reads and writes)
and the candidates kept for the output policy (`jaxswarm.training.selection`), which the
runner updates after each chunk's evaluation; a checkpoint holds both (`RunState`).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct

from jaxswarm.evaluation.evaluate import make_evaluate
from jaxswarm.training import opponents, progress, selection, sharding
from jaxswarm.training.config import TrainConfig
from jaxswarm.training.train import Trainer, TrainState, make_train


@struct.dataclass
class RunState:
    """Everything a run checkpoints, seeds on the leading axis of every array."""

    train: TrainState
    candidates: selection.Candidates  # the best-evaluated chunks' policies


def make_init(trainer: Trainer) -> Callable[[jax.Array], RunState]:
    """init(keys [seeds]) -> RunState: each seed's fresh train state, and every candidate slot
    holding its initial policy."""
    slots = max(trainer.config.select.candidates, 1)
    init = jax.vmap(trainer.init)
    candidates = jax.vmap(lambda ts: selection.init(trainer.policy(ts), slots))

    def init_run(keys: jax.Array) -> RunState:
        train = init(keys)
        return RunState(train, candidates(train))

    return init_run


class Programs:
    """The compiled functions of a run; with a `mesh`, the run state is split over it
    (`jaxswarm.training.sharding`).

    init(keys) -> RunState; chunk(train state) -> (train state, metrics), which updates its
    input in place (donated: one train state in memory, not two; XLA copies a state
    something else still reads, such as a checkpoint being written); place(run state) puts a
    restored state onto the devices; finite(algo state) -> bool per seed; evaluate, final,
    keep and reselect (`jaxswarm.training.selection`); output(run state) -> the output
    policy's params. `compile_chunk` compiles `chunk` before its first call.
    """

    def __init__(self, trainer: Trainer, mesh: jax.sharding.Mesh | None = None):
        config, algo = trainer.config, trainer.algo
        how = config.select.score
        ev = lambda n: make_evaluate(trainer.env, trainer.params, algo.policy, n)
        evaluate, final = ev(config.select.eval_episodes), ev(config.select.final_eval_episodes)
        init, chunk = make_init(trainer), seeds_chunk(trainer)
        self.place = lambda state: state
        if mesh is None:
            self.init, self.chunk = jax.jit(init), jax.jit(chunk, donate_argnums=0)
        else:
            sharding.check_divides(config, mesh, algo.on_policy)
            keys = jax.eval_shape(lambda: jax.random.split(jax.random.key(0), config.num_seeds))
            shard = sharding.split(config, mesh)
            shapes = jax.eval_shape(init, keys)
            placed = RunState(
                sharding.state_shardings(shapes.train, mesh, shard),
                sharding.replicated(shapes.candidates, mesh, shard),
            )
            self.init = jax.jit(init, out_shardings=placed)
            self.chunk = jax.jit(
                chunk,
                in_shardings=(placed.train,),
                out_shardings=(placed.train, None),
                donate_argnums=0,
            )
            self.place = lambda state: sharding.put(state, placed)
        self.finite = jax.jit(jax.vmap(all_finite))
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
            self.output = lambda state: jax.vmap(trainer.policy)(state.train)
        else:
            self.output = lambda state: jax.vmap(selection.best)(state.candidates)

    def compile_chunk(self, train: TrainState) -> float:
        """Compiles `chunk` for `train`'s shapes and placement ahead of its first call, so that
        compilation is not timed as training; returns its seconds (0 once compiled)."""
        if not hasattr(self.chunk, "lower"):  # compiled already (or a caller's own function)
            return 0.0
        t0 = time.perf_counter()
        self.chunk = self.chunk.lower(train).compile()
        return time.perf_counter() - t0


def seeds_chunk(trainer: Trainer) -> Callable:
    """`trainer.chunk` over seeds (the leading axis), reporting the env steps after each
    iteration (`jaxswarm.training.progress`): the seeds' iterations are vmapped inside one
    scan, so the report reads every seed's counter where it lies, with no traffic between
    devices (a report inside the vmap would slice out each seed)."""

    def iteration(ts: TrainState, _):
        ts, metrics = jax.vmap(trainer.iteration, in_axes=(0, None))(ts, None)
        progress.report(ts.env_steps)
        return ts, metrics

    def chunk(ts: TrainState):
        ts, metrics = jax.lax.scan(iteration, ts, None, trainer.config.iterations_per_chunk)
        return ts, jax.vmap(trainer.chunk_metrics, in_axes=(0, 1))(ts, metrics)

    return chunk


def all_finite(tree) -> jax.Array:
    """bool[]: every floating-point array of `tree` is finite."""
    finite = jnp.array(True)
    for x in jax.tree.leaves(tree):
        if jnp.issubdtype(x.dtype, jnp.floating):
            finite &= jnp.all(jnp.isfinite(x))
    return finite


def program_key(config: TrainConfig) -> TrainConfig:
    """The config with the fields that change no program blanked: runs that differ only in
    their directory, resumption, first seed or checkpoint interval share their programs."""
    return dataclasses.replace(config, out="", resume=False, seed=0, checkpoint_every=1)


@functools.lru_cache(maxsize=4)
def compiled(config: TrainConfig) -> tuple[Trainer, Programs]:
    """The trainer and programs of a config (`program_key`), built (and so traced and
    compiled) once a process: running a config again, or resuming it, in the same process
    reuses them."""
    mesh = sharding.run_mesh(config)
    trainer = make_train(config, sharding.batch_constraint(mesh, sharding.split(config, mesh)))
    return trainer, Programs(trainer, mesh)
