"""The discrete action grid: indices and actions round-trip, ε-greedy's rates."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.algos import discrete


def test_grid_indices_and_actions_round_trip():
    index = jnp.arange(discrete.NUM_ACTIONS)
    actions = discrete.to_action(index)
    np.testing.assert_array_equal(discrete.to_index(actions), index)
    np.testing.assert_array_equal(actions[4], [0.0, 0.0])  # straight and level, mid speed
    np.testing.assert_array_equal(actions[3 * 2 + 0], [1.0, -1.0])  # 3·(a₀ + 1) + (a₁ + 1)
    # the nearest grid point of off-grid actions (a uniform warm-up of a continuous algorithm)
    np.testing.assert_array_equal(discrete.to_index(jnp.array([[0.4, -0.6], [0.6, 1.3]])), [3, 8])


def test_random_act_is_uniform_on_the_grid():
    actions = discrete.random_act(jax.random.key(0), (9000,))
    index = np.asarray(discrete.to_index(actions))
    np.testing.assert_array_equal(discrete.to_action(index), actions)  # on the grid
    counts = np.bincount(index, minlength=9)
    assert np.all(np.abs(counts - 1000) < 150)


def test_epsilon_greedy_explores_at_rate_epsilon():
    q = jnp.zeros((20000, 9)).at[:, 2].set(1.0)  # action 2 is greedy
    for eps in (0.0, 0.3, 1.0):
        index = discrete.epsilon_greedy(jax.random.key(1), q, jnp.float32(eps))
        # greedy with probability 1 - ε + ε/9
        rate = float(jnp.mean(index == 2))
        assert abs(rate - (1 - eps + eps / 9)) < 0.015
