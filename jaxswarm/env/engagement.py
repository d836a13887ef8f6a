"""Locks and probabilistic capture (paper eq. 15), and the random draws of one step."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from jaxswarm.env.geometry import PairTable
from jaxswarm.env.types import EnvParams

# Every random number of a step is drawn as 16 bits (two per 32-bit word of one threefry
# call): capture uniforms u = k / 2**16 (at catch_threshold = 0.8 the capture probability is
# 13107/65536 = 0.199997 instead of 0.2), and noise normals by inverse CDF at the midpoints
# (k + 1/2) / 2**16, which bounds them to |z| <= 4.33. Half the bits of 32-bit draws, and
# the costliest part of a step on CPU.
RANDOM_BITS = 16
_HALF = float(2**RANDOM_BITS)


def locks(
    table: PairTable, alive_obs: chex.Array, alive_tgt: chex.Array, params: EnvParams
) -> chex.Array:
    """Γ_ji ≥ 1 (eq. 15): target i inside j's pursuit cone and catch range, both alive.

    φ_ji < catch_angle is tested as cos φ_ji > cos(catch_angle), so no arccos is needed; the two
    differ only for angles within an ulp of the cone edge.

    Returns:
        bool[m, t].
    """
    return (
        alive_obs[:, None]
        & alive_tgt[None, :]
        & (table.dist < params.catch_range)
        & (table.cos_aspect > jnp.cos(params.catch_angle))
    )


def captures(locked: chex.Array, u: chex.Array, params: EnvParams) -> chex.Array:
    """Γ_ji = 2: a locked pair is caught when its fresh uniform u_ji ≥ catch_threshold."""
    return locked & (u >= params.catch_threshold)


def random_halves(key: chex.PRNGKey, count: int) -> chex.Array:
    """`count` independent uniform 16-bit integers (as f32 in [0, 2**16)) from one bit draw."""
    words = jax.random.bits(key, ((count + 1) // 2,), jnp.uint32)
    halves = jnp.concatenate([words & 0xFFFF, words >> 16])[:count]
    return halves.astype(jnp.float32)


def step_draws(key: chex.PRNGKey, n_agents: int, n_pairs: int) -> tuple[chex.Array, chex.Array]:
    """All random numbers of one step from a single bit draw.

    Returns:
        (z f32[n_agents, 3] standard normals for η_x, η_y, η_ψ; u f32[n_pairs] capture uniforms
        in [0, 1)), both at `RANDOM_BITS` resolution.
    """
    n_normal = 3 * n_agents
    halves = random_halves(key, n_normal + n_pairs)
    unit = (halves[:n_normal] + 0.5) * (1.0 / _HALF)  # in (0, 1)
    z = jnp.sqrt(2.0).astype(jnp.float32) * jax.lax.erf_inv(2.0 * unit - 1.0)
    return z.reshape(n_agents, 3), halves[n_normal:] * (1.0 / _HALF)
