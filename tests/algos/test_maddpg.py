"""MADDPG: agent i's critic input (its own observation and action first, then its teammates'),
targets, critic loss and actor objective by hand, the critic's fit."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.algos import MADDPGConfig, maddpg, make_maddpg
from jaxswarm.algos.common import own_action_joints
from tests.algos.conftest import (
    CRITICS,
    GAMMA,
    OBS,
    PLAIN,
    STATE,
    N,
    assert_critic_fits_a_fixed_batch,
    batch_with_variety,
    close,
    host,
    jit_update,
    make_batch,
    random_actions,
)

SMALL = MADDPGConfig(actor_hidden=(16,), critic_hidden=(16,), gamma=0.9, **PLAIN)
IDENTITY = lambda obs: obs  # noqa: E731  (raw observations as the critic's features)


@pytest.fixture(scope="module")
def built():
    algo = make_maddpg(SMALL, OBS, STATE, N)
    return algo, algo.init(jax.random.key(0)), jit_update(algo)


def test_agent_is_term_varies_only_agent_is_action():
    policy = jax.random.uniform(jax.random.key(0), (N, 2), minval=-1, maxval=1)
    buffer = jax.random.uniform(jax.random.key(1), (N, 2), minval=-1, maxval=1)
    joints = own_action_joints(policy, buffer)  # [i, j, d]
    jac = jax.jacobian(lambda p: own_action_joints(p, buffer))(policy)  # [i, j, d, k, e]
    for i in range(N):
        np.testing.assert_array_equal(joints[i, i], policy[i])
        for j in range(N):
            if j != i:
                np.testing.assert_array_equal(joints[i, j], buffer[j])
        # row i depends on the policy's action of agent i only
        block = np.asarray(jac[i]).sum(axis=(0, 1, 3))  # [k]
        assert block[i] > 0 and np.all(np.delete(block, i) == 0)


def test_the_critic_reads_its_agent_first_then_the_teammates_in_index_order():
    batch = batch_with_variety(jax.random.key(1))
    own, rest = maddpg.critic_inputs(IDENTITY, batch.obs, batch.actions, batch.alive)
    b_ = host(batch)
    assert own.shape == (batch.obs.shape[0], N, OBS + 2)
    assert rest.shape == (batch.obs.shape[0], N, (N - 1) * (OBS + 2))
    for b in range(2):
        pairs = np.concatenate([b_.obs[b], np.where(b_.alive[b][:, None], b_.actions[b], 0)], -1)
        for i in range(N):
            close(own[b, i], pairs[i])
            close(rest[b, i], np.concatenate([pairs[j] for j in range(N) if j != i]))


def test_termination_stops_the_bootstrap(built):
    _, state, update = built
    batch = make_batch(jax.random.key(3), terminated=1.0, reward=2.0)
    _, metrics, _ = update(state, batch, jax.random.key(4))
    np.testing.assert_allclose(metrics["target_mean"], 2.0 / N, rtol=1e-6)  # y_i = r_i


def test_critic_loss_decreases_on_a_fixed_batch(built):
    _, state, _ = built
    algo = make_maddpg(dataclasses.replace(SMALL, critic_lr=3e-3), OBS, STATE, N)
    assert_critic_fits_a_fixed_batch(algo, state, 5)


def test_config_validation():
    with pytest.raises(ValueError, match=r"maddpg\.gamma"):
        MADDPGConfig(gamma=1.0)
    with pytest.raises(ValueError, match=r"maddpg\.num_critics"):
        MADDPGConfig(num_critics=3)
    with pytest.raises(ValueError, match=r"maddpg\.reward"):
        MADDPGConfig(reward="own")


# ----------------------------------------------------------- the losses, by hand
def maddpg_q(p, own, rest, clock):
    """A stand-in critic: p (Σ own + 2 Σ rest + 3 τ)."""
    clock = jnp.broadcast_to(clock, own.shape[:-1])
    return p * (jnp.sum(own, -1) + 2 * jnp.sum(rest, -1) + 3 * clock)


def q_np(p, obs, actions, alive, i, clock):
    pairs = np.concatenate([obs, np.where(alive[:, None], actions, 0.0)], -1)
    rest = sum(pairs[j].sum() for j in range(N) if j != i)
    return p * (pairs[i].sum() + 2 * rest + 3 * clock)


@pytest.mark.parametrize("team", [False, True])
def test_maddpg_targets_of_each_agents_own_reward_or_the_teams(team):
    batch = batch_with_variety(jax.random.key(6))
    a_next = random_actions(7)
    y = maddpg.targets(maddpg_q, IDENTITY, CRITICS, a_next, batch, GAMMA, team)
    b_, a_ = host(batch), np.asarray(a_next)
    for b in range(len(b_.reward)):
        for i in range(N):
            args = (b_.next_obs[b], a_[b], b_.next_alive[b], i, b_.next_clock[b])
            q = min(q_np(p, *args) for p in (1.0, 0.5))
            keep = (1 - b_.terminated[b]) * b_.next_alive[b, i]
            reward = b_.reward[b] if team else b_.agent_reward[b, i]
            close(y[b, i], reward + GAMMA * keep * q)


def test_maddpg_critic_loss_of_each_alive_agent():
    batch = batch_with_variety(jax.random.key(9))
    y = jax.random.normal(jax.random.key(11), batch.alive.shape)
    loss, pred = maddpg.critic_loss(maddpg_q, IDENTITY, CRITICS, batch, y)
    b_, y_ = host(batch), np.asarray(y)
    total = 0.0
    for b in range(len(b_.reward)):
        for i in np.flatnonzero(b_.alive[b]):
            value = q_np(1.0, b_.obs[b], b_.actions[b], b_.alive[b], i, b_.clock[b])
            close(pred[b, i], value)
            total += b_.weights[b] * sum((p * value - y_[b, i]) ** 2 for p in (1.0, 0.5))
    close(loss, total / b_.alive.sum())


def test_maddpg_actor_objective_replaces_only_agent_is_action():
    batch = batch_with_variety(jax.random.key(12))
    actions = random_actions(13)
    obj, grad = jax.value_and_grad(
        lambda a: maddpg.actor_objective(maddpg_q, IDENTITY, 1.0, batch, a)
    )(actions)
    b_, a_ = host(batch), np.asarray(actions)
    values = []
    for b in range(len(b_.reward)):
        for i in np.flatnonzero(b_.alive[b]):
            joint = b_.actions[b].copy()
            joint[i] = a_[b, i]
            values.append(q_np(1.0, b_.obs[b], joint, b_.alive[b], i, b_.clock[b]))
    close(obj, np.mean(values))
    close(grad[:, -1], 0.0)  # the dead agent's action counts for nothing
