"""Reference policies do what their names say."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.env import PursuitEvasion
from jaxswarm.evaluation.policies import get_policy, pursuit_policy, random_policy
from jaxswarm.evaluation.rollout import play_episode
from tests.helpers import NEVER, quiet_params


def test_random_policy_in_bounds():
    a = random_policy(None, jnp.zeros((7, 69)), jax.random.key(0))
    assert a.shape == (7, 2) and bool(jnp.all(jnp.abs(a) <= 1.0))


def test_unknown_policy_name():
    with pytest.raises(ValueError, match="choose from"):
        get_policy("kamikaze")


def _gap(env, red, blue, steps=40):
    p = quiet_params(catch_threshold=NEVER, max_steps=steps)
    traj = jax.jit(
        lambda k: play_episode(env, p, (get_policy(red), None), (get_policy(blue), None), k, steps)
    )(jax.random.key(0))
    pos = np.asarray(traj.states.pos)
    return np.linalg.norm(pos[:, 0] - pos[:, 1], axis=-1)


def test_pursuit_closes_in_and_evade_opens_up():
    env = PursuitEvasion(1, 1)
    chase = _gap(env, "pursuit", "evade", steps=60)
    meet = _gap(env, "pursuit", "pursuit", steps=60)
    # Head-on pursuers fly through each other; an evader at equal top speed turns away once
    # it sees the pursuer and holds it beyond catch range.
    assert meet.min() < 30
    assert chase[30:].min() > 100 and chase[-1] < chase[0]


def test_pursuit_turns_towards_a_target_on_the_left():
    env = PursuitEvasion(1, 1)
    obs = jnp.zeros((1, env.obs_dim))
    obs = obs.at[0, :6].set(jnp.array([0.8, 0.0, 0.0, 1.0, 0.0, 0.0]))  # heading +x
    obs = obs.at[0, 6:13].set(jnp.array([0.0, 0.5, 0.5, 0.5, 0.0, 0.5, 1.0]))  # enemy at +y
    a = pursuit_policy(None, obs, jax.random.key(0))
    assert float(a[0, 0]) < 0  # negative roll turns counter-clockwise (eq. 8)
