"""MFQ: hand-computed mean-field targets of the Boltzmann policy, and the Boltzmann policy's
two limits."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.algos import MFQConfig, discrete, make_mfq, mfq, networks
from tests.algos.conftest import (
    GAMMA,
    OBS,
    STATE,
    B,
    N,
    assert_critic_fits_a_fixed_batch,
    batch_with_variety,
    close,
    grid_batch,
    host,
    jit_update,
    mean_of,
    softmax_np,
)

T = 0.5
SMALL = MFQConfig(hidden=(16,), gamma=0.9, egocentric=False, temperature=T)


def softmax(x):
    e = np.exp(x - x.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


def others(values, alive, i):
    """The mean of values[j] over the alive j != i (0 with none)."""
    rows = [values[j] for j in range(N) if j != i and alive[j]]
    return np.mean(rows, axis=0) if rows else np.zeros(values.shape[-1])


@pytest.fixture(scope="module")
def built():
    algo = make_mfq(SMALL, OBS, STATE, N)
    return algo, algo.init(jax.random.key(0)), jit_update(algo)


def test_hand_computed_mean_field_targets(built):
    """y_i = r_i + γ alive′_i Σ_a π̄(a|o′_i) Q̄(o′_i, a, ā′_{-i}, τ′): ā_{-i} the mean one-hot
    action of i's alive teammates, ā′_{-i} the mean of their Boltzmann policies at o′ given
    ā, π̄ the Boltzmann policy; one agent at a time."""
    _, state, update = built
    batch = grid_batch(jax.random.key(1), reward=2.0)
    batch = batch._replace(next_alive=batch.next_alive.at[:, 0].set(False))
    _, metrics, priorities = update(state, batch, jax.random.key(2))

    a_def, _ = networks.split(networks.MLP([OBS + 9, 16, 9], rngs=networks.Rngs(0)))
    b_def, _ = networks.split(networks.MLP([OBS + 10, 16, 1], rngs=networks.Rngs(0)))
    a_net, b_net = (
        networks.merge(a_def, state.target["a"]),
        networks.merge(b_def, state.target["b"]),
    )
    next_clock = np.asarray(batch.next_clock)

    def q(o, mean_field, clock=None):
        x = jnp.concatenate([o, mean_field])
        a = np.asarray(a_net(x))
        return a if clock is None else a + float(b_net(jnp.concatenate([x, clock[None]]))[0])

    onehot = np.eye(9)[np.asarray(discrete.to_index(batch.actions))]
    alive, next_alive = np.asarray(batch.alive), np.asarray(batch.next_alive)
    agent_reward, next_obs = np.asarray(batch.agent_reward), np.asarray(batch.next_obs)
    ys = []
    for b in range(B):
        mean_now = [others(onehot[b], alive[b], i) for i in range(N)]
        teammates = np.stack([softmax(q(next_obs[b, j], mean_now[j]) / T) for j in range(N)])
        for i in range(N):
            if not alive[b, i]:
                continue
            q_next = q(next_obs[b, i], others(teammates, next_alive[b], i), next_clock[b])
            v = float(np.sum(softmax(q_next / T) * q_next))
            ys.append(agent_reward[b, i] + 0.9 * next_alive[b, i] * v)
    np.testing.assert_allclose(metrics["target_mean"], np.mean(ys), rtol=1e-5)
    assert priorities.shape == (B,) and bool(jnp.all(priorities >= 0))


def test_boltzmann_acting_is_greedy_when_cold_and_uniform_when_hot():
    obs = jax.random.normal(jax.random.key(3), (500, N, OBS))
    for temperature, check in [(1e-4, "greedy"), (1e4, "uniform")]:
        algo = make_mfq(dataclasses.replace(SMALL, temperature=temperature), OBS, STATE, N)
        params = algo.policy_params(algo.init(jax.random.key(0)))
        acted = algo.act(params, obs, jax.random.key(4), jnp.float32(0.5))
        if check == "greedy":
            np.testing.assert_array_equal(acted, algo.policy(params, obs, None))
        else:
            counts = np.bincount(np.asarray(discrete.to_index(acted)).ravel(), minlength=9)
            assert np.all(np.abs(counts / counts.sum() - 1 / 9) < 0.03)


def test_termination_stops_the_bootstrap(built):
    _, state, update = built
    batch = grid_batch(jax.random.key(5), terminated=1.0, reward=2.0)
    _, metrics, _ = update(state, batch, jax.random.key(6))
    np.testing.assert_allclose(metrics["target_mean"], 2.0 / N, rtol=1e-6)  # y_i = r_i


def test_td_loss_decreases_on_a_fixed_batch():
    algo = make_mfq(dataclasses.replace(SMALL, lr=3e-3), OBS, STATE, N)
    assert_critic_fits_a_fixed_batch(algo, algo.init(jax.random.key(0)), 5)


def test_config_validation():
    with pytest.raises(ValueError, match=r"mfq\.temperature"):
        MFQConfig(temperature=0.0)


# ----------------------------------------------------------- the losses, by hand
def mfq_q(params, obs, mean_field, clock=None):
    """A stand-in: params (sin(k Σ o) + ā)_k, plus 3 τ (the same for every action) with a clock."""
    a = params * (jnp.sin(jnp.arange(9.0) * jnp.sum(obs, -1, keepdims=True)) + mean_field)
    return a if clock is None else a + 3.0 * clock[..., None, None]


def mfq_q_np(params, o, m, clock=0.0):
    return params * (np.sin(np.arange(9.0) * o.sum()) + m) + 3.0 * clock


def test_mfq_targets_are_the_boltzmann_value_at_the_teammates_next_mean_field():
    batch = batch_with_variety(jax.random.key(41), grid=True)
    temperature = 0.5
    y = mfq.targets(mfq_q, 0.7, batch, GAMMA, temperature)
    b_ = host(batch)
    onehot = np.eye(9)[np.asarray(discrete.to_index(batch.actions))]
    for b in range(B):
        now = [
            mean_of(onehot[b], [j for j in range(N) if j != i and b_.alive[b, j]]) for i in range(N)
        ]
        pi_next = [
            softmax_np(mfq_q_np(0.7, b_.next_obs[b, j], now[j]) / temperature) for j in range(N)
        ]
        for i in range(N):
            mates = [j for j in range(N) if j != i and b_.next_alive[b, j]]
            m = mean_of(np.array(pi_next), mates)
            q = mfq_q_np(0.7, b_.next_obs[b, i], m, b_.next_clock[b])
            v = (softmax_np(q / temperature) * q).sum()
            keep = (1 - b_.terminated[b]) * b_.next_alive[b, i]
            close(y[b, i], b_.agent_reward[b, i] + GAMMA * keep * v)


def test_mfq_loss_is_the_weighted_td_error_of_each_alive_agent():
    batch = batch_with_variety(jax.random.key(42), grid=True)
    y = jax.random.normal(jax.random.key(43), (B, N))
    loss, q = mfq.loss(mfq_q, 0.7, batch, y)
    b_, y_ = host(batch), np.asarray(y)
    index = np.asarray(discrete.to_index(batch.actions))
    onehot = np.eye(9)[index]
    total = 0.0
    for b in range(B):
        for i in range(N):
            m = mean_of(onehot[b], [j for j in range(N) if j != i and b_.alive[b, j]])
            value = mfq_q_np(0.7, b_.obs[b, i], m, b_.clock[b])[index[b, i]]
            close(q[b, i], value)
            total += b_.weights[b] * b_.alive[b, i] * (value - y_[b, i]) ** 2
    close(loss, total / b_.alive.sum())
