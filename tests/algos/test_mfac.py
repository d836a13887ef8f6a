"""MFAC (mean-field actor-critic) losses: per-agent targets, dead agents, mean of the others."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm import networks
from jaxswarm.algos import MFACConfig, make_mfac
from jaxswarm.algos.mfac import others_mean
from tests.algos.test_smfmarl import (
    OBS,
    PLAIN,
    STATE,
    B,
    N,
    assert_critic_fits_a_fixed_batch,
    make_batch,
)

SMALL = MFACConfig(actor_hidden=(16,), critic_hidden=(16,), gamma=0.9, **PLAIN)


@pytest.fixture(scope="module")
def built():
    algo = make_mfac(SMALL, OBS, STATE, N)
    return algo, algo.init(jax.random.key(0)), jax.jit(algo.update)


def test_others_mean_skips_self_and_dead():
    actions = jnp.arange(8.0).reshape(4, 2)
    alive = jnp.array([True, True, False, True])
    mean = others_mean(actions, alive)
    np.testing.assert_allclose(mean[0], (actions[1] + actions[3]) / 2)
    np.testing.assert_allclose(mean[2], (actions[0] + actions[1] + actions[3]) / 3)
    lone = others_mean(actions[:1], alive[:1])
    np.testing.assert_allclose(lone, 0.0)


@pytest.mark.parametrize("num_critics", [1, 2])
def test_hand_computed_targets(num_critics):
    """y_i = r_i + γ (1 − terminated) alive′_i Q̄(o′_i, μ̄(o′_i), ā′_{-i}) over alive agents
    (the minimum of the target critics with two); a UAV removed in the step has no future."""
    algo = make_mfac(dataclasses.replace(SMALL, num_critics=num_critics), OBS, STATE, N)
    state = algo.init(jax.random.key(0))
    batch = make_batch(jax.random.key(1), reward=2.0)
    next_alive = batch.next_alive.at[:, 0].set(False)  # agent 0 removed in the step
    batch = batch._replace(next_alive=next_alive, agent_reward=batch.agent_reward.at[:, 1].set(1.0))
    _, metrics, _ = jax.jit(algo.update)(state, batch, jax.random.key(2))

    critic_def, _ = networks.split(networks.MLP([OBS + 4, 16, 1], rngs=networks.Rngs(0)))
    qs = [
        networks.merge(critic_def, jax.tree.map(lambda x, c=c: x[c], state.critic_target))
        for c in range(num_critics)
    ]
    a_next = algo.policy(state.actor_target, batch.next_obs, None)
    ys = []
    for b in range(B):
        live_next = np.asarray(next_alive[b])
        for i in np.flatnonzero(np.asarray(batch.alive[b])):
            others = [j for j in range(N) if j != i and live_next[j]]
            mean = np.mean(np.asarray(a_next[b])[others], 0) if others else np.zeros(2)
            x = jnp.concatenate([batch.next_obs[b, i], a_next[b, i], jnp.asarray(mean)])
            future = min(float(q(x)[0]) for q in qs) if live_next[i] else 0.0
            ys.append(float(batch.agent_reward[b, i]) + 0.9 * future)
    np.testing.assert_allclose(metrics["target_mean"], np.mean(ys), rtol=1e-5)


def test_termination_stops_the_bootstrap(built):
    _, state, update = built
    batch = make_batch(jax.random.key(3), terminated=1.0, reward=2.0)
    _, metrics, _ = update(state, batch, jax.random.key(4))
    np.testing.assert_allclose(metrics["target_mean"], 2.0 / N, rtol=1e-6)  # y_i = r_i


def test_critic_loss_decreases_on_a_fixed_batch(built):
    _, state, _ = built
    algo = make_mfac(dataclasses.replace(SMALL, critic_lr=3e-3), OBS, STATE, N)
    assert_critic_fits_a_fixed_batch(algo, state, 5)


def test_config_validation():
    with pytest.raises(ValueError, match=r"mfac\.gamma"):
        MFACConfig(gamma=1.0)
    with pytest.raises(ValueError, match=r"mfac\.tau"):
        MFACConfig(tau=0.0)
    with pytest.raises(ValueError, match=r"mfac\.num_critics"):
        MFACConfig(num_critics=3)
