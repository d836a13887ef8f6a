"""Locks and probabilistic capture (paper eq. 15), and the random draws of one step."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from jaxswarm.env.geometry import PairTable
from jaxswarm.env.types import EnvParams

# Every random number of a step has 16 bits: the noise normals come from one threefry draw
# (two per 32-bit word) by inverse CDF at the midpoints (k + 1/2) / 2**16, which bounds them to
# |z| <= 4.33; the capture uniforms u = k / 2**16 from a hash of each pair keyed by the same
# draw (`neighbours.pair_uniforms`; at catch_threshold = 0.8 the capture probability is
# 13107/65536 = 0.199997 instead of 0.2). Drawing random bits is the costliest part of a
# step on CPU.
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


def signed_uniforms(key: chex.PRNGKey, shape: tuple[int, int]) -> chex.Array:
    """f32[shape] uniform in [-1, 1) at `RANDOM_BITS` resolution, from one bit draw (the reset's
    jitter)."""
    halves = random_halves(key, shape[0] * shape[1])
    return (2.0 / 2**RANDOM_BITS) * halves.reshape(shape) - 1.0


def step_draws(key: chex.PRNGKey, n_agents: int) -> tuple[chex.Array, chex.Array]:
    """The random numbers of one step from a single bit draw.

    Returns:
        (z f32[n_agents, 3] standard normals for η_x, η_y, η_ψ at `RANDOM_BITS` resolution;
        seed u32[2], which keys each pair's capture uniform: `neighbours.pair_uniforms`).
    """
    n_normal = 3 * n_agents
    halves = random_halves(key, n_normal + 4)
    unit = (halves[:n_normal] + 0.5) * (1.0 / _HALF)  # in (0, 1)
    z = jnp.sqrt(2.0).astype(jnp.float32) * jax.lax.erf_inv(2.0 * unit - 1.0)
    words = halves[n_normal:].astype(jnp.uint32)
    return z.reshape(n_agents, 3), words[:2] << 16 | words[2:]
