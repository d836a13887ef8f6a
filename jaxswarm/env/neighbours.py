"""Neighbour search for large swarms: each UAV's candidates within radar range from a grid of
cells, so that a step costs O(n · candidates) instead of the dense table's O(n²).

The grid spans the bounding box of the live UAVs in `grid` x `grid` cells, each at least
`radar_range` wide, so every UAV within radar range of an observer lies in the observer's cell or
one of its eight neighbours. The UAVs are sorted by cell, row by row: the three cells of one
grid row around an observer are then one contiguous run of the sorted order, and the observer's
candidates are three windows of `capacity` sorted positions. When a run holds more than
`capacity` UAVs the windows miss some (`overflow`), and the step falls back to the dense table
(`unless`), so results never depend on the search.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
from jax.custom_batching import custom_vmap


class Candidates(NamedTuple):
    """Each observer's candidate UAVs: three windows of `capacity` positions in the UAVs'
    order by cell, c = 3 x capacity of them. Candidates lie on the leading axis ([c, n]): the
    reductions over them (`observation.nearest_in`) are then elementwise across rows, which
    vectorises over observers.

    Attributes:
        order: i32[n] the UAVs sorted by cell (the dead last).
        start: i32[n, 3] where each window starts in `order`.
        valid: bool[c, n] a live UAV of the observer's 3 x 3 cells, not the observer itself.
        overflow: bool[] some live observer's row of three cells held more than `capacity`
            UAVs, so its windows may miss a neighbour.
    """

    order: chex.Array
    start: chex.Array
    valid: chex.Array
    overflow: chex.Array

    def of(self, table: chex.Array) -> chex.Array:
        """Per-UAV channels f32[C, n] at each observer's candidates: [C, c, n]; contiguous
        windows of the sorted table, not a gather an element."""
        return _windows(table[:, self.order], self.start, self.valid.shape[0] // 3)


def candidates(
    pos: chex.Array, alive: chex.Array, radar_range: chex.Array, grid: int, capacity: int
) -> Candidates:
    """The candidates of every UAV (pos f32[n, 2], alive bool[n]) among the live UAVs; n and
    grid with (grid² + 1) n < 2**31."""
    n = pos.shape[0]
    capacity = min(capacity, n)
    any_alive = jnp.any(alive)
    lo = jnp.where(any_alive, jnp.min(jnp.where(alive[:, None], pos, jnp.inf), axis=0), 0.0)
    hi = jnp.where(any_alive, jnp.max(jnp.where(alive[:, None], pos, -jnp.inf), axis=0), 0.0)
    size = jnp.maximum(radar_range, (hi - lo) / grid)  # f32[2]: every cell >= radar range
    cell = jnp.clip(jnp.floor((pos - lo) / size), 0, grid - 1).astype(jnp.int32)
    cx, cy = cell[:, 0], cell[:, 1]
    key = jnp.where(alive, cy * grid + cx, grid * grid)  # the dead sort after every cell
    # one sort of single integers (cell, index): several times faster than an argsort
    bits = max(1, (n - 1).bit_length())
    order = jnp.sort(key << bits | jnp.arange(n, dtype=jnp.int32)) & ((1 << bits) - 1)
    counts = jnp.zeros(grid * grid + 1, jnp.int32).at[key].add(1)
    starts = jnp.concatenate([jnp.zeros(1, jnp.int32), jnp.cumsum(counts)])  # before cell c

    rows = cy[:, None] + jnp.arange(-1, 2)  # i32[n, 3]: the grid rows below, at and above
    inside = (rows >= 0) & (rows < grid)
    base = jnp.clip(rows, 0, grid - 1) * grid
    first = starts[base + jnp.maximum(cx - 1, 0)[:, None]]  # the run of cells cx-1 .. cx+1
    end = jnp.where(inside, starts[base + jnp.minimum(cx + 1, grid - 1)[:, None] + 1], first)
    start = jnp.minimum(first, n - capacity)
    window = start[..., None] + jnp.arange(capacity)  # i32[n, 3, capacity] sorted positions
    valid = (window >= first[..., None]) & (window < end[..., None])
    valid = jnp.moveaxis(valid, 0, -1).reshape(-1, n)
    valid &= _windows(order[None], start, capacity)[0] != jnp.arange(n)
    overflow = jnp.any(alive[:, None] & (end - first > capacity))
    return Candidates(order, start, valid, overflow)


def _windows(ordered: chex.Array, start: chex.Array, capacity: int) -> chex.Array:
    """Channels ordered[C, n] in windows of `capacity` from each of start i32[n, 3]:
    [C, 3 x capacity, n]."""
    take = lambda s: jax.lax.dynamic_slice_in_dim(ordered, s, capacity, axis=1)
    out = jax.vmap(take)(start.reshape(-1))  # [n * 3, C, capacity]
    n, c = start.shape[0], ordered.shape[0]
    return jnp.transpose(out.reshape(n, 3, c, capacity), (2, 1, 3, 0)).reshape(c, -1, n)


def unless(fallback: chex.Array, compute: Callable[[Any], Any], value: Any, operands: Any) -> Any:
    """`value`, or `compute(operands)` where `fallback` holds; `compute` runs only when it
    does.

    A `lax.cond`, with a batching rule of its own: under `vmap` (over envs), a cond with a
    batched predicate would run both branches for every env. Here the batch computes
    `compute` (vmapped, kept only where `fallback` holds) only when some env needs it, by a
    cond on the batch's `any`, which nests under further vmaps (over seeds) the same way.
    """

    @custom_vmap
    def run(fallback, value, operands):
        return jax.lax.cond(fallback, compute, lambda _: value, operands)

    @run.def_vmap
    def _batched(axis_size, in_batched, fallback, value, operands):
        batch = lambda x, b: x if b else jnp.broadcast_to(x, (axis_size, *jnp.shape(x)))
        flags = batch(fallback, in_batched[0])
        value = jax.tree.map(batch, value, in_batched[1])
        axes = jax.tree.map(lambda b: 0 if b else None, in_batched[2])

        def some(ops_value):
            ops, old = ops_value
            new = jax.vmap(compute, in_axes=(axes,))(ops)
            keep = lambda n, o: jnp.where(flags.reshape((axis_size,) + (1,) * (o.ndim - 1)), n, o)
            return jax.tree.map(keep, new, old)

        out = unless(jnp.any(flags), some, value, (operands, value))
        return out, jax.tree.map(lambda _: True, out)

    return run(fallback, value, operands)


def pair_uniforms(seed: chex.Array, pursuer: chex.Array, target: chex.Array, n: int) -> chex.Array:
    """The capture uniform u_ji in [0, 1) of pursuer j and target i (int arrays of UAV indices,
    broadcast together), at 16-bit resolution, from the step's two-word `seed` (u32[2]).

    A counter-based hash (murmur3's 32-bit finaliser, twice, keyed by the seed) of the ordered
    pair: the dense table and the neighbour search read the same number for a pair without
    drawing one for each of the n² pairs.
    """
    x = pursuer.astype(jnp.uint32) * jnp.uint32(n) + target.astype(jnp.uint32)
    h = _fmix32(_fmix32(x ^ seed[0]) ^ seed[1])
    return (h >> 16).astype(jnp.float32) * (1.0 / 2**16)


def _fmix32(h: chex.Array) -> chex.Array:
    h ^= h >> 16
    h *= jnp.uint32(0x85EBCA6B)
    h ^= h >> 13
    h *= jnp.uint32(0xC2B2AE35)
    return h ^ (h >> 16)
