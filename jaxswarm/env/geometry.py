"""The pairwise geometry table of one step (paper eq. 9), shared by sensing, locks and rewards.

Convention: entry ``[j, i]`` describes target i as seen from observer j. Everything here is in
the world frame; team frames only flip signs of world-frame vectors (see `observation.py`).
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax.numpy as jnp

_EPS = 1e-6


class PairTable(NamedTuple):
    """Observer-by-target geometry for a block of UAVs; all f32[n_obs_rows, n_targets].

    Attributes:
        dx, dy: Δr⃗_ji = pos_i - pos_j, m.
        dist: Δr_ji, m.
        cos_aspect: cos φ_ji, the cosine of the angle between j's velocity direction and Δr⃗_ji
            (1 = i dead ahead of j). 0 for coincident UAVs, so φ = π/2 there.
    """

    dx: chex.Array
    dy: chex.Array
    dist: chex.Array
    cos_aspect: chex.Array


def pair_table(pos_obs: chex.Array, dir_obs: chex.Array, pos_tgt: chex.Array) -> PairTable:
    """Table for observers (pos f32[m, 2], unit heading f32[m, 2]) and targets (pos f32[t, 2])."""
    dx = pos_tgt[None, :, 0] - pos_obs[:, None, 0]
    dy = pos_tgt[None, :, 1] - pos_obs[:, None, 1]
    dist = jnp.sqrt(dx * dx + dy * dy)
    cos_aspect = cosine(dir_obs[:, None, 0] * dx + dir_obs[:, None, 1] * dy, dist)
    return PairTable(dx, dy, dist, cos_aspect)


def cosine(along: chex.Array, dist: chex.Array) -> chex.Array:
    """cos φ from the projection of Δr⃗ on the observer's heading and |Δr⃗|; 0 at |Δr⃗| = 0."""
    return jnp.clip(along / jnp.maximum(dist, _EPS), -1.0, 1.0)


# Abramowitz & Stegun 4.4.46: arccos(x) = sqrt(1 - x) * P(x) on [0, 1], |error| <= 2e-8 in
# exact arithmetic (5e-7 measured in float32, about 2 ulp of π). XLA's CPU arccos goes through
# atan2, which is several times slower and does not vectorise.
_ACOS_COEFFS = (
    -0.0012624911,
    0.0066700901,
    -0.0170881256,
    0.0308918810,
    -0.0501743046,
    0.0889789874,
    -0.2145988016,
    1.5707963050,
)


def cross_tables(
    pos_a: chex.Array, dir_a: chex.Array, pos_b: chex.Array, dir_b: chex.Array
) -> tuple[PairTable, PairTable]:
    """Tables of camp a observing camp b ([m_a, m_b]) and of b observing a ([m_b, m_a]).

    Displacements and distances of the second are the first's, transposed and negated: one
    square root per pair instead of two.
    """
    ab = pair_table(pos_a, dir_a, pos_b)
    dx, dy, dist = -ab.dx.T, -ab.dy.T, ab.dist.T
    cos_aspect = cosine(dir_b[:, None, 0] * dx + dir_b[:, None, 1] * dy, dist)
    return ab, PairTable(dx, dy, dist, cos_aspect)


def safe_arccos(cos: chex.Array) -> chex.Array:
    """arccos, with its argument clipped to [-1, 1]: finite for any finite input."""
    x = jnp.clip(cos, -1.0, 1.0)
    a = jnp.abs(x)
    poly = jnp.full_like(a, _ACOS_COEFFS[0])
    for c in _ACOS_COEFFS[1:]:
        poly = poly * a + c
    r = jnp.sqrt(1.0 - a) * poly
    return jnp.where(x < 0, jnp.pi - r, r)
