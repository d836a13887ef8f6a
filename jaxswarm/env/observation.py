"""Radar observation (paper eq. 9): own block plus nearest enemy and ally slots.

Team frames: red's frame is the world frame; blue's is the world rotated by π about the arena
centre. A rotation by π negates every world-frame vector, so a team frame is applied by a sign
on positions, displacements and heading unit vectors: exact, no rounding, and a red UAV and the
mirrored blue UAV see bit-identical numbers. Angles between vectors are frame-invariant.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.env.geometry import PairTable, safe_arccos
from jaxswarm.env.kinematics import wrap_angle
from jaxswarm.env.types import EnvParams

OWN_DIM = 6  # [v/v_max, φ/φ_max, sin ψ, cos ψ, x/L, y/L]
SLOT_DIM = 7  # [Δx, Δy, ψ_ji, φ_ji, Δv_ji, Δr_ji, present], normalised


def obs_dim(n_obs: int, n_obs_allies: int) -> int:
    """Length of one agent's observation vector."""
    return OWN_DIM + SLOT_DIM * (n_obs + n_obs_allies)


def nearest(dist: chex.Array, valid: chex.Array, k: int) -> tuple[chex.Array, chex.Array]:
    """The k nearest valid targets of each observer, nearest first.

    Distances are ranked by their float32 bit patterns (monotone for non-negative floats) with
    the target index packed into the lowest ceil(log2 t) mantissa bits, so one integer `min`
    per slot finds both the nearest target and its index. Targets whose distances agree to
    within that many low bits (relative 2**-20 for t = 15) are ordered by index; any other
    order is exact. k passes of a min over t are much cheaper than `lax.top_k` or a sort.

    Args:
        dist: f32[m, t] distances (>= 0). valid: bool[m, t]. k: static slot count (may exceed t).

    Returns:
        (idx i32[m, k] target indices, present bool[m, k]); empty slots have idx 0.
    """
    m, t = dist.shape
    if k == 0 or t == 0:
        return jnp.zeros((m, k), jnp.int32), jnp.zeros((m, k), bool)
    # Targets on the leading axis: each min is then an elementwise min across rows, which
    # vectorises over observers (about twice as fast on CPU as a min along the minor axis).
    target = jnp.arange(t, dtype=jnp.int32)[:, None]
    idx, present = nearest_in(dist.T, valid.T, target, np.full(m, t), min(k, t))
    if k > t:
        idx = jnp.pad(idx, ((0, 0), (0, k - t)))
        present = jnp.pad(present, ((0, 0), (0, k - t)))
    return idx, present


def nearest_in(
    dist: chex.Array, valid: chex.Array, target: chex.Array, size: np.ndarray, k: int
) -> tuple[chex.Array, chex.Array]:
    """`nearest` over each observer's own candidates, which lie on the leading axis: the k
    nearest valid ones, in the order `nearest` gives over the whole target camp.

    Args:
        dist, valid: f32[c, m], bool[c, m]; target: int [c, m] each candidate's index in its
            camp, every one at most once in a column; size: int [m] (static) the size of the
            camp each observer's candidates are from (how many low bits hold the index).

    Returns:
        (idx i32[m, k] target indices in their camp, present bool[m, k]); empty slots have
        idx 0.
    """
    m = dist.shape[1]
    if k == 0:
        return jnp.zeros((m, k), jnp.int32), jnp.zeros((m, k), bool)
    low = jnp.asarray([(1 << max(1, (int(t) - 1).bit_length())) - 1 for t in size], jnp.int32)
    empty = jnp.iinfo(jnp.int32).max
    key = jax.lax.bitcast_convert_type(jnp.maximum(dist, 0.0), jnp.int32)
    key = jnp.where(valid, (key & ~low) | target, empty)
    # Valid keys are unique (the index is part of the key), so the s-th nearest is the smallest
    # key above the (s-1)-th: every slot is one reduction over the same array.
    slots = [jnp.min(key, axis=0)]
    for _ in range(k - 1):
        slots.append(jnp.min(jnp.where(key > slots[-1][None, :], key, empty), axis=0))
    best = jnp.stack(slots, axis=-1)
    present = best != empty
    return jnp.where(present, best & low[:, None], 0), present


def gather_slots(x: chex.Array, idx: chex.Array) -> chex.Array:
    """Per-observer gather: x [m, t, ...], idx i32[m, k] -> [m, k, ...] (one gather)."""
    idx = idx.reshape(idx.shape + (1,) * (x.ndim - 2))
    return jnp.take_along_axis(x, idx, axis=1)


