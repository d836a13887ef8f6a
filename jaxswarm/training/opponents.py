"""The self-play opponent pool as pure functions (docs/model.md §2.4).

A pool holds `size` frozen snapshots of the learner's policy parameters, stacked on a leading
axis. Every `interval` env steps the latest learner policy replaces a snapshot: with one
snapshot (the paper) it is simply replaced; with two or more, snapshot 0 stays the initial
policy and replacements cycle through the others, oldest first. In collection, snapshot g
plays group g of the envs of each side assignment.

    pool = opponents.init(policy_params, size=4)
    pool = opponents.update(pool, latest_params, env_steps, interval)
    actions = opponents.actions(algo.act, pool, obs, key, progress)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import chex
import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Pool:
    snapshots: Any  # policy params, stacked on a leading axis of the pool's size
    swaps: chex.Array  # i32[] replacements so far
    last_swap: chex.Array  # i32[] env step of the last replacement


def size(pool: Pool) -> int:
    return jax.tree.leaves(pool.snapshots)[0].shape[0]


def init(policy: Any, size: int) -> Pool:
    """A pool of `size` copies of `policy`."""
    zero = jnp.array(0, jnp.int32)
    return Pool(jax.tree.map(lambda x: jnp.stack([x] * size), policy), zero, zero)


def slot(swaps: chex.Array, size: int) -> chex.Array:
    """Index of the snapshot written by the `swaps`-th replacement (0 before any)."""
    first = 1 if size > 1 else 0  # snapshot 0 keeps the initial policy
    return jnp.where(swaps == 0, 0, first + (swaps - 1) % (size - first))


def latest(pool: Pool) -> Any:
    """The most recent snapshot's params."""
    return jax.tree.map(lambda x: x[slot(pool.swaps, size(pool))], pool.snapshots)


def update(pool: Pool, policy: Any, env_steps: chex.Array, interval: int) -> Pool:
    """`pool` with `policy` written into the next slot if `interval` env steps have passed
    since the last replacement."""
    swap = env_steps - pool.last_swap >= interval
    i = slot(pool.swaps + 1, size(pool))
    snapshots = jax.tree.map(
        lambda new, old: old.at[i].set(jnp.where(swap, new, old[i])), policy, pool.snapshots
    )
    return Pool(
        snapshots,
        pool.swaps + swap.astype(jnp.int32),
        jnp.where(swap, env_steps, pool.last_swap),
    )


def actions(
    act: Callable, pool: Pool, obs: chex.Array, key: chex.PRNGKey, progress: chex.Array
) -> chex.Array:
    """Actions f32[E, N, 2] of the opposing camps for their observations f32[E, N, obs_dim]:
    the first E/2 envs are one side assignment, the rest the other, and snapshot g plays group
    g of each (one batched `act` call per snapshot)."""
    n = size(pool)
    group = obs.shape[0] // (2 * n)
    grouped = obs.reshape((2, n, group) + obs.shape[1:]).swapaxes(0, 1)
    keys = jax.random.split(key, n)
    a = jax.vmap(act, in_axes=(0, 0, 0, None))(pool.snapshots, grouped, keys, progress)
    return a.swapaxes(0, 1).reshape(obs.shape[:2] + a.shape[-1:])
