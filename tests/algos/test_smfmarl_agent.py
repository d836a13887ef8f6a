"""SMFMARL with the per-agent decomposed coalition value (critic_view = "agent")."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.algos import SMFMARLConfig, make_smfmarl, networks, shapley, smfmarl_agent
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
    mean_of,
    random_actions,
)

SMALL = SMFMARLConfig(
    actor_hidden=(16,), critic_hidden=(16,), head_width=8, critic_view="agent", gamma=0.9,
    member_weight=1.0, **PLAIN,
)  # fmt: skip


@pytest.fixture(scope="module")
def built():
    algo = make_smfmarl(SMALL, OBS, STATE, N)
    return algo, algo.init(jax.random.key(0)), jit_update(algo)


def test_hand_computed_targets_bootstrap_in_the_grand_coalition(built):
    """y_j = r_j + γ (1 − terminated) alive′_j q̄(o′_j, ā′_j, m′, N′/N, τ′), m′ the mean target
    action of the alive agents at s′; a UAV removed in the step has no future."""
    algo, state, update = built
    batch = make_batch(jax.random.key(1), reward=2.0)
    next_alive = batch.next_alive.at[:, 0].set(False)
    batch = batch._replace(next_alive=next_alive, agent_reward=batch.agent_reward.at[:, 1].set(1.0))
    _, metrics, _ = update(state, batch, jax.random.key(2))

    critic_def, _ = networks.split(networks.MemberCritic(OBS, (16,), 8, rngs=networks.Rngs(0)))
    target = networks.merge(critic_def, jax.tree.map(lambda x: x[0], state.critic_target))
    a_next = np.asarray(algo.policy(state.actor_target, batch.next_obs, None))
    ys = []
    for b in range(B):
        live = np.asarray(next_alive[b])
        mean = a_next[b][live].mean(0)
        field = target.field_term(jnp.asarray(mean), jnp.asarray(live.sum() / N))
        for j in np.flatnonzero(np.asarray(batch.alive[b])):
            p = target.members(batch.next_obs[b, j], jnp.asarray(a_next[b, j]), batch.next_clock[b])
            future = float(target.q(p, field)) if live[j] else 0.0
            ys.append(float(batch.agent_reward[b, j]) + 0.9 * future)
    np.testing.assert_allclose(metrics["target_mean"], np.mean(ys), rtol=1e-5)


def test_termination_stops_the_bootstrap(built):
    _, state, update = built
    batch = make_batch(jax.random.key(3), terminated=1.0, reward=2.0)
    _, metrics, _ = update(state, batch, jax.random.key(5))
    np.testing.assert_allclose(metrics["target_mean"], 2.0 / N, rtol=1e-6)


def test_critic_loss_decreases_on_a_fixed_batch(built):
    _, state, _ = built
    algo = make_smfmarl(dataclasses.replace(SMALL, critic_lr=3e-3), OBS, STATE, N)
    assert_critic_fits_a_fixed_batch(algo, state, 4)


def test_config_validation():
    with pytest.raises(ValueError, match="critic_view"):
        SMFMARLConfig(critic_view="both")
    with pytest.raises(ValueError, match="member_weight"):
        SMFMARLConfig(critic_view="agent", member_weight=-1.0)
    with pytest.raises(ValueError, match="critic_members"):
        SMFMARLConfig(critic_members="some")


def test_member_weight_scales_only_the_members_term(built):
    """The actor objective is linear in member_weight: own term + w · members' term."""
    _, state, _ = built
    batch = make_batch(jax.random.key(6))
    objective = {}
    for w in (0.0, 1.0, 2.0):
        algo = make_smfmarl(dataclasses.replace(SMALL, member_weight=w), OBS, STATE, N)
        objective[w] = float(jit_update(algo)(state, batch, jax.random.key(7))[1]["q_mean"])
    members = objective[1.0] - objective[0.0]
    assert abs(members) > 1e-6
    np.testing.assert_allclose(objective[2.0], objective[0.0] + 2 * members, rtol=1e-4, atol=1e-6)


