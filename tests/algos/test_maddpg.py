"""MADDPG: the centralised critic's targets, and an actor term per agent through its own action."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.algos import MADDPGConfig, maddpg, make_maddpg, networks
from jaxswarm.algos.common import own_action_joints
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
    make_batch,
    random_actions,
)

SMALL = MADDPGConfig(actor_hidden=(16,), critic_hidden=(16,), gamma=0.9, **PLAIN)


@pytest.fixture(scope="module")
def built():
    algo = make_maddpg(SMALL, OBS, STATE, N)
    return algo, algo.init(jax.random.key(0)), jax.jit(algo.update)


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


@pytest.mark.parametrize("num_critics", [1, 2])
def test_hand_computed_targets(num_critics):
    """y = R + γ (1 − terminated) Q̄(s′, μ̄(o′)), the actions of UAVs not alive after the
    step zeroed (the minimum of the target critics with two)."""
    algo = make_maddpg(dataclasses.replace(SMALL, num_critics=num_critics), OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    batch = make_batch(jax.random.key(1), reward=2.0)
    batch = batch._replace(next_alive=batch.next_alive.at[:, 0].set(False))
    _, metrics, priorities = jax.jit(algo.update)(state, batch, jax.random.key(2))

    critic_def, _ = networks.split(networks.MLP([STATE + 2 * N, 16, 1], rngs=networks.Rngs(0)))
    qs = [
        networks.merge(critic_def, jax.tree.map(lambda x, c=c: x[c], state.critic_target))
        for c in range(num_critics)
    ]
    a_next = np.asarray(algo.policy(state.actor_target, batch.next_obs, None))
    ys = []
    for b in range(B):
        joint = np.where(np.asarray(batch.next_alive[b])[:, None], a_next[b], 0.0).reshape(-1)
        x = jnp.concatenate([batch.next_state[b], jnp.asarray(joint, jnp.float32)])
        ys.append(2.0 + 0.9 * min(float(q(x)[0]) for q in qs))
    np.testing.assert_allclose(metrics["target_mean"], np.mean(ys), rtol=1e-5)
    assert priorities.shape == (B,) and bool(jnp.all(priorities >= 0))


def test_hand_computed_agent_targets():
    """reward="agent": y_i = r_i + γ (1 − terminated) alive′_i Q̄(s′, μ̄(o′), o′_i, i), one
    critic shared by the agents that reads agent i's observation and one-hot index; agent 0
    is caught in the step."""
    config = dataclasses.replace(SMALL, reward="agent")
    algo = make_maddpg(config, OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    batch = make_batch(jax.random.key(1))
    rewards = jnp.arange(B * N, dtype=jnp.float32).reshape(B, N) / (B * N)
    next_alive = batch.next_alive.at[:, 0].set(False)
    batch = batch._replace(agent_reward=rewards, next_alive=next_alive)
    _, metrics, priorities = jax.jit(algo.update)(state, batch, jax.random.key(2))

    sizes = [STATE + 2 * N + OBS + N, 16, 1]
    critic_def, _ = networks.split(networks.MLP(sizes, rngs=networks.Rngs(0)))
    q = networks.merge(critic_def, jax.tree.map(lambda x: x[0], state.critic_target))
    a_next = np.asarray(algo.policy(state.actor_target, batch.next_obs, None))
    alive, ys = np.asarray(batch.alive), []
    for b in range(B):
        joint = np.where(np.asarray(next_alive[b])[:, None], a_next[b], 0.0).reshape(-1)
        for i in np.flatnonzero(alive[b]):
            who = jax.nn.one_hot(i, N)
            x = jnp.concatenate(
                [batch.next_state[b], jnp.asarray(joint), batch.next_obs[b, i], who]
            )
            bootstrap = float(q(x)[0]) if next_alive[b, i] else 0.0
            ys.append(float(rewards[b, i]) + 0.9 * bootstrap)
    np.testing.assert_allclose(metrics["target_mean"], np.mean(ys), rtol=1e-5)
    assert priorities.shape == (B,) and bool(jnp.all(priorities >= 0))


def test_termination_stops_the_bootstrap(built):
    _, state, update = built
    batch = make_batch(jax.random.key(3), terminated=1.0, reward=2.0)
    _, metrics, _ = update(state, batch, jax.random.key(4))
    np.testing.assert_allclose(metrics["target_mean"], 2.0, rtol=1e-6)  # y = R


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
def maddpg_q(p, state, actions, alive, own):
    joint = jnp.sum(jnp.where(alive[..., None], actions, 0.0), (-2, -1))
    return p * (jnp.sum(state, -1) + joint + (0.0 if own is None else jnp.sum(own, -1)))


@pytest.mark.parametrize("per_agent", [False, True])
def test_maddpg_targets_of_the_team_or_of_each_agent(per_agent):
    batch = batch_with_variety(jax.random.key(6))
    a_next = random_actions(7)
    own = jax.random.normal(jax.random.key(8), (B, N, 3)) if per_agent else None
    y = maddpg.targets(maddpg_q, CRITICS, own, a_next, batch, GAMMA)
    b_, a_ = host(batch), np.asarray(a_next)
    for b in range(B):
        joint = a_[b][b_.next_alive[b]].sum()
        if not per_agent:
            q = min(p * (b_.next_state[b].sum() + joint) for p in (1.0, 0.5))
            close(y[b], b_.reward[b] + GAMMA * (1 - b_.terminated[b]) * q)
            continue
        for i in range(N):
            extra = np.asarray(own)[b, i].sum()
            q = min(p * (b_.next_state[b].sum() + joint + extra) for p in (1.0, 0.5))
            keep = (1 - b_.terminated[b]) * b_.next_alive[b, i]
            close(y[b, i], b_.agent_reward[b, i] + GAMMA * keep * q)


@pytest.mark.parametrize("per_agent", [False, True])
def test_maddpg_critic_loss_of_the_team_or_of_each_alive_agent(per_agent):
    batch = batch_with_variety(jax.random.key(9))
    own = jax.random.normal(jax.random.key(10), (B, N, 3)) if per_agent else None
    y = jax.random.normal(jax.random.key(11), (B, N) if per_agent else (B,))
    loss, pred = maddpg.critic_loss(maddpg_q, CRITICS, own, batch, y)
    b_, y_ = host(batch), np.asarray(y)
    total = 0.0
    for b in range(B):
        base = b_.state[b].sum() + b_.actions[b][b_.alive[b]].sum()
        if not per_agent:
            total += b_.weights[b] * sum((p * base - y_[b]) ** 2 for p in (1.0, 0.5))
            close(pred[b], base)
            continue
        for i in np.flatnonzero(b_.alive[b]):
            value = base + np.asarray(own)[b, i].sum()
            total += b_.weights[b] * sum((p * value - y_[b, i]) ** 2 for p in (1.0, 0.5))
            close(pred[b, i], value)
    close(loss, total / (b_.alive.sum() if per_agent else B))


def test_maddpg_actor_objective_replaces_only_agent_is_action():
    batch = batch_with_variety(jax.random.key(12))
    actions = random_actions(13)
    obj = maddpg.actor_objective(maddpg_q, 1.0, None, batch, actions)
    b_, a_ = host(batch), np.asarray(actions)
    values = []
    for b in range(B):
        for i in np.flatnonzero(b_.alive[b]):
            joint = b_.actions[b].copy()
            joint[i] = a_[b, i]
            values.append(b_.state[b].sum() + joint[b_.alive[b]].sum())
    close(obj, np.mean(values))
