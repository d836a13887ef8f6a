"""The opponent pool's pure functions: slots, replacement at the interval, grouped actions."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.training import opponents


def test_a_single_snapshot_is_always_the_one_replaced():
    assert [int(opponents.slot(jnp.int32(s), 1)) for s in range(4)] == [0, 0, 0, 0]


def test_a_pool_keeps_the_initial_snapshot_and_cycles_the_others():
    assert [int(opponents.slot(jnp.int32(s), 4)) for s in range(8)] == [0, 1, 2, 3, 1, 2, 3, 1]


def test_update_replaces_only_after_the_interval():
    pool = opponents.init({"w": jnp.zeros(2)}, 3)
    steps_and_policies = [(50, 1.0), (100, 2.0), (150, 3.0), (200, 4.0), (320, 5.0)]
    for env_steps, value in steps_and_policies:
        pool = opponents.update(pool, {"w": jnp.full(2, value)}, jnp.int32(env_steps), 100)
    # swaps at 100 (slot 1), 200 (slot 2) and 320 (slot 1 again); 50 and 150 come too early
    assert int(pool.swaps) == 3 and int(pool.last_swap) == 320
    np.testing.assert_array_equal(pool.snapshots["w"][:, 0], [0.0, 5.0, 4.0])
    np.testing.assert_array_equal(opponents.latest(pool)["w"], [5.0, 5.0])


def test_snapshot_g_plays_group_g_of_each_side_assignment():
    """A spy act returns its snapshot's value: with 8 envs and 2 snapshots, envs 0-1 and 4-5
    face snapshot 0, envs 2-3 and 6-7 snapshot 1."""
    pool = opponents.Pool({"w": jnp.array([10.0, 20.0])}, jnp.int32(0), jnp.int32(0))
    act = lambda params, obs, key, progress: jnp.broadcast_to(params["w"], obs.shape[:-1] + (2,))
    obs = jnp.zeros((8, 3, 5))
    a = opponents.actions(act, pool, obs, jax.random.key(0), jnp.float32(0.5))
    assert a.shape == (8, 3, 2)
    np.testing.assert_array_equal(a[:, 0, 0], [10, 10, 20, 20, 10, 10, 20, 20])
