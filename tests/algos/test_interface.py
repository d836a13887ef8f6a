"""Every registered algorithm honours the `Algorithm` contract the trainer relies on."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxswarm.algos.base import METRICS
from jaxswarm.training.config import ALGORITHMS, TrainConfig
from tests.algos.conftest import OBS, STATE, B, N, as_trajectories, jit_update, make_batch

SMALL = {"actor_hidden": (8,), "critic_hidden": (8,), "hidden": (8,)}
KEYS = set(METRICS)  # what every algorithm reports


@functools.cache
def built(name):
    """(algorithm, its initial state, its jitted update) at the test sizes, once per module."""
    cls = getattr(TrainConfig(), name).__class__
    fields = {f.name for f in dataclasses.fields(cls)}
    config = cls(**{k: v for k, v in SMALL.items() if k in fields})
    algo = config.build(obs_dim=OBS, state_dim=STATE, team_size=N)
    return algo, algo.init(jax.random.key(0)), jit_update(algo)


def batch_for(algo, batch):
    return as_trajectories(batch) if algo.on_policy else batch  # trajectories [T, E]


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_algorithm_acts_updates_and_plays_in_the_trainers_shapes(name):
    algo, state, update = built(name)
    params = algo.policy_params(state)
    obs = jax.random.normal(jax.random.key(1), (3, N, OBS))  # [envs, agents, obs]
    explore = algo.act(params, obs, jax.random.key(2), jnp.float32(0.5))
    greedy = algo.policy(params, obs[0], None)
    assert explore.shape == (3, N, 2) and greedy.shape == (N, 2)
    uniform = algo.random_act(jax.random.key(5), (3, N))
    assert uniform.shape == (3, N, 2)
    for a in (greedy, uniform):  # exploring samples may leave [-1, 1]: the env clips them
        assert float(jnp.max(jnp.abs(a))) <= 1
    assert bool(jnp.all(jnp.isfinite(explore)))
    batch = batch_for(algo, make_batch(jax.random.key(3)))
    after, metrics, priorities = update(state, batch, jax.random.key(4))
    assert KEYS <= set(metrics) and all(np.isfinite(float(metrics[k])) for k in KEYS)
    if algo.on_policy:
        assert priorities is None
    else:
        assert priorities.shape == (B,) and bool(jnp.all(priorities >= 0))
    moved = jax.tree.leaves(algo.policy_params(after))
    assert any(not np.allclose(a, b) for a, b in zip(moved, jax.tree.leaves(params)))


def finite(tree):
    return all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(tree)
               if jnp.issubdtype(x.dtype, jnp.floating))  # fmt: skip


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    obs_scale=st.sampled_from([0.0, 1.0, 1e3]),
    reward=st.sampled_from([-1e3, 0.0, 1e3]),
    alive=st.sampled_from(["all", "none", "one"]),
    edge_actions=st.booleans(),
    terminated=st.sampled_from([0.0, 1.0]),
)
def test_every_loss_stays_finite_on_extreme_batches(
    name, obs_scale, reward, alive, edge_actions, terminated
):
    """Observations of 0 or a thousand times their range, rewards of ±1000, a camp all dead
    or down to one UAV, actions on the bounds (±1, where a squashed Gaussian's inverse is
    infinite): every metric and every parameter after the update is finite."""
    algo, state, update = built(name)
    batch = make_batch(jax.random.key(3), terminated=terminated, reward=reward)
    mask = {"all": jnp.ones((B, N), bool), "none": jnp.zeros((B, N), bool),
            "one": jnp.zeros((B, N), bool).at[:, 0].set(True)}[alive]  # fmt: skip
    actions = jnp.sign(batch.actions) if edge_actions else batch.actions
    batch = batch._replace(
        obs=batch.obs * obs_scale,
        next_obs=batch.next_obs * obs_scale,
        state=batch.state * obs_scale,
        next_state=batch.next_state * obs_scale,
        actions=actions,
        alive=mask,
        next_alive=mask,
    )
    after, metrics, priorities = update(state, batch_for(algo, batch), jax.random.key(4))
    assert finite(metrics), {k: float(v) for k, v in metrics.items()}
    assert finite(after)
    if priorities is not None:
        assert finite(priorities)
