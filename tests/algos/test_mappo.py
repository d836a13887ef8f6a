"""MAPPO and IPPO: the clipped objective, Huber and the clipped value loss by hand; ValueNorm's
running statistics; the agent-specific global state and its death masking; the log-probability
read at the raw sample; the first step on policy; the value fits terminal rewards."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.algos import IPPOConfig, MAPPOConfig, make_mappo, mappo
from jaxswarm.algos.mappo import clipped_objective
from jaxswarm.env import GLOBAL_DIM
from tests.algos.conftest import (
    GAMMA,
    OBS,
    STATE,
    N,
    as_trajectories,
    assert_critic_fits_terminal_trajectories,
    batch_with_variety,
    close,
    host,
    jit_update,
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


def test_huber_and_the_clipped_value_loss_by_hand():
    close(mappo.huber(jnp.array([0.5, -3.0, 12.0]), 10.0), [0.125, 4.5, 10 * (12 - 5)])
    config = MAPPOConfig(clip_eps=0.2, value_coef=1.0, huber_delta=10.0)
    data = {"old_value": jnp.array([[0.0, 1.0]])}
    v, targets = jnp.array([[0.5, 1.1]]), jnp.array([[1.0, 2.0]])
    # agent 0: V moved 0.5 past the clip: max(huber(0.5), huber(1 - 0.2)) = 0.32
    # agent 1: within the clip: huber(0.9) = 0.405
    close(mappo.critic_loss(v, data, targets, config), (0.32 + 0.405) / 2)


def test_value_norm_debiases_its_running_mean_and_variance():
    vn = mappo.ValueNorm(jnp.float32(0.0), jnp.float32(0.0), jnp.float32(0.0))
    for x in ([1.0, 3.0], [5.0, 7.0]):
        vn = mappo.norm_update(vn, jnp.array(x))
    w = mappo.VALUE_NORM_BETA
    mean = (w * (1 - w) * 2 + (1 - w) * 6) / (1 - w**2)
    mean_sq = (w * (1 - w) * 5 + (1 - w) * 37) / (1 - w**2)
    got_mean, got_var = mappo.norm_stats(vn)
    np.testing.assert_allclose(float(got_mean), mean, rtol=1e-3)
    np.testing.assert_allclose(float(got_var), mean_sq - mean**2, rtol=1e-3)


def test_the_agent_state_is_centred_on_each_agent_and_masks_the_dead():
    rows = jax.random.normal(jax.random.key(0), (2 * N, GLOBAL_DIM))
    alive = jnp.array([True, True, False, True] + [True] * N)
    rows = jnp.where(alive[:, None], rows.at[:, 6].set(1.0), 0.0)
    got = np.asarray(mappo.agent_state(rows.reshape(-1), N)).reshape(N, 2 * N, GLOBAL_DIM)
    r = np.asarray(rows)
    for i in range(N):
        for j in range(2 * N):
            want = r[j] - np.concatenate([r[i, :2], np.zeros(5)]) if alive[j] else np.zeros(7)
            close(got[i, j], want)
    obs = jax.random.normal(jax.random.key(1), (N, OBS))
    x = mappo.value_inputs(
        lambda o: o, rows.reshape(-1), obs, jnp.float32(0.4), alive[:N], "agent_state"
    )
    x = np.asarray(x)
    assert x.shape == (N, STATE + OBS + N + 1)
    close(x[2, : -1 - N], 0.0)  # the dead agent reads zeros...
    close(x[2, -1 - N : -1], np.eye(N)[2])  # ...but its index
    close(x[:, -1], 0.4)  # and the clock
    ippo = mappo.value_inputs(
        lambda o: o, rows.reshape(-1), obs, jnp.float32(0.4), alive[:N], "obs"
    )
    assert np.asarray(ippo).shape == (N, OBS + 1)


@pytest.fixture(scope="module", params=["mappo", "ippo"])
def built(request):
    small = dataclasses.asdict(SMALL)
    config = SMALL if request.param == "mappo" else IPPOConfig(**small | {"value_input": "obs"})
    algo = make_mappo(config, OBS, STATE, N)
    return algo, algo.init(jax.random.key(0)), config


def with_bias(actor, bias):
    """The actor with its mean head's output bias set to `bias` f32[2]."""
    out = actor["mean"]["out"]
    return {**actor, "mean": {**actor["mean"], "out": {**out, "bias": out["bias"].replace(bias)}}}


def test_the_score_at_the_raw_sample_has_mean_zero_even_when_the_mean_is_far_outside(built):
    """act returns the Gaussian's raw sample (the env clips it), and its log-probability is
    read at that sample: E[∂ log π(a)/∂μ] = 0 wherever the mean is, also at μ = 8 far beyond
    the env's bounds (read at the clipped action, every sample's score would push μ down)."""
    algo, state, config = built
    nets = mappo.mappo_networks(config, OBS, STATE, N)
    actor = with_bias(algo.policy_params(state), jnp.full(2, 8.0))
    obs = jax.random.normal(jax.random.key(5), (4096, N, OBS))
    actions = algo.act(actor, obs, jax.random.key(6), 0.0)
    assert float(jnp.min(actions)) < 8.0 < float(jnp.max(actions))  # raw samples about μ
    mean_log_prob = lambda bias: jnp.mean(nets.pi(with_bias(actor, bias), obs).log_prob(actions))
    score = jax.grad(mean_log_prob)(jnp.full(2, 8.0))
    assert float(jnp.max(jnp.abs(score))) < 0.1, score


