"""SQDDPG: coalition masking of the joint action with explicit membership, the Shapley Q
reading only the coalition, hand-computed targets from the network's weights and the losses
on a stand-in, and the critic's fit."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.algos import SQDDPGConfig, make_sqddpg, networks, shapley, sqddpg
from jaxswarm.algos.sqddpg import coalition_joints, shapley_q
from tests.algos.conftest import (
    CRITICS,
    GAMMA,
    OBS,
    PLAIN,
    STATE,
    B,
    K,
    N,
    assert_critic_fits_a_fixed_batch,
    batch_with_variety,
    close,
    host,
    jit_update,
    make_batch,
    random_actions,
)
from tests.helpers import numpy_dense, numpy_mlp

SMALL = SQDDPGConfig(
    actor_hidden=(16,), critic_hidden=(16, 8), gamma=0.9, num_coalitions=K, **PLAIN
)
TEAM = N * OBS + 1  # the camp's raw observations and the clock


def critic(seed=0):
    return networks.MarginalCritic(TEAM, N, (16, 8), 2, rngs=networks.Rngs(seed))


def contribution(net: networks.MarginalCritic, team, joint, members, agent) -> float:
    """Φ̂ in numpy from the network's weights: the MLP on [team, joint, membership, one-hot]."""
    x = np.concatenate([np.asarray(joint).reshape(-1), members, np.eye(N)[agent]])
    h = np.maximum(numpy_dense(net.state_in, team) + numpy_dense(net.joint_in, x), 0)
    return float(numpy_mlp(net.rest, h)[0])


def test_coalition_joints_zero_every_action_outside_the_coalition_and_flag_its_members():
    order = jnp.array([[2, 0, 3, 1]])  # one sample: agent 2 first, then 0, 3, 1
    rank = jnp.argsort(order, axis=-1).astype(jnp.float32) / N
    alive = jnp.ones(N, bool)
    masks = shapley.masks_from_ranks(rank, alive)  # [1, N, N]
    actions = jax.random.uniform(jax.random.key(0), (N, 2), minval=-1.0, maxval=1.0)
    joint, members = coalition_joints(masks, jnp.broadcast_to(actions, (N, N, 2)))
    joint, members, actions = np.asarray(joint[0]), np.asarray(members[0]), np.asarray(actions)
    position = {int(agent): p for p, agent in enumerate(order[0])}
    for i in range(N):
        for j in range(N):
            kept = position[j] <= position[i]  # j before i in the order, or j == i
            np.testing.assert_array_equal(joint[i, j], actions[j] if kept else np.zeros(2))
            assert members[i, j] == float(kept)


def test_shapley_q_reads_only_the_coalition_and_the_agent():
    """∂Q^Φ_i/∂a_j = 0 for every j outside C_{k,i} ∪ {i} (one sample), and a UAV not alive
    gets no credit."""
    net = critic()
    alive = jnp.array([True, True, True, False])
    masks = shapley.coalition_masks(jax.random.key(1), alive, 1)  # [1, N, N]
    team = jax.random.normal(jax.random.key(2), (1, TEAM))
    actions = jax.random.uniform(jax.random.key(3), (N, 2), minval=-1, maxval=1)

    def q(a):
        joints = jnp.broadcast_to(a, (1, N, N, 2))
        return shapley_q(net, team, joints, alive[None], masks[None])[0]

    jac = np.abs(np.asarray(jax.jit(jax.jacobian(q))(actions))).sum(-1)  # [i, j]
    members = np.asarray(masks[0]) | np.eye(N, dtype=bool)
    for i in range(3):
        assert np.all(jac[i][~members[i]] == 0) and jac[i, i] > 0
    assert float(jax.jit(q)(actions)[3]) == 0.0 and np.all(jac[3] == 0)


@pytest.fixture(scope="module")
def built():
    """SQDDPG with twin critics (the targets take their minimum) and its compiled update."""
    algo = make_sqddpg(dataclasses.replace(SMALL, num_critics=2), OBS, STATE, N)
    return algo, algo.init(jax.random.key(0)), jit_update(algo)


def test_hand_computed_targets(built):
    """y = R + γ (1 − terminated) Σ_i alive′_i (1/K) Σ_k Φ̄(o′, τ′, μ̄(o′) ⊙ 1[C′_{k,i} ∪ {i}],
    1[C′_{k,i} ∪ {i}], i), the coalitions those the update draws for the next state (the
    minimum over the target critics), computed one (transition, agent, sample) at a time."""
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
    b_ = host(batch)
    ys = []
    for b in range(B):
        team = np.concatenate([b_.next_obs[b].reshape(-1), [b_.next_clock[b]]])
        masks = np.asarray(shapley.coalition_masks(keys[b], batch.next_alive[b], K))
        totals = []
        for net in nets:
            total = 0.0
            for i in np.flatnonzero(b_.next_alive[b]):
                for k in range(K):
                    keep = masks[k, i] | (np.arange(N) == i)
                    joint = np.where(keep[:, None], a_next[b], 0.0)
                    total += contribution(net, team, joint, keep.astype(float), i) / K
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


