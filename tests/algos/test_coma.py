"""COMA: the counterfactual advantage by hand, a critic input blind to the agent's own action,
on-policy updates that fit the critic to
terminal rewards."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.algos import COMAConfig, discrete, make_coma
from jaxswarm.algos.coma import counterfactual_advantage, critic_inputs
from tests.algos.test_onpolicy import as_trajectories, assert_critic_fits_terminal_trajectories
from tests.algos.test_smfmarl import OBS, STATE, N, make_batch

SMALL = COMAConfig(actor_hidden=(8,), critic_hidden=(16,), egocentric=False, epsilon=0.0)


def test_counterfactual_advantage_by_hand():
    q = jnp.array([[1.0, 2.0, 0.0, -1.0, 3.0, 0.5, 0.0, 1.0, 2.0]])
    probs = jnp.array([[0.1, 0.2, 0.0, 0.1, 0.3, 0.1, 0.0, 0.1, 0.1]])
    baseline = 0.1 + 0.4 - 0.1 + 0.9 + 0.05 + 0.1 + 0.2  # Σ π(a) q(a)
    for a in (1, 4, 6):
        got = counterfactual_advantage(q, probs, jnp.array([a]))
        np.testing.assert_allclose(float(got[0]), float(q[0, a]) - baseline, rtol=1e-6)


def test_critic_input_leaves_out_the_agents_own_action_and_dead_teammates():
    state = jnp.arange(3.0)
    obs = jnp.ones((N, 2))
    index = jnp.array([0, 4, 8, 2])
    alive = jnp.array([True, True, True, False])
    base = critic_inputs(state, obs, index, alive)
    assert base.shape == (N, 3 + 2 + 9 * N + N)
    moved = critic_inputs(state, obs, index.at[0].set(5), alive)
    np.testing.assert_array_equal(np.asarray(moved[0]), np.asarray(base[0]))  # own input
    assert not np.array_equal(np.asarray(moved[1]), np.asarray(base[1]))  # teammates see it
    dead = critic_inputs(state, obs, index.at[3].set(7), alive)
    np.testing.assert_array_equal(np.asarray(dead), np.asarray(base))  # dead rows are zeros
    others = np.asarray(base[1, 5 : 5 + 9 * N]).reshape(N, 9)
    np.testing.assert_array_equal(others.argmax(-1)[[0, 2]], [0, 8])
    assert others[1].sum() == 0 and others[3].sum() == 0
    np.testing.assert_array_equal(np.asarray(base[:, -N:]), np.eye(N))


def test_updates_fit_the_critic_to_terminal_rewards_and_the_greedy_policy_is_on_the_grid():
    config = dataclasses.replace(SMALL, critic_lr=3e-3, num_minibatches=2)
    algo = make_coma(config, OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    batch = make_batch(jax.random.key(1), terminated=1.0, reward=3.0)
    batch = batch._replace(actions=discrete.to_action(discrete.to_index(batch.actions)))
    state = assert_critic_fits_terminal_trajectories(algo, state, as_trajectories(batch), 150)
    greedy = algo.policy(algo.policy_params(state), batch.obs[0], None)
    assert set(map(tuple, np.asarray(greedy).tolist())) <= set(map(tuple, discrete.GRID.tolist()))