def test_the_first_step_starts_on_policy(built):
    """With one epoch of one minibatch, the only step sees the policy that collected the data
    (every ratio 1, nothing clipped) and normalised advantages (the surrogate's mean 0)."""
    algo, state, config = built
    one = make_mappo(dataclasses.replace(config, num_epochs=1, num_minibatches=1), OBS, STATE, N)
    batch = as_trajectories(make_batch(jax.random.key(1)))
    actions = one.act(one.policy_params(state), batch.obs, jax.random.key(2), 0.0)
    _, metrics, _ = jit_update(one)(state, batch._replace(actions=actions), jax.random.key(3))
    assert float(metrics["clip_fraction"]) == 0.0
    entropy = float(metrics["entropy"])
    close(metrics["actor_loss"], -config.entropy_coef * entropy)


def test_the_value_fits_terminal_rewards(built):
    algo, state, config = built
    algo = make_mappo(dataclasses.replace(config, critic_lr=3e-3), OBS, STATE, N)
    batch = as_trajectories(make_batch(jax.random.key(4), terminated=1.0, reward=3.0))
    assert_critic_fits_terminal_trajectories(algo, state, batch, 60, config.reward)


def test_greedy_is_the_clipped_mean(built):
    algo, state, config = built
    actor = algo.policy_params(state)
    nets = mappo.mappo_networks(config, OBS, STATE, N)
    obs = 5.0 * jax.random.normal(jax.random.key(5), (N, OBS))
    mean = nets.pi(actor, obs).mean()
    close(algo.policy(actor, obs, None), np.clip(np.asarray(mean), -1, 1))


# ----------------------------------------------------------- the losses, by hand
@pytest.mark.parametrize("reward", [None, "team"])
def test_mappo_phase_data_normalises_advantages_over_the_alive_and_returns_are_gae(reward):
    """One-step trajectories [T = 1, E = B] (without value normalisation): by default agent i's
    return is r_i + γ (1 − end_i) V(x′_i), r_i its own reward and end_i the episode's end or its
    capture; with reward "team" the camp's, r + γ (1 − terminated) V(x′_i). The advantage is
    the return less V(x_i), normalised over the alive agents."""
    config = dataclasses.replace(SMALL, gamma=GAMMA, value_norm=False)
    if reward is not None:
        config = dataclasses.replace(config, reward=reward)
    algo = make_mappo(config, OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    nets = mappo.mappo_networks(config, OBS, STATE, N)
    value = nets.value
    batch = batch_with_variety(jax.random.key(48))
    traj = jax.tree.map(lambda x: x[None], batch)
    data = mappo.phase_data(nets.pi, value, state, traj, config)
    _, v = value(state.critic, traj, False)
    _, v_next = value(state.critic, traj, True)
    b_, v, v_next = host(batch), np.asarray(v[0]), np.asarray(v_next[0])
    if reward is None:
        end = np.maximum(b_.terminated[:, None], 1.0 - b_.next_alive)
        returns = b_.agent_reward + GAMMA * (1 - end) * v_next
    else:
        returns = b_.reward[:, None] + GAMMA * (1 - b_.terminated)[:, None] * v_next
    close(data["returns"], returns)
    raw = returns - v
    mean = raw[b_.alive].mean()
    std = np.sqrt(((raw - mean) ** 2)[b_.alive].mean())
    close(data["advantage"], (raw - mean) / (std + 1e-5))


def test_mappo_actor_loss_by_hand():
    config = MAPPOConfig(clip_eps=0.2, entropy_coef=0.01)
    b = 6
    obs = jax.random.normal(jax.random.key(1), (b, N, OBS))
    actions = 2.0 * jax.random.normal(jax.random.key(2), (b, N, 2))
    alive = jnp.ones((b, N), bool).at[:, -1].set(False)
    old = jax.random.normal(jax.random.key(3), (b, N)) - 3.0
    adv = jax.random.normal(jax.random.key(4), (b, N))
    data = {"obs": obs, "actions": actions, "alive": alive, "old_log_prob": old, "advantage": adv}
    mean_of = lambda a, o: a["w"] * o[..., :2]
    pi = lambda a, o: mappo.distrax.MultivariateNormalDiag(
        mean_of(a, o), jnp.exp(a["log_std"]) * jnp.ones_like(mean_of(a, o))
    )
    actor = {"w": 0.6, "log_std": jnp.array([-0.4, -0.3])}
    loss, (entropy, _) = mappo.actor_loss(pi, actor, data, config)
    o, a, old_, adv_ = (np.asarray(x) for x in (obs, actions, old, adv))
    log_std = np.array([-0.4, -0.3])
    terms, ents = [], []
    for m in range(b):
        for i in range(N - 1):
            mu = 0.6 * o[m, i, :2]
            logp = (
                -0.5 * ((a[m, i] - mu) / np.exp(log_std)) ** 2 - log_std - 0.5 * np.log(2 * np.pi)
            ).sum()
            ratio = np.exp(logp - old_[m, i])
            terms.append(min(ratio * adv_[m, i], np.clip(ratio, 0.8, 1.2) * adv_[m, i]))
            ents.append((0.5 * np.log(2 * np.pi * np.e) + log_std).sum())
    close(entropy, np.mean(ents))
    close(loss, -np.mean(terms) - 0.01 * np.mean(ents))
