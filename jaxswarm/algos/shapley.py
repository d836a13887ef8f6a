"""Shapley credit over mean-field coalitions (docs/model.md §2.1, eq. 6, 13, 14).

A coalition sample is one random order of a camp's alive agents. Agent i's coalition C_{k,i} in
sample k is the set of agents before it, so its size is uniform on {0, ..., N_alive - 1} and the
marginal contribution v(C ∪ {i}) − v(C) averaged over samples is a Monte-Carlo estimate of i's
Shapley value (eq. 6). With a mean-field value function a coalition enters only through the mean
of its members' actions and its size (eq. 13).

Example::

    import jax, jax.numpy as jnp
    from jaxswarm.algos import shapley
    alive = jnp.array([True, True, False, True])
    actions = jax.random.uniform(jax.random.key(1), (4, 2), minval=-1, maxval=1)
    masks = shapley.coalition_masks(jax.random.key(0), alive, 8)   # bool[8, 4, 4]
    value = lambda mean, frac: jnp.sum(mean, -1) * frac            # any v(m, c)
    credit = shapley.shapley_mean_field_q(value, actions, alive, masks)  # f32[4], credit[2] == 0
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import chex
import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "coalition_ranks",
    "masks_from_ranks",
    "coalition_masks",
    "grand_coalition_masks",
    "sample_masks",
    "coalition_means",
    "coalition_sums",
    "shapley_mean_field_q",
    "prefix_means",
    "prefix_shapley_mean_field_q",
    "exact_shapley",
    "sampled_shapley",
]

ValueFn = Callable[[chex.Array, chex.Array], chex.Array]

# Rank given to dead agents: above every U[0, 1) draw, so they come last in every order.
_DEAD_RANK = 2.0


def coalition_ranks(key: chex.PRNGKey, alive: chex.Array, num_samples: int) -> chex.Array:
    """u f32[K, N]: one uniform draw per agent and sample; dead agents get 2 (they rank last).

    Sorting a row gives one uniformly random order of the alive agents.
    """
    u = jax.random.uniform(key, (num_samples, alive.shape[-1]))
    return jnp.where(alive, u, _DEAD_RANK)


def masks_from_ranks(u: chex.Array, alive: chex.Array) -> chex.Array:
    """masks bool[K, N, N] with masks[k, i, j] = (u_kj < u_ki) & alive_j: j is in C_{k,i}."""
    return (u[:, None, :] < u[:, :, None]) & alive[None, None, :]


def coalition_masks(key: chex.PRNGKey, alive: chex.Array, num_samples: int) -> chex.Array:
    """bool[K, N, N]: K shared random orders of the alive team; row i of sample k marks the
    agents before i (its coalition C_{k,i}). A dead agent's row is every alive agent."""
    return masks_from_ranks(coalition_ranks(key, alive, num_samples), alive)


def grand_coalition_masks(alive: chex.Array) -> chex.Array:
    """bool[1, N, N]: every other alive agent (the coalition of plain mean field, K = 0)."""
    n = alive.shape[-1]
    return (alive[None, :] & ~jnp.eye(n, dtype=bool))[None]


def sample_masks(key: chex.PRNGKey, alive: chex.Array, num_samples: int) -> chex.Array:
    """Fresh coalitions of a batch of transitions (alive bool[B, N]): bool[B, K, N, N], one
    key a transition (`coalition_masks`); with K = 0, bool[B, 1, N, N] of
    `grand_coalition_masks`."""
    if num_samples == 0:
        return jax.vmap(grand_coalition_masks)(alive)
    keys = jax.random.split(key, alive.shape[0])
    return jax.vmap(coalition_masks, in_axes=(0, 0, None))(keys, alive, num_samples)


def coalition_means(
    masks: chex.Array, actions: chex.Array, include_self: bool
) -> tuple[chex.Array, chex.Array]:
    """Mean field of each coalition (eq. 13).

    Args:
        masks: bool[K, N, N] from `coalition_masks`.
        actions: f32[N, d].
        include_self: False gives m⁻ over C_{k,i}; True gives m⁺ over C_{k,i} ∪ {i}.

    Returns:
        (mean f32[K, N, d], count f32[K, N]): count is |C| (plus one with include_self); the
        empty coalition has mean 0.
    """
    weights = masks.astype(actions.dtype)
    total = jnp.einsum("kij,jd->kid", weights, actions)
    count = jnp.sum(weights, axis=-1)
    if include_self:
        total, count = total + actions[None], count + 1.0
    return total / jnp.maximum(count, 1.0)[..., None], count


def coalition_sums(
    u: chex.Array, actions: chex.Array, alive: chex.Array
) -> tuple[chex.Array, chex.Array]:
    """Sum and size of each coalition C_{k,i} of the orders given by ranks u f32[K, N].

    The same coalitions as `masks_from_ranks(u, alive)`, from cumulative sums over each sorted
    order: K·N log N work and no N x N masks.

    Returns:
        (sum f32[K, N, d], count f32[K, N]): the actions and the number of the alive agents
        before agent i in order k.
    """
    order = jnp.argsort(u, axis=-1)
    position = jnp.argsort(order, axis=-1)  # position[k, i]: where agent i comes in order k
    sorted_actions = jnp.where(alive[order][..., None], actions[order], 0.0)  # [K, N, d]
    before = jnp.cumsum(sorted_actions, axis=1) - sorted_actions  # exclusive prefix sums
    total = jnp.take_along_axis(before, position[..., None], axis=1)
    count = jnp.minimum(position, jnp.sum(alive)).astype(actions.dtype)
    return total, count


