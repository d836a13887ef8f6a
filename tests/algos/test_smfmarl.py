"""SMFMARL losses (SPEC §2.3): actor gradient structure, targets, fresh coalitions, K = 0."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm import networks, shapley
from jaxswarm.algos import SMFMARLConfig, TeamBatch, make_smfmarl
from jaxswarm.algos.smfmarl import coalition_actor_values, team_mean

N, OBS, STATE, B = 4, 6, 10, 8
# one critic, no target smoothing, raw observations: targets a test can compute by hand
PLAIN = dict(egocentric=False, num_critics=1, target_noise=0.0)
SMALL = SMFMARLConfig(
    critic_view="team", actor_hidden=(16,), critic_hidden=(16,), head_width=8, embed_dim=4,
    gamma=0.99, **PLAIN,
)  # fmt: skip


def make_batch(key, terminated=0.0, reward=1.0):
    keys = jax.random.split(key, 6)
    alive = jnp.ones((B, N), bool).at[:, -1].set(False)
    return TeamBatch(
        obs=jax.random.normal(keys[0], (B, N, OBS)),
        state=jax.random.normal(keys[1], (B, STATE)),
        actions=jax.random.uniform(keys[2], (B, N, 2), minval=-1, maxval=1),
        alive=alive,
        reward=jnp.full(B, reward),
        agent_reward=jnp.full((B, N), reward / N),
        terminated=jnp.full(B, terminated),
        next_obs=jax.random.normal(keys[3], (B, N, OBS)),
        next_state=jax.random.normal(keys[4], (B, STATE)),
        next_alive=alive,
        done=jnp.full(B, terminated),
        weights=jnp.ones(B),
    )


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
    return algo, algo.init(jax.random.key(0)), jax.jit(algo.update), config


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
    """K = 0: y = R + γ v̄(s′, m̄′, N′/N) and priority |y − v(s, m̄, N/N)|, m̄ the mean of the
    alive agents' member features φ(o_j, a_j) (the target actor's actions at s′)."""
    from jaxswarm import networks

    config = dataclasses.replace(SMALL, num_coalitions=0, gamma=0.9)
    algo = make_smfmarl(config, OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    batch = make_batch(jax.random.key(4), reward=0.7)
    _, metrics, priorities = jax.jit(algo.update)(state, batch, jax.random.key(5))

    critic_def, _ = networks.split(
        networks.MeanFieldCritic(
            STATE, (16,), 8, 2, rngs=networks.Rngs(0), obs_dim=OBS, embed_dim=4
        )
    )
    first = lambda p: jax.tree.map(lambda x: x[0], p)  # critics are stacked (num_critics)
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
            target(batch.next_state[b], jnp.asarray(mean_next), jnp.asarray(live.sum() / N))
        )
        y = 0.7 + 0.9 * v_next
        live_now = np.asarray(batch.alive[b])
        mean_now = items_now[b][live_now].mean(0)
        v_now = float(
            critic(batch.state[b], jnp.asarray(mean_now), jnp.asarray(live_now.sum() / N))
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


def assert_critic_fits_a_fixed_batch(algo, state, seed: int) -> None:
    """200 updates on one terminal batch cut the critic loss tenfold (algo built with
    critic_lr 3e-3); shared by every algorithm's tests."""
    update = jax.jit(algo.update)
    batch = make_batch(jax.random.key(seed), terminated=1.0, reward=3.0)
    first = None
    for step in range(200):
        state, metrics, _ = update(state, batch, jax.random.key(step))
        first = float(metrics["critic_loss"]) if first is None else first
    assert float(metrics["critic_loss"]) < 0.1 * first


def test_critic_loss_decreases_on_a_fixed_batch(algo):
    algo, state, _, config = algo
    config = dataclasses.replace(config, critic_lr=3e-3)
    assert_critic_fits_a_fixed_batch(make_smfmarl(config, OBS, STATE, N), state, 9)


def test_k0_is_plain_mean_field():
    config = dataclasses.replace(SMALL, num_coalitions=0)
    algo = make_smfmarl(config, OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    batch = make_batch(jax.random.key(10), terminated=1.0, reward=0.5)
    _, metrics, priorities = jax.jit(algo.update)(state, batch, jax.random.key(11))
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
    obs, s, actions = batch.obs[0], batch.state[0], batch.actions[0]
    value = algo.coalition_value(state, obs, s, actions)
    critic = networks.merge(
        networks.split(
            networks.MeanFieldCritic(
                STATE, (16,), 8, 2, rngs=networks.Rngs(0), obs_dim=OBS, embed_dim=4
            )
        )[0],
        jax.tree.map(lambda x: x[0], state.critic),
    )
    member = jnp.array([False, True, True, False])
    items = critic.items(obs, actions)
    want = critic.head(critic.encode(s), items[1:3].mean(0), jnp.asarray(2 / N))
    np.testing.assert_allclose(value(member), want, rtol=1e-5)
    # Sampled Shapley credits of the learnt value telescope to v(all alive) - v(empty).
    alive = batch.alive[0]
    credit = shapley.sampled_shapley(value, jax.random.key(13), alive, 16)
    np.testing.assert_allclose(
        jnp.sum(credit), value(alive) - value(jnp.zeros(N, bool)), rtol=1e-4, atol=1e-6
    )
