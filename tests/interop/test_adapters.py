"""PettingZoo and JaxMARL adapters pass their ecosystems' own checks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.env import PursuitEvasion
from jaxswarm.interop import JaxMARLEnv, agent_names
from tests.helpers import quiet_params


def test_pettingzoo_parallel_api_test():
    pytest.importorskip("pettingzoo")
    from pettingzoo.test import parallel_api_test

    from jaxswarm.interop import PettingZooParallelEnv

    parallel_api_test(PettingZooParallelEnv(PursuitEvasion(2, 2)), num_cycles=150)


def test_pettingzoo_agents_leave_when_caught():
    pytest.importorskip("pettingzoo")
    from jaxswarm.interop import PettingZooParallelEnv

    pz = PettingZooParallelEnv(PursuitEvasion(1, 1), params=quiet_params(catch_threshold=0.0))
    pz.reset(seed=0)
    # Put blue 50 m ahead of red, flying the same way: red catches it this step.
    pz._state = pz._state.replace(pos=jnp.array([[0.0, 0.0], [50.0, 0.0]]), heading=jnp.zeros(2))
    obs, rew, term, trunc, info = pz.step({"red_0": np.zeros(2), "blue_0": np.zeros(2)})
    assert term == {"red_0": True, "blue_0": True} and pz.agents == []
    assert rew["red_0"] > 20 and rew["blue_0"] < -20 and info["red_0"]["winner"] == 0


def test_jaxmarl_log_wrapper_counts_returns():
    pytest.importorskip("jaxmarl")
    from jaxmarl.wrappers.baselines import LogWrapper

    env = JaxMARLEnv(PursuitEvasion(2, 2), params=quiet_params(max_steps=20))
    wrapped = LogWrapper(env)
    obs, state = wrapped.reset(jax.random.key(0))
    assert set(obs) == set(env.agents) == set(agent_names(env.env))

    def body(state, key):
        key_act, key_step = jax.random.split(key)
        keys = jax.random.split(key_act, env.num_agents)
        actions = {a: env.action_space(a).sample(k) for a, k in zip(env.agents, keys)}
        obs, state, reward, done, info = wrapped.step(key_step, state, actions)
        return state, (
            wrapped.stack_agent_values(reward),
            done["__all__"],
            info["returned_episode_returns"],
        )

    _, (reward, done, returned) = jax.lax.scan(body, state, jax.random.split(jax.random.key(1), 45))
    ends = np.flatnonzero(np.asarray(done))
    assert len(ends) >= 2  # 20-step episodes within 45 steps, reset automatically
    first = ends[0]
    np.testing.assert_allclose(returned[first], np.asarray(reward[: first + 1]).sum(0), atol=1e-4)


def test_jaxmarl_dones_mark_the_dead():
    env = JaxMARLEnv(PursuitEvasion(2, 1), params=quiet_params(catch_threshold=0.0))
    obs, state = env.reset(jax.random.key(0))
    state = state.replace(
        pos=jnp.array([[0.0, 0.0], [0.0, 900.0], [50.0, 0.0]]), heading=jnp.zeros(3)
    )
    actions = {a: jnp.zeros(2) for a in env.agents}
    obs, state, reward, dones, info = env.step(jax.random.key(1), state, actions)
    assert bool(dones["__all__"]) and bool(dones["blue_0"])
    assert int(state.t) == 0  # reset automatically
    assert set(obs) == set(env.agents)


def test_pettingzoo_renders_rgb_arrays():
    pytest.importorskip("pettingzoo")
    from jaxswarm.interop import PettingZooParallelEnv

    pz = PettingZooParallelEnv(PursuitEvasion(3, 3), render_mode="rgb_array")
    pz.reset(seed=0)
    image = pz.render()
    assert image.shape == (480, 480, 3) and image.dtype == np.uint8
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 3  # drawn UAVs, not a blank canvas
    assert PettingZooParallelEnv(PursuitEvasion(1, 1)).render() is None
    with pytest.raises(ValueError, match="render_mode 'human' is not one of"):
        PettingZooParallelEnv(PursuitEvasion(1, 1), render_mode="human")