def shapley_mean_field_q(
    value_fn: ValueFn, actions: chex.Array, alive: chex.Array, masks: chex.Array
) -> chex.Array:
    """Shapley mean-field credit (eq. 14), f32[N].

    Q^sh_i = alive_i · (1/K) Σ_k [v(m⁺_{k,i}, c⁺_{k,i}) − v(m⁻_{k,i}, c⁻_{k,i})], c = |C| / N.
    `value_fn(mean f32[..., d], size_fraction f32[...]) -> f32[...]` is v(s, ·, ·) at a fixed
    state. Within each sample the credits telescope: they sum to v(all alive) − v(∅).
    """
    n = actions.shape[0]
    m_minus, n_minus = coalition_means(masks, actions, include_self=False)
    m_plus, n_plus = coalition_means(masks, actions, include_self=True)
    gain = value_fn(m_plus, n_plus / n) - value_fn(m_minus, n_minus / n)
    return jnp.where(alive, jnp.mean(gain, axis=0), 0.0)


def prefix_means(
    u: chex.Array, actions: chex.Array, alive: chex.Array
) -> tuple[chex.Array, chex.Array, chex.Array]:
    """The N + 1 prefix coalitions of each order given by ranks u f32[K, N].

    Returns (mean f32[K, N + 1, d], count f32[N + 1], order i32[K, N]): prefix p is the first p
    agents of the order (order[k, p] is the agent at position p). Prefixes longer than the
    number of alive agents repeat the grand coalition's sum but not its count: callers keep
    p <= N_alive.
    """
    n = u.shape[-1]
    order = jnp.argsort(u, axis=-1)
    sorted_actions = jnp.where(alive[order][..., None], actions[order], 0.0)  # [K, N, d]
    sums = jnp.cumsum(sorted_actions, axis=1)
    sums = jnp.concatenate([jnp.zeros_like(sums[:, :1]), sums], axis=1)  # [K, N + 1, d]
    count = jnp.arange(n + 1, dtype=actions.dtype)
    return sums / jnp.maximum(count, 1.0)[None, :, None], count, order


def prefix_shapley_mean_field_q(
    value_fn: ValueFn, actions: chex.Array, alive: chex.Array, u: chex.Array
) -> chex.Array:
    """`shapley_mean_field_q` for the orders given by ranks u f32[K, N], in prefix form.

    Evaluates v on the N + 1 prefixes of each order (cumulative sums) instead of on 2N
    coalitions: the same credit, about half the value evaluations.
    """
    num_samples, n = u.shape
    means, count, order = prefix_means(u, actions, alive)
    values = value_fn(means, jnp.broadcast_to(count / n, (num_samples, n + 1)))  # [K, N + 1]
    gain_sorted = values[:, 1:] - values[:, :-1]  # gain of the agent at each position
    gain = jnp.zeros((num_samples, n), values.dtype)
    gain = gain.at[jnp.arange(num_samples)[:, None], order].set(gain_sorted)
    return jnp.where(alive, jnp.mean(gain, axis=0), 0.0)


def exact_shapley(coalition_value_fn: Callable[[chex.Array], chex.Array], n: int) -> chex.Array:
    """Exact Shapley values f32[n] by enumerating all 2^n coalitions (eq. 6); small n only.

    φ_i = Σ_{S ⊆ N∖{i}} |S|! (n − |S| − 1)! / n! · [v(S ∪ {i}) − v(S)], with
    `coalition_value_fn(member_mask bool[n]) -> f32` evaluated once per subset (vmapped).
    """
    if not 1 <= n <= 20:
        raise ValueError(f"exact_shapley: n must be in [1, 20], got {n}")
    subsets = np.array(list(itertools.product([False, True], repeat=n)))[:, ::-1]  # bit j = row
    values = jax.vmap(coalition_value_fn)(jnp.asarray(subsets))
    index = np.arange(2**n)
    sizes = subsets.sum(axis=1)
    weight = np.array([math.factorial(s) * math.factorial(n - s - 1) for s in range(n)])
    weight = weight / math.factorial(n)
    phi = []
    for i in range(n):
        without = index[~subsets[:, i]]
        with_i = without | (1 << i)
        w = jnp.asarray(weight[sizes[without]], values.dtype)
        phi.append(jnp.sum(w * (values[with_i] - values[without])))
    return jnp.stack(phi)


def sampled_shapley(
    coalition_value_fn: Callable[[chex.Array], chex.Array],
    key: chex.PRNGKey,
    alive: chex.Array,
    num_samples: int,
) -> chex.Array:
    """Monte-Carlo Shapley values f32[N] of the alive agents over `num_samples` random orders.

    The estimate of eq. 6 for any coalition value, with `coalition_value_fn(member_mask
    bool[N]) -> f32` as in `exact_shapley`: each order is evaluated on its N + 1 prefixes
    (vmapped), agent i's gain in it is v(prefix ∪ {i}) − v(prefix), and the credits are the
    mean gains. Dead agents join no prefix and get 0; within each order the gains sum to
    v(all alive) − v(∅).
    """
    n = alive.shape[-1]
    order = jnp.argsort(coalition_ranks(key, alive, num_samples), axis=-1)  # [K, N]
    position = jnp.argsort(order, axis=-1)  # position[k, j]: where agent j comes in order k
    prefix = jnp.arange(n + 1)
    members = (position[:, None, :] < prefix[None, :, None]) & alive  # [K, N + 1, N]
    values = jax.vmap(jax.vmap(coalition_value_fn))(members)  # [K, N + 1]
    gain_sorted = values[:, 1:] - values[:, :-1]  # gain of the agent at each position
    gain = jnp.take_along_axis(gain_sorted, position, axis=-1)
    return jnp.where(alive, jnp.mean(gain, axis=0), 0.0)
