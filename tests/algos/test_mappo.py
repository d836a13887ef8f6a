"""MAPPO: the clipped objective by hand, the first minibatch step starts on policy (ratio 1),
the value fits terminal rewards, greedy is tanh of the mean."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.algos import MAPPOConfig, make_mappo, mappo, networks, onpolicy
from jaxswarm.algos.mappo import MAX_LOG_RATIO, clipped_objective
from tests.algos.conftest import (
    GAMMA,
    OBS,
    STATE,
    B,
    N,
    as_trajectories,
    assert_critic_fits_terminal_trajectories,
    batch_with_variety,
    close,
    host,
    make_batch,
)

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


# ----------------------------------------------------------- the losses, by hand
def mappo_pi(params, obs):
    mean = params["w"] * obs[..., :2]
    return onpolicy.tanh_gaussian(mean, params["log_std"]), mean


def mappo_value(params, state, obs):
    return params * (jnp.sum(state, -1)[..., None] + jnp.sum(obs, -1))


def tanh_gaussian_log_prob_np(mean, log_std, a):
    u = np.arctanh(a)
    sigma = np.exp(log_std)
    normal = -0.5 * ((u - mean) / sigma) ** 2 - log_std - 0.5 * np.log(2 * np.pi)
    return (normal - np.log(1 - a**2)).sum()


def test_mappo_phase_data_and_loss_by_hand():
    config = MAPPOConfig(gamma=GAMMA, gae_lambda=0.95, value_coef=0.5, entropy_coef=0.01)
    batch = batch_with_variety(jax.random.key(48))
    batch = batch._replace(actions=0.9 * batch.actions, done=jnp.ones(B))
    params = {"w": 0.7, "log_std": jnp.array([-0.5, -0.3]), "value": 0.2}
    data = mappo.phase_data(
        mappo_pi, mappo_value, params, jax.tree.map(lambda x: x[None], batch), config
    )
    b_ = host(batch)
    alive = b_.alive
    v = 0.2 * (b_.state.sum(-1)[:, None] + b_.obs.sum(-1))
    v_next = 0.2 * (b_.next_state.sum(-1)[:, None] + b_.next_obs.sum(-1))
    returns = b_.reward[:, None] + GAMMA * (1 - b_.terminated)[:, None] * v_next  # one step
    close(data["returns"], returns)
    raw = returns - v
    mean = raw[alive].mean()
    std = np.sqrt(((raw - mean) ** 2)[alive].mean())
    close(data["advantage"], (raw - mean) / (std + 1e-8))
    log_std = np.array([-0.5, -0.3])
    old = [
        tanh_gaussian_log_prob_np(0.7 * b_.obs[b, i, :2], log_std, b_.actions[b, i])
        for b in range(B)
        for i in range(N)
    ]
    np.testing.assert_allclose(
        np.asarray(data["old_log_prob"]).reshape(-1), old, rtol=1e-4, atol=1e-4
    )

    moved = {"w": 0.6, "log_std": jnp.array([-0.4, -0.3]), "value": 0.25}
    total, (policy, value, entropy, _, v_new) = mappo.loss(
        mappo_pi, mappo_value, moved, data, config
    )
    obs, actions = np.asarray(data["obs"]), np.asarray(data["actions"])
    states = np.asarray(data["state"])
    surrogate, errors, entropies = [], [], []
    for m in range(B):
        for i in np.flatnonzero(alive[m]):
            mu = 0.6 * obs[m, i, :2]
            new = tanh_gaussian_log_prob_np(mu, np.array([-0.4, -0.3]), actions[m, i])
            ratio = np.exp(new - np.asarray(data["old_log_prob"])[m, i])
            adv = np.asarray(data["advantage"])[m, i]
            surrogate.append(min(ratio * adv, np.clip(ratio, 0.8, 1.2) * adv))
            want_v = 0.25 * (states[m].sum() + obs[m, i].sum())
            close(v_new[m, i], want_v)
            errors.append((want_v - np.asarray(data["returns"])[m, i]) ** 2)
            entropies.append((0.5 * np.log(2 * np.pi * np.e) + np.array([-0.4, -0.3])).sum())
    close(policy, -np.mean(surrogate))
    close(value, np.mean(errors))
    close(entropy, np.mean(entropies))
    l2 = config.action_l2 * np.mean((0.6 * obs[..., :2]) ** 2)
    close(total, -np.mean(surrogate) + 0.5 * np.mean(errors) - 0.01 * np.mean(entropies) + l2)
