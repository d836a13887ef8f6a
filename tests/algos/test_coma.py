"""COMA: the counterfactual advantage by hand, a critic input blind to the agent's own action
and fed the last actions, SARSA TD(λ) returns by hand, the critic's step per time step and its
hard target, on-policy updates that fit the critic to terminal rewards."""

import dataclasses

import distrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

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
    jit_update,
    make_batch,
    softmax_np,
)

SMALL = COMAConfig(
    actor_hidden=(8,), critic_hidden=(16,), egocentric=False, epsilon_start=0.0, epsilon_end=0.0
)


def test_counterfactual_advantage_by_hand():
    q = jnp.array([[1.0, 2.0, 0.0, -1.0, 3.0, 0.5, 0.0, 1.0, 2.0]])
    probs = jnp.array([[0.1, 0.2, 0.0, 0.1, 0.3, 0.1, 0.0, 0.1, 0.1]])
    baseline = 0.1 + 0.4 - 0.1 + 0.9 + 0.05 + 0.1 + 0.2  # Σ π(a) q(a)
    for a in (1, 4, 6):
        got = counterfactual_advantage(q, probs, jnp.array([a]))
        np.testing.assert_allclose(float(got[0]), float(q[0, a]) - baseline, rtol=1e-6)


def test_critic_input_leaves_out_the_agents_own_action_and_reads_everyones_last_action():
    state, clock = jnp.arange(3.0), jnp.float32(0.25)
    obs = jnp.ones((N, 2))
    index = jnp.array([0, 4, 8, 2])
    alive = jnp.array([True, True, True, False])
    last = jnp.concatenate([discrete.to_action(jnp.array([1, 2, 3, 5])), jnp.ones((N, 1))], -1)
    base = critic_inputs(state, clock, obs, index, alive, last)
    width = 3 + 1 + 2 + 9 * N + 9 * N + N
    assert base.shape == (N, width)
    np.testing.assert_array_equal(np.asarray(base[:, 3]), 0.25)  # the clock
    moved = critic_inputs(state, clock, obs, index.at[0].set(5), alive, last)
    np.testing.assert_array_equal(np.asarray(moved[0]), np.asarray(base[0]))  # own input
    assert not np.array_equal(np.asarray(moved[1]), np.asarray(base[1]))  # teammates see it
    dead = critic_inputs(state, clock, obs, index.at[3].set(7), alive, last)
    np.testing.assert_array_equal(np.asarray(dead), np.asarray(base))  # dead rows are zeros
    others = np.asarray(base[1, 6 : 6 + 9 * N]).reshape(N, 9)
    np.testing.assert_array_equal(others.argmax(-1)[[0, 2]], [0, 8])
    assert others[1].sum() == 0 and others[3].sum() == 0
    before = np.asarray(base[:, 6 + 9 * N : 6 + 18 * N]).reshape(N, N, 9)
    for i in range(N):  # every agent reads every agent's last action, its own included
        np.testing.assert_array_equal(before[i].argmax(-1), [1, 2, 3, 5])
    none = critic_inputs(state, clock, obs, index, alive, last.at[:, 2].set(0.0))
    assert np.asarray(none[:, 6 + 9 * N : 6 + 18 * N]).sum() == 0  # no last action: zeros
    np.testing.assert_array_equal(np.asarray(base[:, -N:]), np.eye(N))


