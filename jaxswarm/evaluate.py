"""Head-to-head evaluation: win / loss / draw counts from vmapped batches of episodes (SPEC §3).

Every match is played with both side assignments: half the episodes with the first policy as
red, half as blue. Draws count as not won.
"""

from __future__ import annotations

import math
from typing import Any

import chex
import jax
import jax.numpy as jnp

from jaxswarm.env import EnvParams, PursuitEvasion
from jaxswarm.policies import Policy
from jaxswarm.rollout import play_episode

PolicyPair = tuple[Policy, Any]


def match(
    env: PursuitEvasion,
    params: EnvParams,
    first: PolicyPair,
    second: PolicyPair,
    key: chex.PRNGKey,
    num_episodes: int,
) -> dict[str, chex.Array]:
    """Plays `num_episodes` (even) episodes of `first` against `second`, each side half the time.

    Returns i32 counts from first's side: "wins", "losses", "draws" (a draw, or no winner within
    max_steps, which the env's truncation rule makes impossible), and f32 "win_rate".
    """
    if num_episodes < 2 or num_episodes % 2:
        raise ValueError(f"match: num_episodes must be even and >= 2, got {num_episodes}")
    half = num_episodes // 2
    key_red, key_blue = jax.random.split(key)

    def winners(red: PolicyPair, blue: PolicyPair, key: chex.PRNGKey) -> chex.Array:
        play = lambda k: play_episode(env, params, red, blue, k).winner
        return jax.vmap(play)(jax.random.split(key, half))

    as_red = winners(first, second, key_red)  # first is team 0
    as_blue = winners(second, first, key_blue)  # first is team 1
    wins = jnp.sum(as_red == 0) + jnp.sum(as_blue == 1)
    losses = jnp.sum(as_red == 1) + jnp.sum(as_blue == 0)
    draws = num_episodes - wins - losses
    return {
        "wins": wins,
        "losses": losses,
        "draws": draws,
        "win_rate": wins / num_episodes,
    }


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a binomial rate."""
    if trials <= 0:
        return 0.0, 1.0
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)
