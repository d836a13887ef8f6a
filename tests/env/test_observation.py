"""Eq. 9 observation by hand, slot ordering, team frames and global state."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.env import GLOBAL_DIM, PursuitEvasion
from jaxswarm.env.geometry import safe_arccos
from jaxswarm.env.observation import OWN_DIM, SLOT_DIM, nearest
from tests.helpers import jitted, make_state, mirror, quiet_params, swap_camps

P = quiet_params()


def enemy_slot(obs, agent, s):
    start = OWN_DIM + SLOT_DIM * s
    return obs[agent, start : start + SLOT_DIM]


def test_slot_features_by_hand():
    env = PursuitEvasion(1, 1)
    # Red at the origin heading +x; blue 200 m ahead heading +y; both 20 m/s.
    s = make_state([[0.0, 0.0], [200.0, 0.0]], [0.0, np.pi / 2], roll=[0.1, 0.0])
    obs = jitted(env, "observe")(s, P)
    dv = np.hypot(20.0, 20.0) / 25.0
    np.testing.assert_allclose(enemy_slot(obs, 0, 0), [0.5, 0, 0.5, 0, dv, 0.5, 1], atol=1e-6)
    # Blue's frame is rotated by π: red lies at +x there; red is 90° off blue's nose.
    np.testing.assert_allclose(enemy_slot(obs, 1, 0), [0.5, 0, -0.5, 0.5, dv, 0.5, 1], atol=1e-6)
    own = obs[0, :OWN_DIM]
    np.testing.assert_allclose(own, [0.8, 0.1 / (np.pi / 6), 0, 1, 0, 0], atol=1e-6)
    np.testing.assert_allclose(obs[1, :OWN_DIM], [0.8, 0, -1, 0, -0.2, 0], atol=1e-6)
    # No allies: ally slots empty (all zero), and so are the unused enemy slots.
    np.testing.assert_array_equal(obs[0, OWN_DIM + SLOT_DIM :], 0.0)


def test_slots_are_nearest_first_and_radar_limited():
    env = PursuitEvasion(1, 4, n_obs=3)
    s = make_state([[0, 0], [300, 0], [100, 0], [500, 0], [0, 200]], 0.0)
    obs = jitted(env, "observe")(s, P)
    dists = [float(enemy_slot(obs, 0, k)[5]) * 400 for k in range(3)]
    np.testing.assert_allclose(dists, [100, 200, 300], rtol=1e-6)  # 500 m is beyond radar


def test_allies_fill_ally_slots():
    env = PursuitEvasion(3, 1, n_obs=1, n_obs_allies=2)
    s = make_state([[0, 0], [0, 50], [0, -120], [900, 900]], 0.0)
    obs = jitted(env, "observe")(s, P)
    ally0 = obs[0, OWN_DIM + SLOT_DIM : OWN_DIM + 2 * SLOT_DIM]
    ally1 = obs[0, OWN_DIM + 2 * SLOT_DIM : OWN_DIM + 3 * SLOT_DIM]
    np.testing.assert_allclose(
        np.asarray(ally0)[[0, 1, 5, 6]], [0, 50 / 400, 50 / 400, 1], atol=1e-6
    )
    np.testing.assert_allclose(
        np.asarray(ally1)[[0, 1, 5, 6]], [0, -120 / 400, 120 / 400, 1], atol=1e-6
    )


def test_nearest_orders_and_breaks_ties_by_index():
    dist = jnp.array([[3.0, 1.0, 2.0, 1.0, 5.0]])
    valid = jnp.array([[True, True, True, True, False]])
    idx, present = nearest(dist, valid, 6)
    np.testing.assert_array_equal(idx[0, :4], [1, 3, 2, 0])
    np.testing.assert_array_equal(present[0], [True] * 4 + [False] * 2)


def test_nearest_matches_argsort_on_random_distances():
    key = jax.random.key(3)
    dist = jax.random.uniform(key, (50, 37), maxval=400.0)
    valid = jax.random.bernoulli(jax.random.key(4), 0.7, dist.shape)
    idx, present = nearest(dist, valid, 6)
    for row in range(50):
        cand = [i for i in np.argsort(np.asarray(dist[row]), kind="stable") if valid[row, i]][:6]
        n = len(cand)
        np.testing.assert_array_equal(idx[row, :n], cand)
        assert int(present[row].sum()) == n


def test_arccos_approximation():
    x = jnp.linspace(-1.0, 1.0, 100_001)
    assert float(jnp.max(jnp.abs(safe_arccos(x) - jnp.arccos(x)))) < 1e-6
    assert np.isfinite(float(safe_arccos(jnp.float32(3.0))))


def test_mirrored_state_gives_swapped_observations():
    env = PursuitEvasion(3, 3)
    s = make_state(
        [[0, 0], [40, 90], [-60, 20], [150, 10], [90, -80], [300, 300]],
        [0.3, -2.0, 1.0, 2.8, -0.4, np.pi],
        speed=[15, 20, 25, 18, 22, 19],
        roll=[0.1, -0.2, 0.0, 0.3, -0.1, 0.0],
    )
    observe = jitted(env, "observe")
    obs, obs_m = observe(s, P), observe(mirror(s, 3), P)
    np.testing.assert_allclose(obs_m, swap_camps(obs, 3), atol=1e-5)


def test_global_state_team_frames():
    env = PursuitEvasion(2, 2)
    s = make_state(
        [[0, 0], [40, 90], [150, 10], [90, -80]],
        [0.3, -2.0, 2.8, -0.4],
        alive=[True, True, False, True],
    )
    gs = jitted(env, "global_state")
    g_red, g_blue = gs(s, 0, P), gs(s, 1, P)
    assert g_red.shape == (4, GLOBAL_DIM)
    np.testing.assert_array_equal(g_red[:, -1], [1, 1, 0, 1])
    np.testing.assert_array_equal(g_blue[:, -1], [0, 1, 1, 1])  # own camp (blue) first
    np.testing.assert_allclose(gs(mirror(s, 2), 1, P), g_red, atol=1e-5)
    np.testing.assert_array_equal(g_red[2], 0.0)
    # team may be traced
    np.testing.assert_allclose(gs(s, jnp.int32(1), P), g_blue)