def test_updates_fit_the_critic_to_terminal_rewards_and_the_greedy_policy_is_on_the_grid():
    config = dataclasses.replace(SMALL, critic_lr=3e-3)
    algo = make_coma(config, OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    batch = make_batch(jax.random.key(1), terminated=1.0, reward=3.0)
    batch = batch._replace(actions=discrete.to_action(discrete.to_index(batch.actions)))
    state = assert_critic_fits_terminal_trajectories(algo, state, as_trajectories(batch), 150)
    greedy = algo.policy(algo.policy_params(state), batch.obs[0], None)
    assert set(map(tuple, np.asarray(greedy).tolist())) <= set(map(tuple, discrete.GRID.tolist()))


@pytest.mark.parametrize("interval", [1, 3])
def test_the_critic_steps_once_a_time_step_and_its_target_is_copied_every_interval(interval):
    """Trajectories of T = 2 steps: two critic steps an update; the target critic is the
    critic itself after a copy and unchanged between copies."""
    algo = make_coma(dataclasses.replace(SMALL, target_interval=interval), OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    batch = as_trajectories(make_batch(jax.random.key(1)))
    batch = batch._replace(actions=discrete.to_action(discrete.to_index(batch.actions)))
    update = jit_update(algo)
    leaves = lambda tree: [np.asarray(x) for x in jax.tree.leaves(tree)]
    for call in range(1, 4):
        before = leaves(state.critic_target)
        state, _, _ = update(state, batch, jax.random.key(call))
        assert int(state.critic_steps) == 2 * call
        copied = int(state.target_step) == int(state.critic_steps)
        assert copied == (interval == 1 or call == 2)
        for now, was, critic in zip(
            leaves(state.critic_target), before, leaves(state.critic), strict=True
        ):
            np.testing.assert_array_equal(now, critic if copied else was)


def test_epsilon_anneals_from_half_to_a_hundredth_over_its_share_of_the_run():
    config = COMAConfig()
    close(config.epsilon(0.0), 0.5)
    close(config.epsilon(0.025), 0.255)
    close(config.epsilon(0.05), 0.01)
    close(config.epsilon(0.9), 0.01)


# ----------------------------------------------------------- the losses, by hand
def coma_q(critic, state, clock, obs, index, alive, last):
    del index, alive, last  # the stand-in ignores the actions
    base = jnp.sin(jnp.arange(9.0) * jnp.sum(obs, -1, keepdims=True))
    return critic * (base + (jnp.sum(state, -1) + clock)[..., None, None])


def coma_q_np(critic, s, clock, o):
    return critic * (np.sin(np.arange(9.0) * o.sum()) + s.sum() + clock)


def coma_pi(actor, obs):
    logits = actor * jnp.cos(jnp.arange(9.0) * jnp.sum(obs, -1, keepdims=True))
    return distrax.Categorical(probs=jax.nn.softmax(logits, -1))


def coma_pi_np(actor, o):
    return softmax_np(actor * np.cos(np.arange(9.0) * o.sum()))


def test_coma_returns_are_sarsa_td_lambda_at_the_actions_taken():
    """Trajectories of T = 2 steps of B/2 envs: G_1 = r_1 + γ (1 − d_1) Q̄(x′_1)_{u′} with u′
    the sampled action at the phase's end, G_0 = r_0 + γ (1 − d_0) [(1 − λ) Q̄(x_1)_{u_1} + λ
    G_1], Q̄ at the action each agent takes next."""
    lam = 0.8
    batch = batch_with_variety(jax.random.key(44), grid=True)
    traj = as_trajectories(batch)
    # a real trajectory: step 1 starts where step 0 ended
    traj = traj._replace(
        state=traj.state.at[1].set(traj.next_state[0]),
        obs=traj.obs.at[1].set(traj.next_obs[0]),
        clock=traj.clock.at[1].set(traj.next_clock[0]),
        alive=traj.alive.at[1].set(traj.next_alive[0]),
    )
    sampled = jax.random.randint(jax.random.key(45), (B // 2, N), 0, 9)
    config = COMAConfig(gamma=GAMMA, gae_lambda=lam)
    g = coma.returns(coma_q, 0.5, traj, sampled, config)
    t_ = host(traj)
    index = np.asarray(discrete.to_index(traj.actions))
    for e in range(B // 2):
        for i in range(N):
            q_next_1 = coma_q_np(
                0.5, t_.next_state[1, e], t_.next_clock[1, e], t_.next_obs[1, e, i]
            )
            g1 = t_.reward[1, e] + GAMMA * (1 - t_.terminated[1, e]) * q_next_1[sampled[e, i]]
            q_next_0 = coma_q_np(
                0.5, t_.next_state[0, e], t_.next_clock[0, e], t_.next_obs[0, e, i]
            )
            mix = (1 - lam) * q_next_0[index[1, e, i]] + lam * g1
            g0 = t_.reward[0, e] + GAMMA * (1 - t_.terminated[0, e]) * mix
            close(g[1, e, i], g1)
            close(g[0, e, i], g0)


def test_coma_critic_loss_and_counterfactual_actor_loss_by_hand():
    batch = batch_with_variety(jax.random.key(46), grid=True)
    batch = batch._replace(last_actions=jnp.zeros(batch.actions.shape[:-1] + (3,)))
    g = jax.random.normal(jax.random.key(47), (B, N))
    loss_c, q = coma.critic_loss(coma_q, 0.5, batch, g)
    loss_a, advantage = coma.actor_loss(coma_pi, 2.0, batch, q, 0.01)
    b_, g_ = host(batch), np.asarray(g)
    index = np.asarray(discrete.to_index(batch.actions))
    errors, objectives = [], []
    for b in range(B):
        for i in np.flatnonzero(b_.alive[b]):
            qs = coma_q_np(0.5, b_.state[b], b_.clock[b], b_.obs[b, i])
            probs = coma_pi_np(2.0, b_.obs[b, i])
            close(q[b, i], qs)
            errors.append((qs[index[b, i]] - g_[b, i]) ** 2)
            a = qs[index[b, i]] - probs @ qs  # agent i's own action marginalised
            close(advantage[b, i], a)
            entropy = -(probs * np.log(probs)).sum()
            objectives.append(a * np.log(probs[index[b, i]]) + 0.01 * entropy)
    close(loss_c, np.mean(errors))
    close(loss_a, -np.mean(objectives))
