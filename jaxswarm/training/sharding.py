"""A run spread over several devices: one 1-D device mesh (`jax.sharding`), axis "data".

The program is the single-device one. `jaxswarm.run` compiles it with the shardings of its
train state on its inputs and outputs, and one constraint on each sampled batch, and XLA's
partitioner inserts the collectives. A sharded run therefore computes what the single-device
run of the same config computes, up to the order of float sums (tests/test_runner.py).

What is split over the D devices (`split`):

- "seeds", when D divides `num_seeds`: each device runs `num_seeds / D` whole seeds,
  evaluation included: no communication at all.
- "envs" (data parallel) otherwise: each device steps `num_envs / D` of the envs and holds
  `1 / D` of the replay buffer's items; each update's batch is split over the devices, every
  device computes the gradients of its part and the partitioner averages them (an
  all-reduce) before the one optimiser step. Parameters, optimiser states, the opponent
  pool and the kept candidates are replicated (`replicated`). Evaluation plays the same
  episodes on every device.

With one device (a CPU, one GPU) there is no mesh and the programs are the plain ones.

Several hosts (`initialize`, `jax.distributed`): every process runs the same run, the mesh
spans every process's devices, each process steps the envs and holds the buffer items of its
own devices, and the processes meet in the same collectives. Process 0 writes the run's files;
every process writes its part of each checkpoint, so `--out` must be a directory all of them
share.
"""

from __future__ import annotations

import os
from typing import Any

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxswarm.training.config import TrainConfig

AXIS = "data"


def initialize(
    coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None
) -> bool:
    """Joins this process to a run over several processes (`jax.distributed.initialize`) when
    a coordinator is given, here or as JAX_COORDINATOR_ADDRESS; the process count and this
    process's id come from here, JAX_NUM_PROCESSES and JAX_PROCESS_ID, or (left unset) JAX's
    cluster detection (Slurm, Open MPI, Cloud TPU). Call it before any other JAX call.
    Returns whether it joined; ValueError for a process count without an id (or an id
    without a count), or an id out of range."""
    coordinator = coordinator or os.environ.get("JAX_COORDINATOR_ADDRESS")
    if not coordinator:
        return False
    from_env = lambda name: int(os.environ[name]) if os.environ.get(name) else None
    num_processes = num_processes if num_processes is not None else from_env("JAX_NUM_PROCESSES")
    process_id = process_id if process_id is not None else from_env("JAX_PROCESS_ID")
    if (num_processes is None) != (process_id is None):
        raise ValueError("distributed: give both the process count and this process's id")
    if num_processes is not None and not 0 <= process_id < num_processes:
        raise ValueError(
            f"distributed: process id {process_id} not in [0, num_processes = {num_processes})"
        )
    jax.distributed.initialize(coordinator, num_processes, process_id)
    return True


def is_writer() -> bool:
    """Whether this process writes the run's files (process 0; the only one of most runs)."""
    return jax.process_index() == 0


def barrier(name: str) -> None:
    """Waits for every process of the run to get here (nothing with one process)."""
    if jax.process_count() > 1:
        multihost_utils.sync_global_devices(name)


