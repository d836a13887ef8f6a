"""Whole episodes: the trajectory holds its final state, rewards stop, and the recorded
winner and length agree with the env's own step-by-step play."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.env import PursuitEvasion
from jaxswarm.evaluation.policies import get_policy
from jaxswarm.evaluation.rollout import joint_actions, play_episode

ENV = PursuitEvasion(3, 3, 2, 1)
PARAMS = ENV.default_params.replace(max_steps=40, spawn_separation=250.0, catch_threshold=0.5)
RED, BLUE = (get_policy("pursuit"), None), (get_policy("evade"), None)


def test_play_episode_matches_stepping_the_env_by_hand():
    key = jax.random.key(4)
    traj = jax.jit(lambda k: play_episode(ENV, PARAMS, RED, BLUE, k, 40))(key)
    key_reset, key_run = jax.random.split(key)
    obs, state = ENV.reset(key_reset, PARAMS)
    act = jax.jit(lambda obs, key: joint_actions(ENV, obs, key, RED, BLUE))
    step = jax.jit(ENV.step)
    winner, length = -2, 0
    for t, k in enumerate(jax.random.split(key_run, 40)):
        key_act, key_step = jax.random.split(k)
        actions = act(obs, key_act)
        obs, state, reward, done, info = step(key_step, state, actions, PARAMS)
        np.testing.assert_allclose(traj.actions[t], actions, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(traj.reward[t], reward, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(traj.states.pos[t + 1], state.pos, rtol=1e-5, atol=1e-4)
        length += 1
        if bool(done):
            winner = int(info["winner"])
            break
    assert (int(traj.winner), int(traj.length)) == (winner, length)


def test_after_the_end_the_state_holds_and_nothing_is_rewarded():
    keys = jax.random.split(jax.random.key(5), 6)
    trajs = jax.jit(jax.vmap(lambda k: play_episode(ENV, PARAMS, RED, BLUE, k, 40)))(keys)
    ended = 0
    for e in range(6):
        length = int(trajs.length[e])
        done = np.asarray(trajs.done[e])
        assert not done[: length - 1].any() and done[length - 1 :].all()
        if length < 40:
            ended += 1
            final = np.asarray(trajs.states.pos[e, length])
            np.testing.assert_array_equal(
                np.asarray(trajs.states.pos[e, length:]),
                np.broadcast_to(final, (41 - length,) + final.shape),
            )
            np.testing.assert_array_equal(np.asarray(trajs.reward[e, length:]), 0.0)
            np.testing.assert_array_equal(np.asarray(trajs.actions[e, length:]), 0.0)
            assert int(trajs.winner[e]) in (0, 1, -1)
            alive = np.asarray(trajs.states.alive[e, length])
            assert not alive[:3].any() or not alive[3:].any()  # ended early: a camp is gone
    assert ended >= 1
    assert int(jnp.min(trajs.length)) >= 1
