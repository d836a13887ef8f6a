"""Flax NNX networks: shapes, the critics' factorised heads, the egocentric features."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.algos import networks

OBS, STATE, H = 20, 28, 8


def test_actor_is_small_at_initialisation_and_survives_split_and_merge():
    actor = networks.Actor(OBS, (16,), 2, rngs=networks.Rngs(0), egocentric=True)
    obs = jax.random.normal(jax.random.key(1), (3, 5, OBS))
    out = actor(obs)
    assert out.shape == (3, 5, 2)
    assert float(jnp.max(jnp.abs(out))) < 1.0  # final_scale 0.1: a near level start
    graphdef, params = networks.split(actor)
    np.testing.assert_array_equal(networks.merge(graphdef, params)(obs), out)
    doubled = jax.tree.map(lambda x: 2 * x, params)
    assert not np.allclose(networks.merge(graphdef, doubled)(obs), out)


def test_mean_field_critic_encodes_once_and_broadcasts_over_coalitions():
    critic = networks.MeanFieldCritic(
        STATE, (16,), H, 2, rngs=networks.Rngs(0), obs_dim=OBS, embed_dim=4
    )
    keys = jax.random.split(jax.random.key(2), 3)
    state = jax.random.normal(keys[0], (6, STATE))
    means = jax.random.normal(keys[1], (6, 3, 5, 4))  # [B, K, N, item_dim]
    frac = jax.random.uniform(keys[2], (6, 3, 5))
    z = critic.encode(state)
    batched = critic.head(z[:, None, None, :], means, frac)
    assert batched.shape == (6, 3, 5)
    for b, k, i in [(0, 0, 0), (5, 2, 4), (3, 1, 2)]:
        one = critic(state[b], means[b, k, i], frac[b, k, i])
        np.testing.assert_allclose(batched[b, k, i], one, rtol=1e-5, atol=1e-6)
    items = critic.items(jnp.zeros((7, OBS)), jnp.ones((7, 2)))
    assert items.shape == (7, 4) and float(jnp.max(jnp.abs(items))) <= 1.0  # tanh features


def test_member_critic_field_term_is_linear_and_members_are_per_agent():
    critic = networks.MemberCritic(OBS, (16,), H, rngs=networks.Rngs(0))
    m1, m2 = jnp.array([0.3, -0.2]), jnp.array([0.1, 0.5])
    f = critic.field_term
    np.testing.assert_allclose(
        f(m1 + m2, jnp.float32(0.5)), f(m1, jnp.float32(0.2)) + f(m2, jnp.float32(0.3)),
        rtol=1e-5, atol=1e-6,
    )  # fmt: skip
    obs = jax.random.normal(jax.random.key(3), (4, OBS))
    actions = jax.random.uniform(jax.random.key(4), (4, 2), minval=-1, maxval=1)
    order = jnp.array([2, 0, 3, 1])
    clock = jnp.float32(0.6)
    p = critic.members(obs, actions, clock)
    reordered = critic.members(obs[order], actions[order], clock)
    np.testing.assert_allclose(reordered, p[order], rtol=1e-6)
    assert not np.allclose(critic.members(obs, actions, jnp.float32(0.1)), p)  # reads the clock
    q = critic.q(p, f(m1, jnp.float32(0.5)))
    assert q.shape == (4,)


def test_body_frame_gives_the_signed_bearing_of_each_slot():
    """body_frame(o) appends each slot's (forward, left) offset and unit bearing in the UAV's
    own frame, and the direction home; a target 45° to the left of the nose reads (1, 1)/√2."""
    from jaxswarm.env.observation import OWN_DIM, SLOT_DIM, body_frame, body_frame_dim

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
