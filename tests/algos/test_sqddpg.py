"""SQDDPG: coalition masking of the joint action, hand-computed Shapley Q targets, and the
critic's fit."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm import networks, shapley
from jaxswarm.algos import SQDDPGConfig, make_sqddpg
from jaxswarm.algos.sqddpg import coalition_joints, shapley_q
from tests.algos.test_smfmarl import (
    OBS,
    PLAIN,
    STATE,
    B,
    N,
    assert_critic_fits_a_fixed_batch,
    make_batch,
)
from tests.helpers import numpy_dense, numpy_mlp

K = 3
SMALL = SQDDPGConfig(
    actor_hidden=(16,), critic_hidden=(16, 8), gamma=0.9, num_coalitions=K, **PLAIN
)


def critic(seed=0):
    return networks.MarginalCritic(STATE, N, (16, 8), 2, rngs=networks.Rngs(seed))


def contribution(net: networks.MarginalCritic, state, joint, agent) -> float:
    """Φ̂(s, joint, agent) in numpy from the network's weights: the MLP on [s, joint, one-hot]."""
    x = np.concatenate([np.asarray(joint).reshape(-1), np.eye(N)[agent]])
    h = np.maximum(numpy_dense(net.state_in, state) + numpy_dense(net.joint_in, x), 0)
    return float(numpy_mlp(net.rest, h)[0])


def test_coalition_joints_zero_every_action_outside_the_coalition_and_the_agent():
    order = jnp.array([[2, 0, 3, 1]])  # one sample: agent 2 first, then 0, 3, 1
    rank = jnp.argsort(order, axis=-1).astype(jnp.float32) / N
    alive = jnp.ones(N, bool)
    masks = shapley.masks_from_ranks(rank, alive)  # [1, N, N]
    actions = jax.random.uniform(jax.random.key(0), (N, 2), minval=0.5, maxval=1.0)
    joints = np.asarray(coalition_joints(masks, jnp.broadcast_to(actions, (N, N, 2)))[0])
    actions = np.asarray(actions)
    position = {int(agent): p for p, agent in enumerate(order[0])}
    for i in range(N):
        for j in range(N):
            kept = position[j] <= position[i]  # j before i in the order, or j == i
            np.testing.assert_array_equal(joints[i, j], actions[j] if kept else np.zeros(2))


def test_shapley_q_reads_only_the_coalition_and_the_agent():
    """∂Q^Φ_i/∂a_j = 0 for every j outside C_{k,i} ∪ {i} (one sample), and a UAV not alive
    gets no credit."""
    net = critic()
    alive = jnp.array([True, True, True, False])
    masks = shapley.coalition_masks(jax.random.key(1), alive, 1)  # [1, N, N]
    state = jax.random.normal(jax.random.key(2), (1, STATE))
    actions = jax.random.uniform(jax.random.key(3), (N, 2), minval=-1, maxval=1)

    def q(a):
        joints = jnp.broadcast_to(a, (1, N, N, 2))
        return shapley_q(net, state, joints, alive[None], masks[None])[0]

    jac = np.abs(np.asarray(jax.jit(jax.jacobian(q))(actions))).sum(-1)  # [i, j]
    members = np.asarray(masks[0]) | np.eye(N, dtype=bool)
    for i in range(3):
        assert np.all(jac[i][~members[i]] == 0) and jac[i, i] > 0
    assert float(jax.jit(q)(actions)[3]) == 0.0 and np.all(jac[3] == 0)


@pytest.fixture(scope="module")
def built():
    """SQDDPG with twin critics (the targets take their minimum) and its compiled update."""
    algo = make_sqddpg(dataclasses.replace(SMALL, num_critics=2), OBS, STATE, N)
    return algo, algo.init(jax.random.key(0)), jax.jit(algo.update)


def test_hand_computed_targets(built):
    """y = R + γ (1 − terminated) Σ_i alive′_i (1/K) Σ_k Φ̄(s′, μ̄(o′) ⊙ 1[C′_{k,i} ∪ {i}], i),
    the coalitions those the update draws for the next state (the minimum over the target
    critics), computed one (transition, agent, sample) at a time."""
    algo, state, update = built
    batch = make_batch(jax.random.key(1), reward=2.0)
    batch = batch._replace(next_alive=batch.next_alive.at[:, 0].set(False))
    key = jax.random.key(2)
    _, metrics, priorities = update(state, batch, key)

    graphdef, _ = networks.split(critic())
    nets = [
        networks.merge(graphdef, jax.tree.map(lambda x, c=c: x[c], state.critic_target))
        for c in range(2)
    ]
    key_next = jax.random.split(key, 3)[1]
    keys = jax.random.split(key_next, B)
    a_next = np.asarray(algo.policy(state.actor_target, batch.next_obs, None))
    next_state, next_alive = np.asarray(batch.next_state), np.asarray(batch.next_alive)
    ys = []
    for b in range(B):
        masks = np.asarray(shapley.coalition_masks(keys[b], batch.next_alive[b], K))
        totals = []
        for net in nets:
            total = 0.0
            for i in np.flatnonzero(next_alive[b]):
                for k in range(K):
                    keep = (masks[k, i] | (np.arange(N) == i))[:, None]
                    joint = np.where(keep, a_next[b], 0.0)
                    total += contribution(net, next_state[b], joint, i) / K
            totals.append(total)
        ys.append(2.0 + 0.9 * min(totals))
    np.testing.assert_allclose(metrics["target_mean"], np.mean(ys), rtol=1e-5)
    assert priorities.shape == (B,) and bool(jnp.all(priorities >= 0))


def test_termination_stops_the_bootstrap(built):
    _, state, update = built
    batch = make_batch(jax.random.key(3), terminated=1.0, reward=2.0)
    _, metrics, _ = update(state, batch, jax.random.key(4))
    np.testing.assert_allclose(metrics["target_mean"], 2.0, rtol=1e-6)  # y = R


def test_critic_loss_decreases_on_a_fixed_batch():
    algo = make_sqddpg(dataclasses.replace(SMALL, critic_lr=3e-3), OBS, STATE, N)
    assert_critic_fits_a_fixed_batch(algo, algo.init(jax.random.key(0)), 5)


def test_config_validation():
    with pytest.raises(ValueError, match=r"sqddpg\.num_coalitions"):
        SQDDPGConfig(num_coalitions=0)
    with pytest.raises(ValueError, match=r"sqddpg\.tau"):
        SQDDPGConfig(tau=0.0)
