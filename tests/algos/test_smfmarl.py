"""SMFMARL (docs/model.md §2.3): actor gradient structure, targets, fresh coalitions, K = 0."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.algos import SMFMARLConfig, make_smfmarl, networks, shapley, smfmarl_team
from jaxswarm.algos.common import team_mean
from jaxswarm.algos.smfmarl_team import coalition_actor_values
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
    critic_view="team", actor_hidden=(16,), critic_hidden=(16,), head_width=8, embed_dim=4,
    gamma=0.99, **PLAIN,
)  # fmt: skip


@pytest.fixture(
    scope="module",
    params=[("coalition_td", 1), ("sum_td", 1), ("coalition_td", 2)],
    ids=lambda p: "-".join(map(str, p)),
)
def algo(request):
    critic_loss, num_critics = request.param
    config = dataclasses.replace(
        SMALL,
        critic_loss=critic_loss,
        num_critics=num_critics,
        target_noise=0.1 * (num_critics - 1),
    )
    algo = make_smfmarl(config, OBS, STATE, N)
    return algo, algo.init(jax.random.key(0)), jit_update(algo), config


def test_actor_term_of_agent_i_has_no_gradient_wrt_teammates():
    masks = shapley.coalition_masks(jax.random.key(1), jnp.ones(5, bool), 3)
    value = lambda mean, frac: jnp.sin(mean[..., 0]) * (1 + frac) + mean[..., 1] ** 2
    actions = jax.random.uniform(jax.random.key(2), (5, 2), minval=-1, maxval=1)
    jac = jax.jacobian(lambda a: coalition_actor_values(value, masks, a))(actions)  # [K,N,N,d]
    for i in range(5):
        for j in range(5):
            block = np.asarray(jac[:, i, j])
            if i == j:
                assert np.abs(block).max() > 1e-3
            else:
                np.testing.assert_array_equal(block, 0.0)


def test_target_bootstraps_on_truncation_not_on_termination(algo):
    algo, state, update, _ = algo
    key = jax.random.key(3)
    _, done, _ = update(state, make_batch(key, terminated=1.0, reward=2.0), key)
    _, going, _ = update(state, make_batch(key, terminated=0.0, reward=2.0), key)
    np.testing.assert_allclose(done["target_mean"], 2.0, rtol=1e-6)  # y = R exactly
    assert abs(float(going["target_mean"]) - 2.0) > 1e-4  # y = R + γ v̄(s′)


def test_hand_computed_target_and_priorities():
    """K = 0: y = R + γ v̄(s′, τ′, m̄′, N′/N) and priority |y − v(s, τ, m̄, N/N)|, m̄ the mean of the
    alive agents' member features φ(o_j, a_j) (the target actor's actions at s′)."""
    from jaxswarm.algos import networks

    config = dataclasses.replace(SMALL, num_coalitions=0, gamma=0.9)
    algo = make_smfmarl(config, OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    batch = make_batch(jax.random.key(4), reward=0.7)
    _, metrics, priorities = jit_update(algo)(state, batch, jax.random.key(5))

    critic_def, _ = networks.split(
        networks.MeanFieldCritic(
            STATE + 1, (16,), 8, 2, rngs=networks.Rngs(0), obs_dim=OBS, embed_dim=4
        )
    )
    first = lambda p: jax.tree.map(lambda x: x[0], p)  # critics are stacked (num_critics)
    timed = lambda s, c: jnp.concatenate([s, c[None]])  # the state and the clock
    target, critic = (
        networks.merge(critic_def, first(p)) for p in (state.critic_target, state.critic)
    )
    a_next = algo.policy(state.actor_target, batch.next_obs, None)
    items_next = np.asarray(target.items(batch.next_obs, a_next))
    items_now = np.asarray(critic.items(batch.obs, batch.actions))
    alive_next = np.asarray(batch.next_alive)
    for b in range(B):
        live = alive_next[b]
        mean_next = items_next[b][live].mean(0)
        v_next = float(
            target(
                timed(batch.next_state[b], batch.next_clock[b]),
                jnp.asarray(mean_next),
                jnp.asarray(live.sum() / N),
            )
        )
        y = 0.7 + 0.9 * v_next
        live_now = np.asarray(batch.alive[b])
        mean_now = items_now[b][live_now].mean(0)
        v_now = float(
            critic(
                timed(batch.state[b], batch.clock[b]),
                jnp.asarray(mean_now),
                jnp.asarray(live_now.sum() / N),
            )
        )
        np.testing.assert_allclose(priorities[b], abs(y - v_now), rtol=1e-4, atol=1e-5)
        if b == 0:
            ys = [y]
        else:
            ys.append(y)
    np.testing.assert_allclose(metrics["target_mean"], np.mean(ys), rtol=1e-5)


def test_updates_with_different_keys_draw_different_coalitions(algo):
    algo, state, update, _ = algo
    batch = make_batch(jax.random.key(6))
    _, m1, _ = update(state, batch, jax.random.key(7))
    _, m2, _ = update(state, batch, jax.random.key(8))
    _, m1_again, _ = update(state, batch, jax.random.key(7))
    # The actor objective depends on the coalitions drawn (so does the coalition-TD critic loss;
    # sum_td's prediction telescopes to v(all) - v(empty), whatever the draw).
    assert float(m1["actor_loss"]) != float(m2["actor_loss"])
    assert float(m1["actor_loss"]) == float(m1_again["actor_loss"])


def test_critic_loss_decreases_on_a_fixed_batch(algo):
    algo, state, _, config = algo
    config = dataclasses.replace(config, critic_lr=3e-3)
    assert_critic_fits_a_fixed_batch(make_smfmarl(config, OBS, STATE, N), state, 9)


def test_k0_is_plain_mean_field():
    config = dataclasses.replace(SMALL, num_coalitions=0)
    algo = make_smfmarl(config, OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    batch = make_batch(jax.random.key(10), terminated=1.0, reward=0.5)
    _, metrics, priorities = jit_update(algo)(state, batch, jax.random.key(11))
    # K = 0 regresses only v(s, ā, N_alive/N) onto y = R: the loss is the mean squared priority.
    np.testing.assert_allclose(metrics["critic_loss"], jnp.mean(priorities**2), rtol=1e-5)
    mean, count = team_mean(batch.actions, batch.alive)
    np.testing.assert_allclose(count, 3.0)
    np.testing.assert_allclose(mean, batch.actions[:, :3].mean(1), rtol=1e-6)


def test_config_validation():
    with pytest.raises(ValueError, match="num_coalitions"):
        SMFMARLConfig(num_coalitions=-1)
    with pytest.raises(ValueError, match="gamma"):
        SMFMARLConfig(gamma=1.0)
    with pytest.raises(ValueError, match="critic_loss"):
        SMFMARLConfig(critic_loss="huber")


def test_coalition_value_is_the_critic_at_the_coalitions_mean_field():
    algo = make_smfmarl(SMALL, OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    batch = make_batch(jax.random.key(12))
    obs, s, actions, clock = batch.obs[0], batch.state[0], batch.actions[0], batch.clock[0]
    value = algo.coalition_value(state, obs, s, clock, actions)
    critic = networks.merge(
        networks.split(
            networks.MeanFieldCritic(
                STATE + 1, (16,), 8, 2, rngs=networks.Rngs(0), obs_dim=OBS, embed_dim=4
            )
        )[0],
        jax.tree.map(lambda x: x[0], state.critic),
    )
    member = jnp.array([False, True, True, False])
    items = critic.items(obs, actions)
    z = critic.encode(jnp.concatenate([s, clock[None]]))
    want = critic.head(z, items[1:3].mean(0), jnp.asarray(2 / N))
    np.testing.assert_allclose(value(member), want, rtol=1e-5)
    # Sampled Shapley credits of the learnt value telescope to v(all alive) - v(empty).
    alive = batch.alive[0]
    credit = shapley.sampled_shapley(value, jax.random.key(13), alive, 16)
    np.testing.assert_allclose(
        jnp.sum(credit), value(alive) - value(jnp.zeros(N, bool)), rtol=1e-4, atol=1e-6
    )


# ----------------------------------------------------------- the losses, by hand
class FieldStandIn:
    """v(s, τ, m, c) = p (Σ s + τ) + Σ m + 3 c, the coalition's items its actions."""

    def __init__(self, p):
        self.p = p

    def items(self, obs, actions):
        return actions

    def encode(self, state):
        return self.p * jnp.sum(state, -1, keepdims=True)

    def head(self, z, mean, frac):
        return z[..., 0] + jnp.sum(mean, -1) + 3.0 * frac


