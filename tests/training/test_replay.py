"""The replay buffer behind flashbax: sizes, uniform and prioritised sampling, weights."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.training.replay import buffer_bytes, make_replay

ITEM = {"x": jnp.zeros(3), "i": jnp.int32(0)}


def items(start, count):
    i = jnp.arange(start, start + count, dtype=jnp.int32)
    return {"x": jnp.repeat(i[:, None], 3, axis=1).astype(jnp.float32), "i": i}


def test_uniform_buffer_samples_only_what_was_added_once_it_holds_enough():
    replay = make_replay(capacity=16, min_size=8, batch_size=16, prioritised=False)
    state = replay.init(ITEM)
    state = replay.add(state, items(0, 4))
    assert not bool(replay.can_sample(state))
    state = replay.add(replay.add(state, items(4, 12)), items(16, 8))  # 24: the oldest 8 gone
    assert bool(replay.can_sample(state))
    sample = replay.sample(state, jax.random.key(0), 1.0)
    seen = np.asarray(sample.items["i"])
    assert seen.min() >= 8 and seen.max() < 24
    np.testing.assert_array_equal(np.asarray(sample.items["x"])[:, 0], seen)
    np.testing.assert_array_equal(sample.weights, 1.0)
    assert replay.update(state, sample.indices, jnp.ones(16)) is state
    assert buffer_bytes(state) == sum(x.nbytes for x in jax.tree.leaves(state))


def test_prioritised_buffer_samples_by_priority_with_normalised_weights():
    replay = make_replay(capacity=512, min_size=1, batch_size=512, prioritised=True, alpha=1.0)
    state = replay.add(replay.init(ITEM), items(0, 8))
    # item 3 gets priority 9, the others 1: with alpha 1 it is drawn 9/16 of the time
    priorities = jnp.where(jnp.arange(8) == 3, 9.0, 1.0)
    state = replay.update(state, jnp.arange(8), priorities)
    sample = replay.sample(state, jax.random.key(1), 1.0)
    drawn = np.asarray(sample.items["i"])
    share = np.mean(drawn == 3)
    assert abs(share - 9 / 16) < 0.07, share
    weights = np.asarray(sample.weights)
    assert weights.max() == 1.0
    # importance weights (N p)^-beta: the frequent item weighs 1/9 of the others
    np.testing.assert_allclose(weights[drawn == 3], 1 / 9, rtol=1e-4)
    np.testing.assert_allclose(weights[drawn != 3], 1.0, rtol=1e-4)
