"""COMA: the counterfactual advantage by hand, a critic input blind to the agent's own action,
on-policy updates that fit the critic to
terminal rewards."""

import dataclasses

import distrax
import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.algos import COMAConfig, coma, discrete, make_coma
from jaxswarm.algos.coma import counterfactual_advantage, critic_inputs
from tests.algos.conftest import (
    GAMMA,
    OBS,
    STATE,
    B,
    N,
    as_trajectories,
    assert_critic_fits_terminal_trajectories,
    batch_with_variety,
    close,
    host,
    make_batch,
    softmax_np,
)

SMALL = COMAConfig(actor_hidden=(8,), critic_hidden=(16,), egocentric=False, epsilon=0.0)


def test_counterfactual_advantage_by_hand():
    q = jnp.array([[1.0, 2.0, 0.0, -1.0, 3.0, 0.5, 0.0, 1.0, 2.0]])
    probs = jnp.array([[0.1, 0.2, 0.0, 0.1, 0.3, 0.1, 0.0, 0.1, 0.1]])
    baseline = 0.1 + 0.4 - 0.1 + 0.9 + 0.05 + 0.1 + 0.2  # Σ π(a) q(a)
    for a in (1, 4, 6):
        got = counterfactual_advantage(q, probs, jnp.array([a]))
        np.testing.assert_allclose(float(got[0]), float(q[0, a]) - baseline, rtol=1e-6)


def test_critic_input_leaves_out_the_agents_own_action_and_dead_teammates():
    state = jnp.arange(3.0)
    obs = jnp.ones((N, 2))
    index = jnp.array([0, 4, 8, 2])
    alive = jnp.array([True, True, True, False])
    base = critic_inputs(state, obs, index, alive)
    assert base.shape == (N, 3 + 2 + 9 * N + N)
    moved = critic_inputs(state, obs, index.at[0].set(5), alive)
    np.testing.assert_array_equal(np.asarray(moved[0]), np.asarray(base[0]))  # own input
    assert not np.array_equal(np.asarray(moved[1]), np.asarray(base[1]))  # teammates see it
    dead = critic_inputs(state, obs, index.at[3].set(7), alive)
    np.testing.assert_array_equal(np.asarray(dead), np.asarray(base))  # dead rows are zeros
    others = np.asarray(base[1, 5 : 5 + 9 * N]).reshape(N, 9)
    np.testing.assert_array_equal(others.argmax(-1)[[0, 2]], [0, 8])
    assert others[1].sum() == 0 and others[3].sum() == 0
    np.testing.assert_array_equal(np.asarray(base[:, -N:]), np.eye(N))


def test_updates_fit_the_critic_to_terminal_rewards_and_the_greedy_policy_is_on_the_grid():
    config = dataclasses.replace(SMALL, critic_lr=3e-3, num_minibatches=2)
    algo = make_coma(config, OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    batch = make_batch(jax.random.key(1), terminated=1.0, reward=3.0)
    batch = batch._replace(actions=discrete.to_action(discrete.to_index(batch.actions)))
    state = assert_critic_fits_terminal_trajectories(algo, state, as_trajectories(batch), 150)
    greedy = algo.policy(algo.policy_params(state), batch.obs[0], None)
    assert set(map(tuple, np.asarray(greedy).tolist())) <= set(map(tuple, discrete.GRID.tolist()))


# ----------------------------------------------------------- the losses, by hand
def coma_q(critic, state, obs, index, alive):
    del index, alive  # the stand-in ignores the teammates' actions
    base = jnp.sin(jnp.arange(9.0) * jnp.sum(obs, -1, keepdims=True))
    return critic * (base + jnp.sum(state, -1)[..., None, None])


def coma_q_np(critic, s, o):
    return critic * (np.sin(np.arange(9.0) * o.sum()) + s.sum())


def coma_pi(actor, obs):
    logits = actor * jnp.cos(jnp.arange(9.0) * jnp.sum(obs, -1, keepdims=True))
    return distrax.Categorical(probs=jax.nn.softmax(logits, -1))


def coma_pi_np(actor, o):
    return softmax_np(actor * np.cos(np.arange(9.0) * o.sum()))


def test_coma_returns_bootstrap_a_truncated_step_from_the_policys_expected_value():
    """One-step trajectories: a terminal step's return is its reward; a truncated one's is
    r + γ Σ_a π(a|o′_i) Q̄(s′, ·)_i (GAE's λ-return with nothing after it)."""
    batch = batch_with_variety(jax.random.key(44), grid=True)
    batch = batch._replace(done=jnp.ones(B))  # every step ends its episode
    trajectories = jax.tree.map(lambda x: x[None], batch)  # [T = 1, E = B]
    config = COMAConfig(gamma=GAMMA, gae_lambda=0.8)
    g = coma.returns(coma_q, coma_pi, 0.5, 2.0, trajectories, jax.random.key(45), config)
    b_ = host(batch)
    for b in range(B):
        for i in range(N):
            v_next = coma_pi_np(2.0, b_.next_obs[b, i]) @ coma_q_np(
                0.5, b_.next_state[b], b_.next_obs[b, i]
            )
            close(g[0, b, i], b_.reward[b] + GAMMA * (1 - b_.terminated[b]) * v_next)


def test_coma_critic_loss_and_counterfactual_actor_loss_by_hand():
    batch = batch_with_variety(jax.random.key(46), grid=True)
    g = jax.random.normal(jax.random.key(47), (B, N))
    loss_c, pred = coma.critic_loss(coma_q, 0.5, batch, g)
    q = coma_q(0.5, batch.state, batch.obs, None, None)
    loss_a, advantage = coma.actor_loss(coma_pi, 2.0, batch, q, 0.01)
    b_, g_ = host(batch), np.asarray(g)
    index = np.asarray(discrete.to_index(batch.actions))
    errors, objectives = [], []
    for b in range(B):
        for i in np.flatnonzero(b_.alive[b]):
            qs = coma_q_np(0.5, b_.state[b], b_.obs[b, i])
            probs = coma_pi_np(2.0, b_.obs[b, i])
            close(pred[b, i], qs[index[b, i]])
            errors.append((qs[index[b, i]] - g_[b, i]) ** 2)
            a = qs[index[b, i]] - probs @ qs  # agent i's own action marginalised
            close(advantage[b, i], a)
            entropy = -(probs * np.log(probs)).sum()
            objectives.append(a * np.log(probs[index[b, i]]) + 0.01 * entropy)
    close(loss_c, np.mean(errors))
    close(loss_a, -np.mean(objectives))
