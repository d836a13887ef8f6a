"""Reference policies: fixed yardsticks that learning is measured against (docs/model.md §1.7).

A policy is a pure function ``policy(params, obs, key) -> actions f32[n_team, 2]`` over one
camp's observations f32[n_team, obs_dim] (each agent's own team frame). Reference policies
ignore ``params`` (pass None). They read the observation layout of `jaxswarm.env.observation`:
own block [v, φ, sin ψ, cos ψ, x, y], then enemy slots [Δx, Δy, ψ_ji, φ_ji, Δv, Δr, present].
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import chex
import jax
import jax.numpy as jnp

from jaxswarm.env.kinematics import wrap_angle
from jaxswarm.env.observation import OWN_DIM, SLOT_DIM

Policy = Callable[[Any, chex.Array, chex.PRNGKey], chex.Array]

# Beyond this fraction of the arena half-size a reference policy turns back towards the centre.
_EDGE = 0.8


def random_policy(params: Any, obs: chex.Array, key: chex.PRNGKey) -> chex.Array:
    """Uniform actions in [-1, 1]²."""
    del params
    return jax.random.uniform(key, (obs.shape[0], 2), minval=-1.0, maxval=1.0)


def _steer(obs: chex.Array, bearing: chex.Array) -> chex.Array:
    """Roll command that turns towards a relative bearing (rad, CCW positive).

    ψ̇ = -(g/v) tan φ, so a left (CCW) turn needs negative roll. The target roll saturates at
    ±roll_max beyond 45° of bearing error; the command closes the gap to it at full rate.
    """
    target = -jnp.clip(bearing / (jnp.pi / 4), -1.0, 1.0)
    return jnp.clip(4.0 * (target - obs[:, 1]), -1.0, 1.0)


def _heading(obs: chex.Array) -> chex.Array:
    return jnp.arctan2(obs[:, 2], obs[:, 3])


def _nearest_enemy(obs: chex.Array) -> tuple[chex.Array, chex.Array, chex.Array]:
    """(Δx, Δy, present) of enemy slot 0, the nearest observed enemy."""
    slot = obs[:, OWN_DIM : OWN_DIM + SLOT_DIM]
    return slot[:, 0], slot[:, 1], slot[:, 6] > 0


def _home_bearing(obs: chex.Array) -> tuple[chex.Array, chex.Array]:
    """Bearing towards the arena centre, and whether the UAV is near the edge."""
    x, y = obs[:, 4], obs[:, 5]
    bearing = wrap_angle(jnp.arctan2(-y, -x) - _heading(obs))
    near_edge = jnp.maximum(jnp.abs(x), jnp.abs(y)) > _EDGE
    return bearing, near_edge


def pursuit_policy(params: Any, obs: chex.Array, key: chex.PRNGKey) -> chex.Array:
    """Turn towards the nearest observed enemy at full speed; with none in sight (or near the
    arena edge) head for the arena centre."""
    del params, key
    dx, dy, present = _nearest_enemy(obs)
    home, near_edge = _home_bearing(obs)
    chase = wrap_angle(jnp.arctan2(dy, dx) - _heading(obs))
    bearing = jnp.where(present & ~near_edge, chase, home)
    return jnp.stack([_steer(obs, bearing), jnp.ones_like(bearing)], axis=-1)


def evade_policy(params: Any, obs: chex.Array, key: chex.PRNGKey) -> chex.Array:
    """Turn away from the nearest observed enemy at full speed; near the arena edge, or with no
    threat in sight, head for the arena centre."""
    del params, key
    dx, dy, present = _nearest_enemy(obs)
    home, near_edge = _home_bearing(obs)
    away = wrap_angle(jnp.arctan2(-dy, -dx) - _heading(obs))
    bearing = jnp.where(present & ~near_edge, away, home)
    return jnp.stack([_steer(obs, bearing), jnp.ones_like(bearing)], axis=-1)


REFERENCE_POLICIES: dict[str, Policy] = {
    "random": random_policy,
    "pursuit": pursuit_policy,
    "evade": evade_policy,
}


def get_policy(name: str) -> Policy:
    """A reference policy by name; ValueError naming the choices otherwise."""
    try:
        return REFERENCE_POLICIES[name]
    except KeyError:
        raise ValueError(
            f"unknown policy {name!r}; choose from {sorted(REFERENCE_POLICIES)}"
        ) from None
