"""The replay buffer: flashbax item buffers, uniform or prioritised, behind one small interface.

This is the only module that imports flashbax. Items are whatever pytree the trainer stores
(jaxswarm stores compact joint env states, see `jaxswarm.training.train`); a sample carries
importance weights (all one for the uniform buffer) and the indices to reprioritise.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import chex
import flashbax as fbx
import jax
import jax.numpy as jnp

__all__ = ["Replay", "Sample", "make_replay", "buffer_bytes"]


class Sample(NamedTuple):
    items: Any  # pytree with a leading batch axis
    indices: chex.Array  # i32[B]
    weights: chex.Array  # f32[B], importance weights normalised to max 1


class Replay(NamedTuple):
    """Pure functions over a flashbax buffer state.

    init(item) -> state; add(state, items with a leading axis) -> state;
    can_sample(state) -> bool; sample(state, key, beta) -> Sample;
    update(state, indices, priorities) -> state (a no-op for the uniform buffer).
    """

    init: Callable[[Any], Any]
    add: Callable[[Any, Any], Any]
    can_sample: Callable[[Any], chex.Array]
    sample: Callable[[Any, chex.PRNGKey, chex.Array], Sample]
    update: Callable[[Any, chex.Array, chex.Array], Any]


def make_replay(
    capacity: int, min_size: int, batch_size: int, prioritised: bool, alpha: float = 0.6
) -> Replay:
    """A buffer of `capacity` items that samples `batch_size` once it holds `min_size`."""
    if prioritised:
        buf = fbx.make_prioritised_item_buffer(
            max_length=capacity,
            min_length=min_size,
            sample_batch_size=batch_size,
            add_sequences=True,
            priority_exponent=alpha,
        )

        def sample(state, key, beta):
            s = buf.sample(state, key)
            size = jnp.where(state.is_full, capacity, state.current_index)
            w = (size * jnp.maximum(s.probabilities, 1e-12)) ** (-beta)
            return Sample(s.experience, s.indices, w / jnp.max(w))

        def update(state, indices, priorities):
            return buf.set_priorities(state, indices, priorities)

    else:
        buf = fbx.make_item_buffer(
            max_length=capacity,
            min_length=min_size,
            sample_batch_size=batch_size,
            add_sequences=True,
        )

        def sample(state, key, beta):
            del beta
            s = buf.sample(state, key)
            return Sample(s.experience, jnp.zeros(batch_size, jnp.int32), jnp.ones(batch_size))

        def update(state, indices, priorities):
            del indices, priorities
            return state

    def init(item):
        # flashbax starts its write index as a weakly typed int; a restored checkpoint holds a
        # plain int32, and the two would trace (and compile) the training program twice
        state = buf.init(item)
        return jax.tree.map(lambda x: jnp.asarray(x, x.dtype), state)

    return Replay(init, buf.add, buf.can_sample, sample, update)


def buffer_bytes(state: Any) -> int:
    """Bytes held by a buffer state's arrays (what a run's replay memory costs)."""
    return sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(state))
