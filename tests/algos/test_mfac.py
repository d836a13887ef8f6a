"""MFAC (mean-field actor-critic) losses: per-agent targets, dead agents, mean of the others."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.algos import MFACConfig, make_mfac, mfac, networks
from jaxswarm.algos.mfac import others_mean
from tests.algos.conftest import (
    CRITICS,
    GAMMA,
    OBS,
    PLAIN,
    STATE,
    B,
    N,
    assert_critic_fits_a_fixed_batch,
    batch_with_variety,
    close,
    host,
    jit_update,
    make_batch,
    mean_of,
    random_actions,
)

SMALL = MFACConfig(actor_hidden=(16,), critic_hidden=(16,), gamma=0.9, **PLAIN)


@pytest.fixture(scope="module")
def built():
    algo = make_mfac(SMALL, OBS, STATE, N)
    return algo, algo.init(jax.random.key(0)), jit_update(algo)


def test_others_mean_skips_self_and_dead():
    actions = jnp.arange(8.0).reshape(4, 2)
    alive = jnp.array([True, True, False, True])
    mean = others_mean(actions, alive)
    np.testing.assert_allclose(mean[0], (actions[1] + actions[3]) / 2)
    np.testing.assert_allclose(mean[2], (actions[0] + actions[1] + actions[3]) / 3)
    lone = others_mean(actions[:1], alive[:1])
    np.testing.assert_allclose(lone, 0.0)


@pytest.mark.parametrize("num_critics", [1, 2])
def test_hand_computed_targets(num_critics):
    """y_i = r_i + γ (1 − terminated) alive′_i Q̄(o′_i, μ̄(o′_i), ā′_{-i}, τ′) over alive agents
    (the minimum of the target critics with two); a UAV removed in the step has no future."""
    algo = make_mfac(dataclasses.replace(SMALL, num_critics=num_critics), OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    batch = make_batch(jax.random.key(1), reward=2.0)
    next_alive = batch.next_alive.at[:, 0].set(False)  # agent 0 removed in the step
    batch = batch._replace(next_alive=next_alive, agent_reward=batch.agent_reward.at[:, 1].set(1.0))
    _, metrics, _ = jit_update(algo)(state, batch, jax.random.key(2))

    critic_def, _ = networks.split(networks.MLP([OBS + 5, 16, 1], rngs=networks.Rngs(0)))
    qs = [
        networks.merge(critic_def, jax.tree.map(lambda x, c=c: x[c], state.critic_target))
        for c in range(num_critics)
    ]
    a_next = algo.policy(state.actor_target, batch.next_obs, None)
    ys = []
    for b in range(B):
        live_next = np.asarray(next_alive[b])
        for i in np.flatnonzero(np.asarray(batch.alive[b])):
            others = [j for j in range(N) if j != i and live_next[j]]
            mean = np.mean(np.asarray(a_next[b])[others], 0) if others else np.zeros(2)
            clock = batch.next_clock[b, None]
            x = jnp.concatenate([batch.next_obs[b, i], a_next[b, i], jnp.asarray(mean), clock])
            future = min(float(q(x)[0]) for q in qs) if live_next[i] else 0.0
            ys.append(float(batch.agent_reward[b, i]) + 0.9 * future)
    np.testing.assert_allclose(metrics["target_mean"], np.mean(ys), rtol=1e-5)


def test_termination_stops_the_bootstrap(built):
    _, state, update = built
    batch = make_batch(jax.random.key(3), terminated=1.0, reward=2.0)
    _, metrics, _ = update(state, batch, jax.random.key(4))
    np.testing.assert_allclose(metrics["target_mean"], 2.0 / N, rtol=1e-6)  # y_i = r_i


def test_critic_loss_decreases_on_a_fixed_batch(built):
    _, state, _ = built
    algo = make_mfac(dataclasses.replace(SMALL, critic_lr=3e-3), OBS, STATE, N)
    assert_critic_fits_a_fixed_batch(algo, state, 5)


def test_config_validation():
    with pytest.raises(ValueError, match=r"mfac\.gamma"):
        MFACConfig(gamma=1.0)
    with pytest.raises(ValueError, match=r"mfac\.tau"):
        MFACConfig(tau=0.0)
    with pytest.raises(ValueError, match=r"mfac\.num_critics"):
        MFACConfig(num_critics=3)


# ----------------------------------------------------------- the losses, by hand
def mfac_q(p, obs, actions, mean, clock):
    clock = clock[..., None]  # [B] against [B, N]
    return p * (jnp.sum(obs, -1) + jnp.sum(actions, -1) + 2 * jnp.sum(mean, -1) + 3 * clock)


def mfac_q_np(p, o, a, m, clock):
    return p * (o.sum() + a.sum() + 2 * m.sum() + 3 * clock)


def test_mfac_targets_bootstrap_each_agent_from_the_minimum_target_critic():
    batch = batch_with_variety(jax.random.key(0))
    a_next = random_actions(1)
    y = mfac.targets(mfac_q, CRITICS, a_next, batch, GAMMA)
    b_, a_ = host(batch), np.asarray(a_next)
    for b in range(B):
        for i in range(N):
            others = [j for j in range(N) if j != i and b_.next_alive[b, j]]
            m = mean_of(a_[b], others)
            args = (b_.next_obs[b, i], a_[b, i], m, b_.next_clock[b])
            q = min(mfac_q_np(p, *args) for p in (1.0, 0.5))
            keep = (1 - b_.terminated[b]) * b_.next_alive[b, i]
            close(y[b, i], b_.agent_reward[b, i] + GAMMA * keep * q)


def test_mfac_critic_loss_sums_the_critics_weighted_errors_over_alive_agents():
    batch = batch_with_variety(jax.random.key(2))
    y = jax.random.normal(jax.random.key(3), (B, N))
    loss, pred = mfac.critic_loss(mfac_q, CRITICS, batch, y)
    b_, y_ = host(batch), np.asarray(y)
    total, first = 0.0, np.zeros((B, N))
    for b in range(B):
        for i in range(N):
            others = [j for j in range(N) if j != i and b_.alive[b, j]]
            for c, p in enumerate((1.0, 0.5)):
                m = mean_of(b_.actions[b], others)
                q = mfac_q_np(p, b_.obs[b, i], b_.actions[b, i], m, b_.clock[b])
                first[b, i] = q if c == 0 else first[b, i]
                total += b_.weights[b] * b_.alive[b, i] * (q - y_[b, i]) ** 2
    close(loss, total / b_.alive.sum())
    close(pred, first)


def test_mfac_actor_objective_reads_each_agents_own_action_and_the_buffers_mean_field():
    batch = batch_with_variety(jax.random.key(4))
    actions = random_actions(5)
    obj, grad = jax.value_and_grad(lambda a: mfac.actor_objective(mfac_q, 1.0, batch, a))(actions)
    b_, a_ = host(batch), np.asarray(actions)
    values = [
        mfac_q_np(
            1.0,
            b_.obs[b, i],
            a_[b, i],
            mean_of(b_.actions[b], [j for j in range(N) if j != i and b_.alive[b, j]]),
            b_.clock[b],
        )
        for b in range(B)
        for i in range(N)
        if b_.alive[b, i]
    ]
    close(obj, np.mean(values))
    close(grad[:, -1], 0.0)  # the dead agent's action counts for nothing
