"""Every registered algorithm honours the `Algorithm` contract the trainer relies on."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.config import ALGORITHMS, TrainConfig
from tests.algos.test_onpolicy import as_trajectories
from tests.algos.test_smfmarl import OBS, STATE, B, N, make_batch

SMALL = {"actor_hidden": (8,), "critic_hidden": (8,), "hidden": (8,)}
KEYS = {"critic_loss", "q_mean", "target_mean"}


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_algorithm_acts_updates_and_plays_in_the_trainers_shapes(name):
    cls = getattr(TrainConfig(), name).__class__
    fields = {f.name for f in dataclasses.fields(cls)}
    config = cls(**{k: v for k, v in SMALL.items() if k in fields})
    algo = config.build(obs_dim=OBS, state_dim=STATE, team_size=N)
    state = algo.init(jax.random.key(0))
    params = algo.policy_params(state)
    obs = jax.random.normal(jax.random.key(1), (3, N, OBS))  # [envs, agents, obs]
    explore = algo.act(params, obs, jax.random.key(2), jnp.float32(0.5))
    greedy = algo.policy(params, obs[0], None)
    assert explore.shape == (3, N, 2) and greedy.shape == (N, 2)
    uniform = algo.random_act(jax.random.key(5), (3, N))
    assert uniform.shape == (3, N, 2)
    for a in (explore, greedy, uniform):
        assert float(jnp.max(jnp.abs(a))) <= 1
    batch = make_batch(jax.random.key(3))
    if algo.on_policy:  # trajectories [T, E]: two steps of B/2 envs
        batch = as_trajectories(batch)
    after, metrics, priorities = jax.jit(algo.update)(state, batch, jax.random.key(4))
    assert KEYS <= set(metrics) and all(np.isfinite(float(metrics[k])) for k in KEYS)
    if algo.on_policy:
        assert priorities is None
    else:
        assert priorities.shape == (B,) and bool(jnp.all(priorities >= 0))
    moved = jax.tree.leaves(algo.policy_params(after))
    assert any(not np.allclose(a, b) for a, b in zip(moved, jax.tree.leaves(params)))
