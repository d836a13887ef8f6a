"""Rewards of one step (paper eq. 16-19), per agent of one camp."""

from __future__ import annotations

import chex
import jax.numpy as jnp

from jaxswarm.env.types import EnvParams


def catch_reward(n_caught: chex.Array, lock_observed: chex.Array, params: EnvParams) -> chex.Array:
    """Eq. 16: catch_reward per enemy caught; else lock_reward if an observed enemy is locked;
    else idle_penalty. n_caught f32[m], lock_observed bool[m] -> f32[m]."""
    return jnp.where(
        n_caught >= 1,
        params.catch_reward * n_caught,
        jnp.where(lock_observed, params.lock_reward, params.idle_penalty),
    )


def defensive_reward(
    removed: chex.Array, locked_by_any: chex.Array, params: EnvParams
) -> chex.Array:
    """Eq. 17: caught_penalty if caught or out of the arena; else locked_penalty if any enemy
    locks the agent; else safe_reward. bool[m], bool[m] -> f32[m]."""
    return jnp.where(
        removed,
        params.caught_penalty,
        jnp.where(locked_by_any, params.locked_penalty, params.safe_reward),
    )


def advantage_reward(
    dist: chex.Array,
    aspect: chex.Array,
    back_aspect: chex.Array,
    present: chex.Array,
    params: EnvParams,
) -> chex.Array:
    """Eq. 18 over the observed enemies O_j (the n_obs slots), exactly as the paper writes it.

    (1/n_obs) Σ_i [Δr_ji / Σ_k Δr_jk] · [(φ_max - φ_ji)/(2π) + (φ_ij - φ_max)/(2π)]
    · (D_catch - Δr_ji) / D_catch, with φ_max = catch_angle; 0 when O_j is empty.
    `params.advantage_range` > 0 (400, the radar range, by default) puts that range in place
    of D_catch in the last factor, so that it is positive for every observed enemy; 0 is the
    paper's form.

    Args:
        dist, aspect (φ_ji), back_aspect (φ_ij): f32[m, n_obs]; present: bool[m, n_obs].
    """
    n_obs = dist.shape[-1]
    if n_obs == 0:
        return jnp.zeros(dist.shape[:-1], jnp.float32)
    d = jnp.where(present, dist, 0.0)
    total = jnp.sum(d, axis=-1, keepdims=True)
    weight = d / jnp.maximum(total, 1e-6)
    angle = (params.catch_angle - aspect + back_aspect - params.catch_angle) / (2 * jnp.pi)
    scale = jnp.where(params.advantage_range > 0, params.advantage_range, params.catch_range)
    closing = (scale - dist) / scale
    return jnp.sum(jnp.where(present, weight * angle * closing, 0.0), axis=-1) / n_obs


def episode_reward(
    done: chex.Array, winner: chex.Array, team: int, params: EnvParams
) -> chex.Array:
    """End-of-episode term for a camp (0 red, 1 blue): win_reward, lose_penalty, draw_reward
    (0 by default, as the paper) on a draw, or 0 while not over. Scalar f32; the caller masks
    it to the agents alive at the start of the step."""
    won = done & (winner == team)
    lost = done & (winner == 1 - team)
    drawn = done & (winner == -1)
    return jnp.where(
        won,
        params.win_reward,
        jnp.where(lost, params.lose_penalty, jnp.where(drawn, params.draw_reward, 0.0)),
    )
