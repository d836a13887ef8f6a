"""QMIX: the mixing network is monotonic and computes what its weights say; hand-computed
double-Q targets; dead agents do not enter Q_tot; ε's schedule."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.algos import QMIXConfig, discrete, make_qmix, networks, qmix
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
)
from tests.helpers import numpy_dense, numpy_mlp

SMALL = QMIXConfig(hidden=(16,), mixer_embed=8, hyper_hidden=8, gamma=0.9, egocentric=False)


def mixer(seed=0, width=STATE):
    return networks.QMixer(width, N, 8, 8, rngs=networks.Rngs(seed))


def mix_by_hand(net: networks.QMixer, q, state) -> float:
    """Q_tot in numpy from the mixer's weights: |W₁(s)|, b₁(s), |w₂(s)|, b₂(s)."""
    w1 = np.abs(numpy_mlp(net.w1, state)).reshape(N, 8)
    pre = q @ w1 + numpy_dense(net.b1, state)
    hidden = np.where(pre > 0, pre, np.expm1(pre))  # elu
    return float(hidden @ np.abs(numpy_mlp(net.w2, state)) + numpy_mlp(net.b2, state)[0])


@pytest.fixture(scope="module")
def built():
    algo = make_qmix(SMALL, OBS, STATE, N)
    return algo, algo.init(jax.random.key(0)), jit_update(algo)


def test_q_tot_is_monotonic_in_every_agents_q():
    """∂Q_tot/∂q_i ≥ 0 for random mixers, states and agent values."""
    for seed in range(4):
        net = mixer(seed)
        keys = jax.random.split(jax.random.key(seed), 2)
        q = 3 * jax.random.normal(keys[0], (64, N))
        state = 3 * jax.random.normal(keys[1], (64, STATE))
        grads = jax.jit(jax.vmap(jax.grad(lambda q, s: net(q, s))))(q, state)
        assert float(jnp.min(grads)) >= 0.0 and float(jnp.max(grads)) > 0.0


def test_mixer_computes_its_formula():
    net = mixer(1)
    q = np.asarray(jax.random.normal(jax.random.key(2), (N,)))
    state = np.asarray(jax.random.normal(jax.random.key(3), (STATE,)))
    expected = mix_by_hand(net, q, state)
    np.testing.assert_allclose(float(net(jnp.asarray(q), jnp.asarray(state))), expected, rtol=1e-5)


def test_hand_computed_double_q_targets(built):
    """y = R + γ (1 − terminated) Q̄_tot(s′, τ′, q̄′), q̄′_i = alive′_i Q_θ̄(o′_i, argmax Q_θ(o′_i)):
    the online network picks and the target network values (parameters perturbed so that
    the two differ)."""
    algo, state, update = built
    noise = lambda x: x + 0.3 * jax.random.normal(jax.random.key(7), x.shape)
    state = state.replace(params=jax.tree.map(noise, state.params))
    batch = grid_batch(jax.random.key(1), reward=2.0)
    batch = batch._replace(next_alive=batch.next_alive.at[:, 0].set(False))
    _, metrics, priorities = update(state, batch, jax.random.key(2))

    agent_def, _ = networks.split(
        networks.Actor(OBS, (16,), 9, rngs=networks.Rngs(0), egocentric=False)
    )
    mixer_def, _ = networks.split(mixer(width=STATE + 1))  # the state and the clock
    online = networks.merge(agent_def, state.params["agent"])
    target = networks.merge(agent_def, state.target["agent"])
    target_mixer = networks.merge(mixer_def, state.target["mixer"])
    q_online = np.asarray(online(batch.next_obs))
    q_target = np.asarray(target(batch.next_obs))
    next_alive = np.asarray(batch.next_alive)
    next_state = np.concatenate([batch.next_state, batch.next_clock[:, None]], -1)
    ys = []
    for b in range(B):
        q = np.array(
            [
                q_target[b, i, np.argmax(q_online[b, i])] if next_alive[b, i] else 0.0
                for i in range(N)
            ]
        )
        ys.append(2.0 + 0.9 * mix_by_hand(target_mixer, q, next_state[b]))
    np.testing.assert_allclose(metrics["target_mean"], np.mean(ys), rtol=1e-5)
    assert priorities.shape == (B,) and bool(jnp.all(priorities >= 0))


