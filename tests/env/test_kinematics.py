"""Eq. 8, 10, 11 by hand: control clipping and Euler integration."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.env import PursuitEvasion
from jaxswarm.env.kinematics import apply_controls, integrate, wrap_angle
from tests.helpers import NEVER, make_state, quiet_params


def test_roll_and_speed_are_clipped():
    p = quiet_params()
    s = make_state([[0, 0], [0, 0], [0, 0]], 0.0, speed=[24.0, 15.5, 20.0], roll=[0.5, -0.5, 0.0])
    # a_φ = 5 is clipped to 1: 0.5 + π/6·0.5 > π/6 -> π/6; a_v = 1: 24 + 1 -> 25 (max)
    actions = jnp.array([[5.0, 1.0], [-1.0, -1.0], [0.5, -0.5]])
    roll, speed = apply_controls(s, actions, p)
    np.testing.assert_allclose(roll, [np.pi / 6, -np.pi / 6, 0.5 * np.pi / 6 * 0.5], rtol=1e-6)
    np.testing.assert_allclose(speed, [25.0, 15.0, 19.5], rtol=1e-6)


def test_straight_flight_moves_v_dt():
    p = quiet_params()
    pos, heading = integrate(
        jnp.zeros((1, 2)),
        jnp.array([jnp.pi / 2]),
        jnp.zeros(1),
        jnp.array([20.0]),
        jnp.zeros((1, 3)),
        p,
    )
    np.testing.assert_allclose(pos, [[0.0, 10.0]], atol=1e-5)
    np.testing.assert_allclose(heading, [np.pi / 2], rtol=1e-6)


def test_turn_matches_hand_euler():
    p = quiet_params()
    v, phi, h = 20.0, np.pi / 6, p.dt / p.substeps
    rate = -(9.81 / v) * np.tan(phi)  # positive roll turns clockwise
    x = y = psi = 0.0
    for _ in range(p.substeps):
        x, y, psi = x + h * v * np.cos(psi), y + h * v * np.sin(psi), psi + h * rate
    pos, heading = integrate(
        jnp.zeros((1, 2)), jnp.zeros(1), jnp.array([phi]), jnp.array([v]), jnp.zeros((1, 3)), p
    )
    np.testing.assert_allclose(pos[0], [x, y], rtol=1e-5)
    np.testing.assert_allclose(heading[0], psi, rtol=1e-5)
    assert heading[0] < 0


def test_noise_is_held_over_substeps():
    p = quiet_params()
    noise = jnp.array([[1.0, -2.0, 0.1]])
    pos, heading = integrate(
        jnp.zeros((1, 2)), jnp.zeros(1), jnp.zeros(1), jnp.array([20.0]), noise, p
    )
    # ψ drifts 0.1 rad/s from the first sub-step on; η_x, η_y add dt·η.
    h = p.dt / p.substeps
    psi = np.arange(p.substeps) * h * 0.1
    np.testing.assert_allclose(pos[0, 0], np.sum(h * (20 * np.cos(psi) + 1.0)), rtol=1e-5)
    np.testing.assert_allclose(pos[0, 1], np.sum(h * (20 * np.sin(psi) - 2.0)), rtol=1e-5)
    np.testing.assert_allclose(heading[0], p.dt * 0.1, rtol=1e-5)


@pytest.mark.parametrize("angle", [np.pi, -np.pi, 3 * np.pi, -3 * np.pi + 1e-3, 0.0, 7.0, -7.0])
def test_wrap_angle_range(angle):
    w = float(wrap_angle(jnp.float32(angle)))
    assert -np.pi < w <= np.pi + 1e-6
    assert np.isclose(np.cos(w), np.cos(angle), atol=1e-5)
    assert np.isclose(np.sin(w), np.sin(angle), atol=1e-5)


def test_step_moves_only_the_living():
    env = PursuitEvasion(1, 1)
    p = quiet_params(catch_threshold=NEVER)
    s = make_state([[-300, 0], [300, 0]], [0.0, np.pi], alive=[True, False])
    _, s2, reward, _, info = jax.jit(env.step)(jax.random.key(0), s, jnp.ones((2, 2)), p)
    np.testing.assert_allclose(s2.pos[1], [300, 0])
    assert float(s2.speed[1]) == 20.0 and float(s2.roll[1]) == 0.0
    assert float(reward[1]) == 0.0
    assert float(s2.pos[0, 0]) > -300
