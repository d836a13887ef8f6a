"""MAPPO: the clipped objective by hand, the first minibatch step starts on policy (ratio 1),
the value fits terminal rewards, greedy is tanh of the mean."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm import networks
from jaxswarm.algos import MAPPOConfig, make_mappo
from jaxswarm.algos.mappo import MAX_LOG_RATIO, clipped_objective
from tests.algos.test_onpolicy import as_trajectories, assert_critic_fits_terminal_trajectories
from tests.algos.test_smfmarl import OBS, STATE, N, make_batch

SMALL = MAPPOConfig(actor_hidden=(8,), critic_hidden=(16,), egocentric=False)


def test_clipped_objective_by_hand():
    ratio = np.array([0.5, 0.9, 1.0, 1.1, 1.5, 0.5, 1.5])
    adv = np.array([1.0, 1.0, 2.0, 1.0, 1.0, -1.0, -1.0])
    # A > 0: min(ρ, 1.2)·A; A < 0: max(ρ, 0.8)·A
    want = [0.5, 0.9, 2.0, 1.1, 1.2, -0.8, -1.5]
    got = clipped_objective(jnp.log(ratio), jnp.zeros(7), jnp.asarray(adv), 0.2)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-6)
    # a ratio that would overflow stays finite, and so does its gradient
    far = lambda lp: clipped_objective(lp, jnp.zeros(2), jnp.array([1.0, -1.0]), 0.2).sum()
    value, grad = jax.value_and_grad(far)(jnp.array([1e3, 1e3]))
    assert np.isfinite(float(value)) and np.all(np.isfinite(np.asarray(grad)))
    np.testing.assert_allclose(float(value), 1.2 - np.exp(MAX_LOG_RATIO), rtol=1e-5)


@pytest.fixture(scope="module")
def built():
    algo = make_mappo(SMALL, OBS, STATE, N)
    return algo, algo.init(jax.random.key(0))


def test_the_first_step_starts_on_policy(built):
    """With one epoch of one minibatch, the only step sees the policy that collected the data
    (every ratio 1, nothing clipped) and normalised advantages (the surrogate's mean 0)."""
    algo, state = built
    one = make_mappo(dataclasses.replace(SMALL, num_epochs=1, num_minibatches=1), OBS, STATE, N)
    batch = as_trajectories(make_batch(jax.random.key(1)))
    actions = one.act(one.policy_params(state), batch.obs, jax.random.key(2), 0.0)
    _, metrics, _ = jax.jit(one.update)(state, batch._replace(actions=actions), jax.random.key(3))
    assert float(metrics["clip_fraction"]) == 0.0
    assert abs(float(metrics["actor_loss"])) < 1e-5


def test_the_value_fits_terminal_rewards(built):
    algo, state = built
    algo = make_mappo(dataclasses.replace(SMALL, lr=3e-3), OBS, STATE, N)
    batch = as_trajectories(make_batch(jax.random.key(4), terminated=1.0, reward=3.0))
    assert_critic_fits_terminal_trajectories(algo, state, batch, 60)


def test_greedy_is_tanh_of_the_mean_and_act_samples_around_it(built):
    algo, state = built
    params = algo.policy_params(state)
    obs = jax.random.normal(jax.random.key(5), (N, OBS))
    actor = networks.Actor(OBS, SMALL.actor_hidden, 2, rngs=networks.Rngs(0))
    graphdef, _ = networks.split(actor)
    mean = networks.merge(graphdef, params["actor"])(obs)
    np.testing.assert_allclose(np.asarray(algo.policy(params, obs, None)), np.tanh(mean), 1e-6)
    samples = algo.act(params, jnp.broadcast_to(obs, (4000, N, OBS)), jax.random.key(6), 0.0)
    u = np.arctanh(np.clip(np.asarray(samples), -0.999999, 0.999999))
    np.testing.assert_allclose(u.mean(0), mean, atol=0.05)
    np.testing.assert_allclose(u.std(0), np.exp(SMALL.log_std_init), rtol=0.05)