def to_host(tree: Any) -> Any:
    """NumPy copies of a tree of arrays; an array split over several processes is gathered
    from all of them (every process gets all of it)."""

    def get(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return multihost_utils.process_allgather(x, tiled=True)
        return np.asarray(jax.device_get(x))

    return jax.tree.map(get, tree)


def put(tree: Any, shardings: Any) -> Any:
    """`tree` placed as `shardings` (a matching tree). Over several processes, an array each
    process holds whole (a restored NumPy or one-device value) becomes one global array made
    of every process's own copy of its part."""

    def one(x, s):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            data = one(jax.random.key_data(x), s)
            return jax.random.wrap_key_data(data, impl=jax.random.key_impl(x))
        if s.is_fully_addressable or (isinstance(x, jax.Array) and not x.is_fully_addressable):
            return jax.device_put(x, s)
        whole = np.asarray(x)
        return jax.make_array_from_callback(whole.shape, s, lambda index: whole[index])

    return jax.tree.map(one, tree, shardings)


def run_mesh(config: TrainConfig) -> Mesh | None:
    """The mesh of `config.devices` devices (0: every device), or None for one device;
    ValueError when there are fewer devices than asked for, or, over several processes, fewer
    than all of them."""
    devices = jax.devices()
    count = config.devices or len(devices)
    if count > len(devices):
        raise ValueError(
            f"devices: {count} asked for, {len(devices)} {jax.default_backend()} device(s) here"
        )
    if jax.process_count() > 1 and count != len(devices):
        raise ValueError(
            f"devices: a run over {jax.process_count()} processes uses all their "
            f"{len(devices)} devices, not {count}"
        )
    return Mesh(np.array(devices[:count]), (AXIS,)) if count > 1 else None


def split(config: TrainConfig, mesh: Mesh | None) -> str | None:
    """What a run of `config` splits over the mesh: "seeds", "envs", or None (no mesh)."""
    if mesh is None:
        return None
    return "seeds" if config.num_seeds % mesh.size == 0 else "envs"


def check_divides(config: TrainConfig, mesh: Mesh, on_policy: bool) -> None:
    """ValueError, before anything compiles, when a data-parallel run's devices do not divide
    its envs (and, for the replay algorithms, its batch and buffer items)."""
    if split(config, mesh) != "envs":
        return
    sizes = [("collect.num_envs", config.collect.num_envs)]
    if not on_policy:  # one item of the buffer holds two team transitions
        sizes += [
            ("replay.batch_size", config.replay.batch_size),
            ("replay.buffer_size / 2", config.replay.buffer_size // 2),
        ]
    for name, value in sizes:
        if value % mesh.size:
            raise ValueError(
                f"devices: {mesh.size} devices divide neither num_seeds = {config.num_seeds} "
                f"nor {name} = {value}"
            )


def replicated(tree: Any, mesh: Mesh, shard: str) -> Any:
    """NamedShardings for a tree of per-seed values (leading seed axis) that a data-parallel
    run keeps on every device: split over seeds when `shard` is "seeds", else replicated."""
    spec = P(AXIS) if shard == "seeds" else P()
    return jax.tree.map(lambda _: NamedSharding(mesh, spec), tree)


def state_shardings(state: Any, mesh: Mesh, shard: str) -> Any:
    """NamedShardings for a `TrainState` vmapped over seeds (`state` may hold arrays or
    `jax.ShapeDtypeStruct`s), split over seeds or envs as `shard` says (`split`)."""
    on = lambda spec: lambda _: NamedSharding(mesh, spec)
    if shard == "seeds":
        return replicated(state, mesh, shard)
    everywhere = replicated(state, mesh, shard)
    envs = lambda tree: jax.tree.map(on(P(None, AXIS)), tree)  # [seeds, envs, ...]
    buffer = everywhere.buffer
    if hasattr(state.buffer, "experience"):  # flashbax's items: [seeds, 1, capacity, ...]
        items = jax.tree.map(on(P(None, None, AXIS)), state.buffer.experience)
        buffer = buffer.replace(experience=items)
    return everywhere.replace(env_state=envs(state.env_state), obs=envs(state.obs), buffer=buffer)


def batch_constraint(mesh: Mesh | None, shard: str | None):
    """A function that splits a sampled batch (leading batch axis, inside the vmap over seeds)
    over the mesh, so that each device computes the gradients of its part; the identity when
    nothing is split over envs."""
    if mesh is None or shard != "envs":
        return lambda batch: batch
    sharding = NamedSharding(mesh, P(AXIS))
    return lambda batch: jax.lax.with_sharding_constraint(
        batch, jax.tree.map(lambda _: sharding, batch)
    )
