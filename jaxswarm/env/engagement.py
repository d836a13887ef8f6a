"""Locks and probabilistic capture (paper eq. 15), and the random draws of one step."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from jaxswarm.env.geometry import PairTable
from jaxswarm.env.types import EnvParams

# Capture uniforms use 16 random bits each (two per 32-bit word): u takes values k / 2**16.
# At catch_threshold = 0.8 the capture probability is 13107/65536 = 0.199997 instead of 0.2.
CAPTURE_BITS = 16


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


def step_draws(key: chex.PRNGKey, n_agents: int, n_pairs: int) -> tuple[chex.Array, chex.Array]:
    """All random numbers of one step from a single bit draw.

    Returns:
        (z f32[n_agents, 3] standard normals for η_x, η_y, η_ψ; u f32[n_pairs] capture uniforms
        in [0, 1) at `CAPTURE_BITS` resolution).
    """
    n_normal = 3 * n_agents
    n_words = n_normal + (n_pairs + 1) // 2
    bits = jax.random.bits(key, (n_words,), jnp.uint32)
    z = normal_from_bits(bits[:n_normal]).reshape(n_agents, 3)
    words = bits[n_normal:]
    halves = jnp.concatenate([words & 0xFFFF, words >> 16])[:n_pairs]
    u = halves.astype(jnp.float32) * (1.0 / 2**CAPTURE_BITS)
    return z, u


def normal_from_bits(bits: chex.Array) -> chex.Array:
    """Standard normals from uint32 bits by inverse CDF, as `jax.random.normal` does."""
    mantissa = (bits >> 9) | jnp.uint32(0x3F800000)
    unit = jax.lax.bitcast_convert_type(mantissa, jnp.float32) - 1.0  # [0, 1)
    lo = jnp.nextafter(jnp.float32(-1.0), jnp.float32(0.0))
    x = jnp.maximum(2.0 * unit - 1.0, lo)
    return jnp.sqrt(2.0).astype(jnp.float32) * jax.lax.erf_inv(x)