def v_np(p, state, clock, members, actions):
    return p * (state.sum() + clock) + mean_of(actions, members).sum() + 3.0 * len(members) / N


def coalition(masks, k, i):
    return list(np.flatnonzero(masks[k, i]))


@pytest.mark.parametrize("sum_td", [False, True])
def test_smfmarl_team_targets_bootstrap_the_grand_coalition_or_the_summed_credits(sum_td):
    batch = batch_with_variety(jax.random.key(21))
    a_next = random_actions(22)
    masks_next = shapley.sample_masks(jax.random.key(23), batch.next_alive, K) if sum_td else None
    y = smfmarl_team.targets(FieldStandIn, CRITICS, a_next, masks_next, batch, GAMMA)
    b_, a_ = host(batch), np.asarray(a_next)
    for b in range(B):
        live = list(np.flatnonzero(b_.next_alive[b]))
        s, c = b_.next_state[b], b_.next_clock[b]
        if sum_td:  # Σ_i Q^sh_i telescopes to v(all alive) − v(∅): p (Σ s′ + τ′) cancels
            v_next = v_np(0.0, s, c, live, a_[b])
        else:
            v_next = min(v_np(p, s, c, live, a_[b]) for p in (1.0, 0.5))
        close(y[b], b_.reward[b] + GAMMA * (1 - b_.terminated[b]) * v_next)