def test_a_dead_agents_action_does_not_enter_q_tot(built):
    _, state, update = built
    batch = grid_batch(jax.random.key(3))  # the last agent is not alive
    with_action = lambda agent, a: batch._replace(actions=batch.actions.at[:, agent].set(a))
    up, down = jnp.array([1.0, 1.0]), jnp.array([-1.0, -1.0])
    _, _, p1 = update(state, with_action(-1, up), jax.random.key(4))
    _, _, p2 = update(state, with_action(-1, down), jax.random.key(4))
    np.testing.assert_array_equal(p1, p2)
    _, _, p3 = update(state, with_action(0, up), jax.random.key(4))
    _, _, p4 = update(state, with_action(0, down), jax.random.key(4))
    assert not np.allclose(p3, p4)  # an alive agent's action does


def test_termination_stops_the_bootstrap(built):
    _, state, update = built
    batch = grid_batch(jax.random.key(5), terminated=1.0, reward=2.0)
    _, metrics, _ = update(state, batch, jax.random.key(6))
    np.testing.assert_allclose(metrics["target_mean"], 2.0, rtol=1e-6)  # y = R


def test_td_loss_decreases_on_a_fixed_batch():
    algo = make_qmix(dataclasses.replace(SMALL, lr=3e-3), OBS, STATE, N)
    assert_critic_fits_a_fixed_batch(algo, algo.init(jax.random.key(0)), 5)


def test_epsilon_anneals_then_stays():
    config = QMIXConfig(epsilon_start=1.0, epsilon_end=0.1, epsilon_anneal=0.5)
    for progress, eps in [(0.0, 1.0), (0.25, 0.55), (0.5, 0.1), (0.9, 0.1)]:
        np.testing.assert_allclose(float(config.epsilon(jnp.float32(progress))), eps, rtol=1e-6)


def test_config_validation():
    with pytest.raises(
        ValueError, match=r"qmix\.epsilon_start must be in \[epsilon_end, 1\], got 0\.1"
    ):
        QMIXConfig(epsilon_start=0.1, epsilon_end=0.5)
    with pytest.raises(ValueError, match=r"qmix\.lr"):
        QMIXConfig(lr=0.0)


# ----------------------------------------------------------- the losses, by hand
def qmix_q(agent, obs):
    return agent * jnp.sin(jnp.arange(9.0) * jnp.sum(obs, -1, keepdims=True))


def qmix_q_np(agent, o):
    return agent * np.sin(np.arange(9.0) * o.sum())


def qmix_mix(mixer, q, state):
    return mixer * jnp.sum(q, -1) + jnp.sum(state, -1)


def test_qmix_targets_are_double_q_through_the_target_mixer():
    batch = batch_with_variety(jax.random.key(38), grid=True)
    params, target = {"agent": 1.0, "mixer": 2.0}, {"agent": 0.5, "mixer": 1.5}
    y = qmix.targets(qmix_q, qmix_mix, params, target, batch, GAMMA)
    b_ = host(batch)
    for b in range(B):
        q_next = 0.0
        for i in np.flatnonzero(b_.next_alive[b]):
            pick = np.argmax(qmix_q_np(1.0, b_.next_obs[b, i]))  # the online network picks
            q_next += qmix_q_np(0.5, b_.next_obs[b, i])[pick]
        q_tot = 1.5 * q_next + b_.next_state[b].sum() + b_.next_clock[b]  # the mixer reads τ′
        close(y[b], b_.reward[b] + GAMMA * (1 - b_.terminated[b]) * q_tot)


def test_qmix_loss_mixes_the_alive_agents_q_of_the_buffers_actions():
    batch = batch_with_variety(jax.random.key(39), grid=True)
    y = jax.random.normal(jax.random.key(40), (B,))
    loss, q_tot = qmix.loss(qmix_q, qmix_mix, {"agent": 1.0, "mixer": 2.0}, batch, y)
    b_, y_ = host(batch), np.asarray(y)
    index = np.asarray(discrete.to_index(batch.actions))
    want = [
        2.0 * sum(qmix_q_np(1.0, b_.obs[b, i])[index[b, i]] for i in np.flatnonzero(b_.alive[b]))
        + b_.state[b].sum()
        + b_.clock[b]
        for b in range(B)
    ]
    close(q_tot, want)
    close(loss, np.mean(b_.weights * (np.array(want) - y_) ** 2))
