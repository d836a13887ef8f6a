"""MFAC (mean-field actor-critic) losses: per-agent targets, dead agents, mean of the others."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm import networks
from jaxswarm.algos import MFACConfig, common, make_mfac
from jaxswarm.algos.mfac import others_mean
from tests.algos.test_smfmarl import (
    OBS,
    STATE,
    B,
    N,
    assert_critic_fits_a_fixed_batch,
    make_batch,
)

SMALL = MFACConfig(actor_hidden=(16,), critic_hidden=(16,), gamma=0.9)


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
    with pytest.raises(ValueError, match="mfac: gamma"):
        MFACConfig(gamma=1.0)
    with pytest.raises(ValueError, match="mfac: tau"):
        MFACConfig(tau=0.0)
    with pytest.raises(ValueError, match="mfac: num_critics"):
        MFACConfig(num_critics=3)


def test_body_frame_gives_the_signed_bearing_of_each_slot():
    """body_frame(o) appends each slot's (forward, left) offset and unit bearing in the UAV's
    own frame, and the direction home; a target 45° to the left of the nose reads (1, 1)/√2."""
    from jaxswarm.env.observation import OWN_DIM, SLOT_DIM
    from jaxswarm.networks import body_frame, body_frame_dim

    heading = 0.3
    obs = np.zeros(OWN_DIM + 2 * SLOT_DIM, np.float32)
    obs[2:6] = [np.sin(heading), np.cos(heading), 0.5, 0.0]  # at x = +L/2, heading 0.3 rad
    angle = heading + np.pi / 4  # world direction of the target
    obs[OWN_DIM : OWN_DIM + SLOT_DIM] = [0.2 * np.cos(angle), 0.2 * np.sin(angle), 0, 0, 0, 0.2, 1]
    f = np.asarray(body_frame(jnp.asarray(obs)))
    assert f.shape == (body_frame_dim(obs.size),)
    np.testing.assert_allclose(f[: obs.size], obs)
    ego = f[obs.size : obs.size + 8].reshape(2, 4)
    np.testing.assert_allclose(ego[0], [0.2 / np.sqrt(2)] * 2 + [1 / np.sqrt(2)] * 2, atol=1e-6)
    np.testing.assert_allclose(ego[1], 0.0)  # the empty slot
    home = f[-2:]  # the centre lies at world direction π from here, 0.5 L away
    np.testing.assert_allclose(home, [-0.5 * np.cos(heading), 0.5 * np.sin(heading)], atol=1e-6)


def test_learning_rate_decays_linearly_to_zero():
    """`lr_decay_updates`: with a constant gradient Adam's step is the rate itself, which falls
    linearly from lr to 0 over the decay and stays there."""
    tx = common.adam(0.1, 10.0, decay_updates=4)
    params = jnp.ones(3)
    opt = tx.init(params)
    steps = []
    for _ in range(6):
        new, opt = common.apply(tx, jnp.ones(3), opt, params)
        steps.append(float(jnp.max(jnp.abs(new - params))))
        params = new
    np.testing.assert_allclose(steps, [0.1, 0.075, 0.05, 0.025, 0.0, 0.0], rtol=1e-4, atol=1e-7)