def test_k0_is_mean_field_alone():
    """K = 0: every member regresses q(o_j, a_j, m_all, N_alive / N) onto its own target, with
    no coalition draws (the update does not depend on its key)."""
    config = dataclasses.replace(SMALL, num_coalitions=0)
    algo = make_smfmarl(config, OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    batch = make_batch(jax.random.key(8), terminated=1.0, reward=2.0)
    update = jit_update(algo)
    _, metrics, _ = update(state, batch, jax.random.key(1))
    _, metrics_other_key, _ = update(state, batch, jax.random.key(2))
    np.testing.assert_array_equal(metrics["critic_loss"], metrics_other_key["critic_loss"])
    critic_def, _ = networks.split(networks.MemberCritic(OBS, (16,), 8, rngs=networks.Rngs(0)))
    critic = networks.merge(critic_def, jax.tree.map(lambda x: x[0], state.critic))
    errors = []
    for b in range(B):
        alive = np.asarray(batch.alive[b])
        mean = jnp.asarray(np.asarray(batch.actions[b])[alive].mean(0))
        field = critic.field_term(mean, jnp.asarray(alive.sum() / N))
        for j in np.flatnonzero(alive):
            p = critic.members(batch.obs[b, j], batch.actions[b, j], batch.clock[b])
            q = float(critic.q(p, field))
            errors.append((q - float(batch.agent_reward[b, j])) ** 2)
    np.testing.assert_allclose(metrics["critic_loss"], np.mean(errors), rtol=1e-5)


def test_coalition_value_is_the_sum_of_the_members_values(built):
    algo, state, _ = built
    batch = make_batch(jax.random.key(9))
    obs, actions, clock = batch.obs[0], batch.actions[0], batch.clock[0]
    value = algo.coalition_value(state, obs, batch.state[0], clock, actions)
    critic_def, _ = networks.split(networks.MemberCritic(OBS, (16,), 8, rngs=networks.Rngs(0)))
    critic = networks.merge(critic_def, jax.tree.map(lambda x: x[0], state.critic))
    member = jnp.array([True, False, True, True])
    field = critic.field_term(actions[np.asarray(member)].mean(0), jnp.asarray(3 / N))
    want = sum(float(critic.q(critic.members(obs[j], actions[j], clock), field)) for j in (0, 2, 3))
    np.testing.assert_allclose(value(member), want, rtol=1e-5)
    assert float(value(jnp.zeros(N, bool))) == 0.0  # the empty coalition has no members


def test_joining_critic_regresses_only_the_member_who_joins():
    """critic_members "joining": for each sample k and alive agent i, q(o_i, a_i, m, c) at the
    mean field of C_{k,i} ∪ {i} (buffer actions) regresses onto y_i, here r_i (terminated);
    the actor reads the same values as with "all"."""
    config = dataclasses.replace(SMALL, member_weight=0.0, critic_members="joining")
    algo = make_smfmarl(config, OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    batch = make_batch(jax.random.key(10), terminated=1.0, reward=2.0)
    batch = batch._replace(agent_reward=jax.random.normal(jax.random.key(11), (B, N)))
    key = jax.random.key(12)
    _, metrics, _ = jit_update(algo)(state, batch, key)

    critic_def, _ = networks.split(networks.MemberCritic(OBS, (16,), 8, rngs=networks.Rngs(0)))
    critic = networks.merge(critic_def, jax.tree.map(lambda x: x[0], state.critic))
    k = config.num_coalitions
    keys = jax.random.split(jax.random.split(key)[0], B)  # the update's coalition draws
    per_transition = []
    for b in range(B):
        alive = np.asarray(batch.alive[b])
        u = np.asarray(shapley.coalition_ranks(keys[b], batch.alive[b], k))
        actions = np.asarray(batch.actions[b])
        errors = []
        for s in range(k):
            for i in np.flatnonzero(alive):
                members = alive & (u[s] < u[s, i]) | (np.arange(N) == i)
                field = critic.field_term(jnp.asarray(actions[members].mean(0)), members.sum() / N)
                p = critic.members(batch.obs[b, i], batch.actions[b, i], batch.clock[b])
                q = float(critic.q(p, field))
                errors.append((q - float(batch.agent_reward[b, i])) ** 2)
        per_transition.append(np.mean(errors))
    np.testing.assert_allclose(metrics["critic_loss"], np.mean(per_transition), rtol=1e-5)

    every = make_smfmarl(dataclasses.replace(config, critic_members="all"), OBS, STATE, N)
    _, metrics_all, _ = jit_update(every)(state, batch, key)
    np.testing.assert_allclose(metrics_all["q_mean"], metrics["q_mean"], rtol=1e-6)
    assert abs(float(metrics_all["critic_loss"] - metrics["critic_loss"])) > 1e-4


# ----------------------------------------------------------- the losses, by hand
class MemberStandIn:
    """q(o_j, a_j, m, c, τ) = p (Σ o_j + 2 Σ a_j + 5 τ) + Σ m + 3 c."""

    def __init__(self, p):
        self.p = p

    def members(self, obs, actions, clock):
        clock = clock.reshape(clock.shape + (1,) * (obs.ndim - 1 - clock.ndim))
        return self.p * (jnp.sum(obs, -1) + 2 * jnp.sum(actions, -1) + 5 * clock)[..., None]

    def field_term(self, mean, frac):
        return (jnp.sum(mean, -1) + 3.0 * frac)[..., None]

    def q(self, p, f):
        return (p + f)[..., 0]


def q_member_np(p, o, a, members, actions, clock):
    own = p * (o.sum() + 2 * a.sum() + 5 * clock)
    return own + mean_of(actions, members).sum() + 3.0 * len(members) / N


def before(u, alive, k, i):
    """C_{k,i}: the alive agents before i in order k."""
    return [j for j in range(N) if alive[j] and u[k, j] < u[k, i]]


def test_smfmarl_agent_targets_bootstrap_each_agent_in_the_grand_coalition():
    batch = batch_with_variety(jax.random.key(30))
    a_next = random_actions(31)
    y = smfmarl_agent.targets(MemberStandIn, CRITICS, a_next, batch, GAMMA)
    b_, a_ = host(batch), np.asarray(a_next)
    for b in range(B):
        live = list(np.flatnonzero(b_.next_alive[b]))
        for i in range(N):
            args = (b_.next_obs[b, i], a_[b, i], live, a_[b], b_.next_clock[b])
            q = min(q_member_np(p, *args) for p in (1.0, 0.5))
            keep = (1 - b_.terminated[b]) * b_.next_alive[b, i]
            close(y[b, i], b_.agent_reward[b, i] + GAMMA * keep * q)


@pytest.mark.parametrize("members", ["joining", "all"])
def test_smfmarl_agent_critic_loss_of_the_joining_member_or_of_every_member(members):
    batch = batch_with_variety(jax.random.key(32))
    u = smfmarl_agent.ranks(jax.random.key(33), batch.alive, K)
    masks = smfmarl_agent.member_masks(u, batch.alive) if members == "all" else None
    y = jax.random.normal(jax.random.key(34), (B, N))
    loss, q_all = smfmarl_agent.critic_loss(MemberStandIn, CRITICS, batch, y, u, masks, members)
    b_, u_, y_ = host(batch), np.asarray(u), np.asarray(y)
    total = 0.0
    for b in range(B):
        alive = np.flatnonzero(b_.alive[b])
        for p in (1.0, 0.5):
            errors = []
            for k in range(K):
                for i in alive:
                    plus = before(u_[b], b_.alive[b], k, i) + [i]
                    regressed = plus if members == "all" else [i]
                    for j in regressed:
                        args = (b_.obs[b, j], b_.actions[b, j], plus, b_.actions[b], b_.clock[b])
                        q = q_member_np(p, *args)
                        errors.append((q - y_[b, j]) ** 2)
            total += b_.weights[b] * np.mean(errors)
        for j in range(N):
            args = (b_.obs[b, j], b_.actions[b, j], list(alive), b_.actions[b], b_.clock[b])
            want = q_member_np(1.0, *args)
            close(q_all[b, j], want)
    close(loss, total / B)


@pytest.mark.parametrize("member_weight", [0.0, 0.5])
def test_smfmarl_agent_actor_objective_adds_the_weighted_effect_on_the_members(member_weight):
    batch = batch_with_variety(jax.random.key(35))
    u = smfmarl_agent.ranks(jax.random.key(36), batch.alive, K)
    masks = smfmarl_agent.member_masks(u, batch.alive)
    actions = random_actions(37)
    obj = smfmarl_agent.actor_objective(MemberStandIn(1.0), batch, actions, u, masks, member_weight)
    b_, u_, a_ = host(batch), np.asarray(u), np.asarray(actions)
    values = []
    for b in range(B):
        for k in range(K):
            for i in np.flatnonzero(b_.alive[b]):
                plus = before(u_[b], b_.alive[b], k, i) + [i]
                c = b_.clock[b]
                value = q_member_np(1.0, b_.obs[b, i], a_[b, i], plus, a_[b], c)
                for j in plus[:-1]:
                    value += member_weight * q_member_np(
                        1.0, b_.obs[b, j], a_[b, j], plus, a_[b], c
                    )
                values.append(value)
    close(obj, np.mean(values))
