"""Play whole episodes of two camp policies (one `lax.scan`, vmappable over keys), and many
episodes of several policy pairs in one batched rollout."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxswarm.env import EnvParams, EnvState, PursuitEvasion
from jaxswarm.evaluation.policies import Policy


class Trajectory(NamedTuple):
    """One episode, time on the leading axis; steps after the end repeat the final state.

    Attributes:
        states: EnvState with fields f32[T + 1, ...] (the reset state first).
        reward: f32[T, n]. done: bool[T] (True from the final step on).
        winner: i32[] (0 red, 1 blue, -1 draw, -2 not over within T steps).
        locks: i8[T, n, n] Γ of each step. length: i32[] steps played.
        actions: f32[T, n, 2] both camps' actions at each step (zero once over).
    """

    states: EnvState
    reward: chex.Array
    done: chex.Array
    winner: chex.Array
    locks: chex.Array
    length: chex.Array
    actions: chex.Array


def joint_actions(
    env: PursuitEvasion,
    obs: chex.Array,
    key: chex.PRNGKey,
    red: tuple[Policy, Any],
    blue: tuple[Policy, Any],
) -> chex.Array:
    """Both camps' actions f32[n, 2]; each policy sees only its own camp's observations."""
    key_red, key_blue = jax.random.split(key)
    (red_fn, red_params), (blue_fn, blue_params) = red, blue
    a_red = red_fn(red_params, obs[: env.n_red], key_red)
    a_blue = blue_fn(blue_params, obs[env.n_red :], key_blue)
    return jnp.concatenate([a_red, a_blue])


def play_episode(
    env: PursuitEvasion,
    params: EnvParams,
    red: tuple[Policy, Any],
    blue: tuple[Policy, Any],
    key: chex.PRNGKey,
    num_steps: int | None = None,
) -> Trajectory:
    """Plays one episode of `num_steps` (default: params.max_steps, must be concrete) steps.

    red and blue are (policy_fn, policy_params) pairs.
    """
    num_steps = int(params.max_steps) if num_steps is None else num_steps
    key_reset, key_run = jax.random.split(key)
    obs, state = env.reset(key_reset, params)

    def body(carry, key):
        obs, state, over, winner, length = carry
        key_act, key_step = jax.random.split(key)
        actions = joint_actions(env, obs, key_act, red, blue)
        next_obs, next_state, reward, done, info = env.step(key_step, state, actions, params)
        # Once over, hold the final state: later steps change and reward nothing.
        keep = lambda new, old: jnp.where(over, old, new)
        next_state = jax.tree.map(keep, next_state, state)
        next_obs = keep(next_obs, obs)
        reward = jnp.where(over, 0.0, reward)
        actions = jnp.where(over, 0.0, actions)
        locks = jnp.where(over, jnp.zeros_like(info["locks"]), info["locks"])
        winner = jnp.where(over, winner, info["winner"])
        length = length + (~over).astype(jnp.int32)
        over = over | done
        out = (next_state, reward, over, locks, actions)
        return (next_obs, next_state, over, winner, length), out

    init = (obs, state, jnp.array(False), jnp.array(-2, jnp.int32), jnp.array(0, jnp.int32))
    (_, _, _, winner, length), (states, reward, done, locks, actions) = jax.lax.scan(
        body, init, jax.random.split(key_run, num_steps)
    )
    states = jax.tree.map(lambda s0, s: jnp.concatenate([s0[None], s]), state, states)
    return Trajectory(states, reward, done, winner, locks, length, actions)


def play_episodes(
    env: PursuitEvasion,
    params: EnvParams,
    pairs: Sequence[tuple[tuple[Policy, Any], tuple[Policy, Any]]],
    keys: chex.Array,
    num_steps: int | None = None,
) -> tuple[chex.Array, chex.Array]:
    """(winner i32[P, E], length i32[P, E]) of E episodes of each of P (red, blue) pairs.

    Episode e of pair p is the one `play_episode(env, params, red_p, blue_p, keys[p, e])`
    plays, random stream included, but all P·E episodes step through one vmapped env program
    and each policy is called once per step on its own pair's episodes: one env trace and one
    compiled loop instead of P. keys: PRNG keys [P, E].
    """
    num_steps = int(params.max_steps) if num_steps is None else num_steps
    n_pairs, per_pair = keys.shape[:2]
    split = jax.vmap(jax.random.split)
    pair_keys = split(keys.reshape(-1))  # as play_episode splits each key
    first, rest = pair_keys[:, 0], pair_keys[:, 1]
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(first, params)
    step_keys = jax.vmap(lambda k: jax.random.split(k, num_steps))(rest).T  # [T, P·E]
    actions_of = [
        jax.vmap(lambda o, k, red=red, blue=blue: joint_actions(env, o, k, red, blue))
        for red, blue in pairs
    ]
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def body(carry, keys_t):
        obs, state, over, winner, length = carry
        both = split(keys_t)
        key_act, key_step = both[:, 0], both[:, 1]
        groups = lambda x: x.reshape((n_pairs, per_pair) + x.shape[1:])
        actions = jnp.concatenate(
            [act(o, k) for act, o, k in zip(actions_of, groups(obs), groups(key_act))]
        )
        next_obs, next_state, _, done, info = step(key_step, state, actions, params)
        keep = lambda new, old: jnp.where(
            over.reshape(over.shape + (1,) * (new.ndim - 1)), old, new
        )
        winner = jnp.where(over, winner, info["winner"])
        length = length + (~over).astype(jnp.int32)
        carry = (keep(next_obs, obs), jax.tree.map(keep, next_state, state), over | done)
        return (*carry, winner, length), None

    size = n_pairs * per_pair
    init = (
        obs,
        state,
        jnp.zeros(size, bool),
        jnp.full(size, -2, jnp.int32),
        jnp.zeros(size, jnp.int32),
    )
    (_, _, _, winner, length), _ = jax.lax.scan(body, _varying(init, first), step_keys)
    return winner.reshape(n_pairs, per_pair), length.reshape(n_pairs, per_pair)


def _varying(tree: Any, keys: chex.Array) -> Any:
    """`tree`, unchanged in value, made to depend on `keys` (one per leading entry): under an
    outer vmap (over seeds) every leaf of a scan's carry is then batched from the start, so
    the scan's batching rule batches the loop body once instead of once more for each leaf
    the body makes batched (tracing, not running, is most of a small run's start)."""
    zero = (jax.random.key_data(keys)[..., 0] & 0).astype(jnp.int32)  # i32[size], all 0

    def vary(x):
        z = zero.reshape(zero.shape + (1,) * (x.ndim - 1))
        return x | z.astype(bool) if x.dtype == bool else x + z.astype(x.dtype)

    return jax.tree.map(vary, tree)
