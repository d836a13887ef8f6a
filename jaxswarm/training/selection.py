"""Choosing a run's output policy by its play against the reference policies.

Self-play's last iterate oscillates, so the run keeps the policies of its best-evaluated
chunks (`keep`, after each chunk's evaluation) and at the end re-plays every kept candidate on
the same fresh episodes (`make_reselect`); the best there is the output (`best`). The final
evaluation then scores the output on episodes of its own, which neither choice saw.

A score is `min_win_rate` (the worse of the win rates against `random` and `pursuit`: a
policy must beat both) or `mean_win_rate`, in [0, 1]; empty slots score -1.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import chex
import jax
import jax.numpy as jnp
from flax import struct

from jaxswarm.env import EnvParams, PursuitEvasion
from jaxswarm.evaluation.evaluate import matches
from jaxswarm.evaluation.policies import REFERENCE_POLICIES
from jaxswarm.training.config import SELECTION_RIVALS

EMPTY = -1.0  # the score of an empty slot


@struct.dataclass
class Candidates:
    """The kept policies, best first, stacked on a leading axis of `slots` entries."""

    params: Any
    score: chex.Array  # f32[slots] each one's chunk evaluation score (EMPTY: no policy)
    chunk: chex.Array  # i32[slots] the chunk it comes from, counted from 1 (0: none)


def init(policy: Any, slots: int) -> Candidates:
    stack = jax.tree.map(lambda x: jnp.stack([x] * slots), policy)
    return Candidates(stack, jnp.full((slots,), EMPTY, jnp.float32), jnp.zeros(slots, jnp.int32))


def reference_win_rates(ev: dict[str, dict[str, chex.Array]]) -> dict[str, chex.Array]:
    """{reference policy: win rate} of an evaluation (`evaluate.matches`)."""
    return {name: ev[name]["win_rate"] for name in SELECTION_RIVALS}


def score(win_rates: dict[str, chex.Array], how: str) -> chex.Array:
    """One score from {reference policy: win rate}: "min_win_rate" or "mean_win_rate",
    elementwise over any leading axes."""
    rates = jnp.stack([win_rates[name] for name in SELECTION_RIVALS])
    return {"min_win_rate": jnp.min, "mean_win_rate": jnp.mean}[how](rates, axis=0)


def keep(cands: Candidates, policy: Any, value: chex.Array, chunk: chex.Array) -> Candidates:
    """`cands` with `policy` (of score `value`, from `chunk`) entered in order if it scores at
    least as well as the last kept one; it goes before equal scores, so later chunks win
    ties, and the last one drops out."""
    slots = jnp.arange(cands.score.shape[0])
    place = jnp.sum(cands.score > value)  # == the number of slots: not kept

    def insert(new, old):
        mask = lambda m: m.reshape(m.shape + (1,) * (old.ndim - 1))
        shifted = jnp.concatenate([old[:1], old[:-1]])  # slot i <- slot i - 1
        new = jnp.broadcast_to(jnp.asarray(new, old.dtype), old.shape[1:])
        return jnp.where(mask(slots < place), old, jnp.where(mask(slots == place), new, shifted))

    return Candidates(
        jax.tree.map(insert, policy, cands.params),
        insert(value, cands.score),
        insert(chunk, cands.chunk),
    )


def best(cands: Candidates) -> Any:
    """The first kept policy's params."""
    return jax.tree.map(lambda x: x[0], cands.params)


def make_reselect(
    env: PursuitEvasion, params: EnvParams, policy_fn: Callable, how: str, num_episodes: int
):
    """reselect(cands, key) -> (cands, scores f32[slots], win_rates): every kept candidate
    plays the reference policies on the same `num_episodes` episodes each (both sides), and the
    candidates are reordered by `score(.., how)` there, best first (ties keep their order;
    empty slots stay last and score EMPTY). `cands.score` stays each one's chunk score;
    `scores` and `win_rates` ({reference policy: f32[slots]}) are the re-selection's, in the
    new order."""
    rivals = {name: (REFERENCE_POLICIES[name], None) for name in SELECTION_RIVALS}

    def reselect(cands: Candidates, key: chex.PRNGKey):
        rates = lambda p: reference_win_rates(
            matches(env, params, (policy_fn, p), rivals, key, num_episodes)
        )
        win_rates = jax.vmap(rates)(cands.params)
        kept = cands.chunk > 0
        scores = jnp.where(kept, score(win_rates, how), EMPTY)
        order = jnp.argsort(-jnp.where(kept, scores, -jnp.inf), stable=True)
        take = lambda x: x[order]
        reordered = Candidates(
            jax.tree.map(take, cands.params), take(cands.score), take(cands.chunk)
        )
        win_rates = {k: take(jnp.where(kept, v, EMPTY)) for k, v in win_rates.items()}
        return reordered, take(scores), win_rates

    return reselect