def pair_features(
    table: PairTable,
    heading_obs: chex.Array,
    vel_obs: chex.Array,
    heading_tgt: chex.Array,
    vel_tgt: chex.Array,
) -> chex.Array:
    """Unnormalised slot features of every observer-target pair, f32[SLOT_DIM, m, t]:
    Δx, Δy (m, world frame), ψ_ji, φ_ji (rad), Δv_ji (m/s), Δr_ji (m), 1.

    XLA fuses this into the gather that selects the slots, so only selected entries are
    evaluated; one gather of a channel-first table is much cheaper than a gather per channel.
    """
    rel_heading = wrap_angle(heading_tgt[None, :] - heading_obs[:, None])
    dvx = vel_tgt[None, :, 0] - vel_obs[:, None, 0]
    dvy = vel_tgt[None, :, 1] - vel_obs[:, None, 1]
    return jnp.stack(
        [
            table.dx,
            table.dy,
            rel_heading,
            safe_arccos(table.cos_aspect),
            jnp.sqrt(dvx * dvx + dvy * dvy),
            table.dist,
            jnp.ones_like(table.dist),
        ]
    )


def slot_scale(sign: float, params: EnvParams) -> chex.Array:
    """Per-channel normalisation f32[SLOT_DIM] of `pair_features`, with the team-frame sign."""
    r = params.radar_range
    return jnp.stack(
        [sign / r, sign / r, 1 / jnp.pi, 1 / jnp.pi, 1 / params.speed_max, 1 / r, 1.0]
    ).astype(jnp.float32)


def slot_features(
    features: chex.Array, idx: chex.Array, present: chex.Array, scale: chex.Array
) -> chex.Array:
    """Selected, normalised slots f32[m, k, C] of `pair_features` f32[C, m, t] at idx i32[m, k];
    zero where empty."""
    c, m, _ = features.shape
    k = idx.shape[1]
    ch = jnp.broadcast_to(jnp.arange(c)[None, None, :], (m, k, c))
    row = jnp.broadcast_to(jnp.arange(m)[:, None, None], (m, k, c))
    col = jnp.broadcast_to(idx[:, :, None], (m, k, c))
    return normalise_slots(features[ch, row, col], present, scale)


def normalise_slots(slots: chex.Array, present: chex.Array, scale: chex.Array) -> chex.Array:
    """Slots f32[m, k, C] times their channels' `scale` f32[C], zero where not present."""
    slots = jnp.where(present[..., None], slots, 0.0)
    # Normalising by a (diagonal) matrix product is deliberate: XLA never fuses a dot into its
    # consumer, so the slots are computed in their own loop rather than element by element
    # inside the observation's concatenation (about 8% faster for a whole step).
    return jnp.einsum("mkc,cd->mkd", slots, jnp.diag(scale))


def position_scale(params: EnvParams) -> chex.Array:
    """Length that normalises absolute positions: the arena half-size, or the spawn separation
    when the arena is disabled."""
    return jnp.where(params.arena_half_size > 0, params.arena_half_size, params.spawn_separation)


def own_features(
    pos: chex.Array,
    direction: chex.Array,
    roll: chex.Array,
    speed: chex.Array,
    sign: float,
    params: EnvParams,
) -> chex.Array:
    """Own block f32[m, OWN_DIM] in the team frame (direction = unit heading f32[m, 2])."""
    scale = position_scale(params)
    return jnp.stack(
        [
            speed / params.speed_max,
            roll / params.roll_max,
            sign * direction[:, 1],
            sign * direction[:, 0],
            sign * pos[:, 0] / scale,
            sign * pos[:, 1] / scale,
        ],
        axis=-1,
    )


def body_frame(obs: chex.Array) -> chex.Array:
    """Egocentric features of observations f32[..., obs_dim] -> f32[..., obs_dim + 4·slots + 2].

    The observation gives every slot's offset (Δx, Δy) in the team frame; which way to turn
    towards a target is the sign of a product of those and the own heading (sin ψ, cos ψ),
    which a ReLU network has to learn. This fixed, differentiable layer appends each slot's
    offset in the UAV's own frame (forward, left) and its bearing as a unit vector (0 for
    empty slots), and the direction to the arena centre in the own frame. The observation
    itself is kept unchanged in front.
    """
    sin, cos = obs[..., 2:3], obs[..., 3:4]
    slots = (obs.shape[-1] - OWN_DIM) // SLOT_DIM
    slot = obs[..., OWN_DIM : OWN_DIM + slots * SLOT_DIM]
    slot = slot.reshape(obs.shape[:-1] + (slots, SLOT_DIM))
    dx, dy, present = slot[..., 0], slot[..., 1], slot[..., 6]
    fwd, left = dx * cos + dy * sin, dy * cos - dx * sin
    norm = jnp.sqrt(fwd**2 + left**2)
    unit = lambda v: jnp.where(norm > 1e-6, v / jnp.maximum(norm, 1e-6), 0.0) * present
    home_x, home_y = -obs[..., 4:5], -obs[..., 5:6]
    home = jnp.concatenate([home_x * cos + home_y * sin, home_y * cos - home_x * sin], axis=-1)
    ego = jnp.stack([fwd * present, left * present, unit(fwd), unit(left)], axis=-1)
    return jnp.concatenate([obs, ego.reshape(obs.shape[:-1] + (4 * slots,)), home], axis=-1)


def body_frame_dim(obs_dim: int) -> int:
    return obs_dim + 4 * ((obs_dim - OWN_DIM) // SLOT_DIM) + 2
