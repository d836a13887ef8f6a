"""Head-to-head evaluation: win / loss / draw counts from vmapped batches of episodes
(docs/model.md §3).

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
from jaxswarm.evaluation.policies import REFERENCE_POLICIES, Policy
from jaxswarm.evaluation.rollout import play_episodes

PolicyPair = tuple[Policy, Any]


def matches(
    env: PursuitEvasion,
    params: EnvParams,
    first: PolicyPair,
    rivals: dict[str, PolicyPair],
    key: chex.PRNGKey,
    num_episodes: int,
) -> dict[str, dict[str, chex.Array]]:
    """`match` of `first` against every rival, rival r with key `jax.random.split(key, R)[r]`,
    all played in one batched rollout (`rollout.play_episodes`): one env program for every
    rival and side assignment, so it compiles once however many rivals there are."""
    return _play(env, params, first, rivals, jax.random.split(key, len(rivals)), num_episodes)


def _play(env, params, first, rivals, rival_keys, num_episodes):
    counts = _play_pairs(
        env, params, [(first, r) for r in rivals.values()], rival_keys, num_episodes
    )
    return dict(zip(rivals, counts))


def _play_pairs(env, params, pairings, pairing_keys, num_episodes) -> list[dict]:
    """Match counts from the first policy's side of each (first, second) pairing, the pairing
    with its key, all in one batched rollout."""
    if num_episodes < 2 or num_episodes % 2:
        raise ValueError(f"match: num_episodes must be even and >= 2, got {num_episodes}")
    if not pairings:
        raise ValueError("match: no pairing to play: give at least two policies")
    half = num_episodes // 2
    pairs, keys = [], []
    for (first, second), k in zip(pairings, pairing_keys):
        key_red, key_blue = jax.random.split(k)
        pairs += [(first, second), (second, first)]  # first is team 0, then team 1
        keys += [jax.random.split(key_red, half), jax.random.split(key_blue, half)]
    winners, _ = play_episodes(env, params, pairs, jnp.stack(keys))
    out = []
    for r in range(len(pairings)):
        as_red, as_blue = winners[2 * r], winners[2 * r + 1]
        wins = jnp.sum(as_red == 0) + jnp.sum(as_blue == 1)
        losses = jnp.sum(as_red == 1) + jnp.sum(as_blue == 0)
        out.append(
            {
                "wins": wins,
                "losses": losses,
                "draws": num_episodes - wins - losses,
                "win_rate": wins / num_episodes,
            }
        )
    return out


def round_robin(
    env: PursuitEvasion,
    params: EnvParams,
    entrants: dict[str, PolicyPair],
    key: chex.PRNGKey,
    num_episodes: int,
) -> dict[tuple[str, str], dict[str, chex.Array]]:
    """Every entrant against every other, `num_episodes` episodes a pairing (half a side), all
    pairings in one batched rollout. Returns the counts of each pairing (a, b), a before b in
    `entrants`' order, from a's side (b's wins are a's losses)."""
    names = list(entrants)
    pairings = [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]
    keys = jax.random.split(key, len(pairings))
    policies = [(entrants[a], entrants[b]) for a, b in pairings]
    return dict(zip(pairings, _play_pairs(env, params, policies, keys, num_episodes)))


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
    return _play(env, params, first, {"second": second}, [key], num_episodes)["second"]


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a binomial rate."""
    if trials <= 0:
        return 0.0, 1.0
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def make_evaluate(env: PursuitEvasion, params: EnvParams, policy_fn: Policy, num_episodes: int):
    """evaluate(policy_params, opponent_params, key) -> {rival: match counts}: a trained
    policy (`policy_fn` with `policy_params`, greedy) against a frozen self-play opponent (the
    same `policy_fn` with `opponent_params`) and the reference policies `pursuit` and `random`,
    each `num_episodes` episodes, half a side; one compiled program for every policy scored."""

    def evaluate(policy_params, opponent_params, key: chex.PRNGKey):
        rivals = {
            "opponent": (policy_fn, opponent_params),
            "pursuit": (REFERENCE_POLICIES["pursuit"], None),
            "random": (REFERENCE_POLICIES["random"], None),
        }
        return matches(env, params, (policy_fn, policy_params), rivals, key, num_episodes)

    return evaluate