def test_smfmarl_team_coalition_td_regresses_every_distinct_sampled_coalition_once():
    batch = batch_with_variety(jax.random.key(24))
    masks = shapley.sample_masks(jax.random.key(25), batch.alive, K)
    y = jax.random.normal(jax.random.key(26), (B,))
    loss, (z, v_all) = smfmarl_team.critic_loss(FieldStandIn, CRITICS, batch, y, masks, K, False)
    b_, m_, y_ = host(batch), np.asarray(masks), np.asarray(y)
    total = 0.0
    for b in range(B):
        alive = np.flatnonzero(b_.alive[b])
        for p in (1.0, 0.5):
            s, c = b_.state[b], b_.clock[b]
            errors = [
                (v_np(p, s, c, coalition(m_[b], k, i), b_.actions[b]) - y_[b]) ** 2
                for k in range(K)
                for i in alive
            ]
            grand = v_np(p, s, c, list(alive), b_.actions[b])
            total += b_.weights[b] * (sum(errors) + K * (grand - y_[b]) ** 2) / (K * len(alive) + K)
        close(v_all[b], v_np(1.0, b_.state[b], b_.clock[b], list(alive), b_.actions[b]))
        close(z[b], b_.state[b].sum() + b_.clock[b])
    close(loss, total / B)


def test_smfmarl_team_actor_objective_values_agent_i_joining_its_sampled_coalitions():
    batch = batch_with_variety(jax.random.key(27))
    masks = shapley.sample_masks(jax.random.key(28), batch.alive, K)
    actions = random_actions(29)
    critic = FieldStandIn(1.0)
    z = critic.encode(jnp.concatenate([batch.state, batch.clock[:, None]], -1))
    obj = smfmarl_team.actor_objective(critic, z, batch, masks, actions)
    b_, m_, a_ = host(batch), np.asarray(masks), np.asarray(actions)
    values = [
        v_np(1.0, b_.state[b], b_.clock[b], coalition(m_[b], k, i) + [i], a_[b])
        for b in range(B)
        for k in range(K)
        for i in np.flatnonzero(b_.alive[b])
    ]
    close(obj, np.mean(values))
