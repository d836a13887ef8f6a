"""VecEnv: batched stepping with budgeted automatic reset, all three branches."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.env import PursuitEvasion, VecEnv
from tests.helpers import NEVER, quiet_params

ENV = PursuitEvasion(2, 2)
W = 8
VEC = VecEnv(ENV, W, reset_budget=2)
P = quiet_params(catch_threshold=NEVER, max_steps=10)
STEP = jax.jit(VEC.step)
OBSERVE = jax.jit(jax.vmap(ENV.observe, in_axes=(0, None)))
VMAPPED_STEP = jax.jit(jax.vmap(ENV.step, in_axes=(0, 0, 0, None)))


@pytest.mark.parametrize("n_finishing", [0, 2, 5])  # none, within budget, over budget
def test_finished_envs_restart_and_others_continue(n_finishing):
    obs, state = jax.jit(VEC.reset)(jax.random.key(0), P)
    t = np.full(W, 3)
    t[:n_finishing] = 9  # these reach max_steps on this step
    state = state.replace(t=jnp.asarray(t, jnp.int32))
    actions = jnp.zeros((W, ENV.n_agents, 2))
    key = jax.random.key(1)
    obs2, state2, reward, done, info = STEP(key, state, actions, P)
    np.testing.assert_array_equal(done, np.arange(W) < n_finishing)
    np.testing.assert_array_equal(state2.t, np.where(np.arange(W) < n_finishing, 0, 4))
    np.testing.assert_array_equal(info["final_state"].t, t + 1)
    # Every returned observation belongs to the returned state.
    np.testing.assert_allclose(obs2, OBSERVE(state2, P), atol=1e-6)
    # Continuing envs are exactly a vmapped step with the same per-env keys.
    key_step, _ = jax.random.split(key)
    ref = VMAPPED_STEP(jax.random.split(key_step, W), state, actions, P)
    keep = np.arange(W) >= n_finishing
    np.testing.assert_allclose(np.asarray(obs2)[keep], np.asarray(ref[0])[keep], atol=1e-6)
    np.testing.assert_allclose(info["final_obs"], ref[0], atol=1e-6)
    np.testing.assert_allclose(reward, ref[2], atol=1e-6)
    # Restarted envs are fresh episodes: everyone alive, different from the final states.
    assert bool(jnp.all(state2.alive[:n_finishing]))
    if n_finishing:
        assert not np.allclose(state2.pos[:n_finishing], info["final_state"].pos[:n_finishing])


def test_bad_budget():
    with pytest.raises(ValueError, match="reset_budget"):
        VecEnv(ENV, 4, reset_budget=5)
    with pytest.raises(ValueError, match="num_envs"):
        VecEnv(ENV, 0)
