"""4-DoF fixed-wing kinematics (paper eq. 8, 10, 11)."""

from __future__ import annotations

import chex
import jax.numpy as jnp

from jaxswarm.env.types import EnvParams, EnvState


def wrap_angle(angle: chex.Array) -> chex.Array:
    """Wraps angles to (-π, π].

    Written with `floor` rather than `mod`: XLA's CPU `fmod` is a scalar library call.
    """
    return angle + (2 * jnp.pi) * jnp.floor((jnp.pi - angle) / (2 * jnp.pi))


def apply_controls(
    state: EnvState, actions: chex.Array, params: EnvParams
) -> tuple[chex.Array, chex.Array]:
    """Roll and speed after one decision step of control (eq. 10, 11).

    Args:
        state: current state; dead UAVs keep their roll and speed.
        actions: f32[n, 2] (a_φ, a_v); clipped to [-1, 1].

    Returns:
        (roll f32[n], speed f32[n]).
    """
    actions = jnp.clip(actions, -1.0, 1.0)
    roll = jnp.clip(
        state.roll + actions[:, 0] * params.roll_rate * params.dt, -params.roll_max, params.roll_max
    )
    speed = jnp.clip(
        state.speed + actions[:, 1] * params.speed_rate * params.dt,
        params.speed_min,
        params.speed_max,
    )
    return jnp.where(state.alive, roll, state.roll), jnp.where(state.alive, speed, state.speed)


def integrate(
    pos: chex.Array,
    heading: chex.Array,
    roll: chex.Array,
    speed: chex.Array,
    noise: chex.Array,
    params: EnvParams,
) -> tuple[chex.Array, chex.Array]:
    """`params.substeps` explicit Euler steps of eq. 8 over one decision step.

    ẋ = v cos ψ + η_x, ẏ = v sin ψ + η_y, ψ̇ = -(g / v) tan φ + η_ψ, with the noise η
    (f32[n, 3], already scaled) held over the sub-steps.

    Returns:
        (pos f32[n, 2], heading f32[n] wrapped to (-π, π]).
    """
    h = params.dt / params.substeps
    # Roll and speed are constant over the sub-steps, so the turn rate is too.
    turn_rate = -(params.gravity / speed) * jnp.tan(roll) + noise[:, 2]
    x, y, psi = pos[:, 0], pos[:, 1], heading
    for _ in range(params.substeps):
        x = x + h * (speed * jnp.cos(psi) + noise[:, 0])
        y = y + h * (speed * jnp.sin(psi) + noise[:, 1])
        psi = psi + h * turn_rate
    return jnp.stack([x, y], axis=-1), wrap_angle(psi)