# ----------------------------------------------------------- the losses, by hand
class MarginalStandIn:
    """Φ̂(team, a_C, 1_C, i) = p Σ team + Σ of the coalition's (masked) joint action + Σ of
    its membership flags / 10 + i."""

    def __init__(self, p):
        self.p = p

    def encode(self, team):
        return self.p * jnp.sum(team, -1, keepdims=True)

    def contribution(self, z, joint, members, agent):
        index = jnp.sum(agent * jnp.arange(agent.shape[-1]), -1)
        return z[..., 0] + jnp.sum(joint, (-2, -1)) + jnp.sum(members, -1) / 10 + index


def sqddpg_q_np(p, team, joint, alive, masks):
    """Q^Φ_i f32[N] by hand for one transition: joint f32[N, N, 2] (agent i's joint action)."""
    q = np.zeros(N)
    for i in np.flatnonzero(alive):
        phi = []
        for k in range(masks.shape[0]):
            members = [j for j in range(N) if masks[k, i, j] or j == i]
            value = p * team.sum() + sum(joint[i, j].sum() for j in members)
            phi.append(value + len(members) / 10 + i)
        q[i] = np.mean(phi)
    return q


def team_np(b_, b, next_=False):
    obs, clock = (b_.next_obs, b_.next_clock) if next_ else (b_.obs, b_.clock)
    return np.concatenate([obs[b].reshape(-1), [clock[b]]])


def test_sqddpg_targets_and_critic_loss_of_the_teams_shapley_q():
    batch = batch_with_variety(jax.random.key(14))
    masks = shapley.sample_masks(jax.random.key(15), batch.alive, K)
    masks_next = shapley.sample_masks(jax.random.key(16), batch.next_alive, K)
    a_next = random_actions(17)
    inputs = lambda o, c: sqddpg.team_inputs(lambda x: x, o, c)
    team, team_next = inputs(batch.obs, batch.clock), inputs(batch.next_obs, batch.next_clock)
    y = sqddpg.targets(MarginalStandIn, CRITICS, team_next, a_next, masks_next, batch, GAMMA)
    loss, pred = sqddpg.critic_loss(MarginalStandIn, CRITICS, team, batch, y, masks)
    b_, a_, y_ = host(batch), np.asarray(a_next), np.asarray(y)
    m_, mn_ = np.asarray(masks), np.asarray(masks_next)
    total = 0.0
    for b in range(B):

        def team_q(p, t, a, alive, m):
            return sqddpg_q_np(p, t, np.broadcast_to(a, (N, N, 2)), alive, m).sum()

        args = (team_np(b_, b, True), a_[b], b_.next_alive[b], mn_[b])
        q_next = min(team_q(p, *args) for p in (1.0, 0.5))
        close(y[b], b_.reward[b] + GAMMA * (1 - b_.terminated[b]) * q_next)
        qs = [team_q(p, team_np(b_, b), b_.actions[b], b_.alive[b], m_[b]) for p in (1.0, 0.5)]
        total += b_.weights[b] * sum((q - y_[b]) ** 2 for q in qs)
        close(pred[b], qs[0])
    close(loss, total / B)


def test_sqddpg_actor_objective_values_every_agents_current_action_and_moves_only_its_own():
    batch = batch_with_variety(jax.random.key(18))
    masks = shapley.sample_masks(jax.random.key(19), batch.alive, K)
    actions = random_actions(20)
    team = sqddpg.team_inputs(lambda x: x, batch.obs, batch.clock)
    obj = sqddpg.actor_objective(MarginalStandIn(1.0), team, batch, actions, masks)
    b_, a_ = host(batch), np.asarray(actions)
    values = []
    for b in range(B):
        joints = np.broadcast_to(a_[b], (N, N, 2))  # everyone's current action
        q = sqddpg_q_np(1.0, team_np(b_, b), joints, b_.alive[b], np.asarray(masks)[b])
        values += list(q[b_.alive[b]])
    close(obj, np.mean(values))
    # agent i's term moves a_i alone: the objective's gradient is that of the agents' own
    # terms (here 1 per coalition sample that holds the agent, i.e. every one)
    grad = jax.grad(lambda a: sqddpg.actor_objective(MarginalStandIn(1.0), team, batch, a, masks))(
        actions
    )
    alive = np.asarray(batch.alive)
    want = np.where(alive[..., None], 1.0 / alive.sum(), 0.0)
    close(grad, np.broadcast_to(want, grad.shape))
