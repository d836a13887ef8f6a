"""The views of collected data the trainer learns from: a replay item of one env step (both
camps), each camp's team transitions in it (`team_view`, with the episode clock), the
learner's and the opponent's rows of the envs (`sides`), and the learner's trajectories of an
on-policy phase (`learner_trajectories`)."""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxswarm.algos import TeamBatch
from jaxswarm.env import EnvParams, EnvState, PursuitEvasion


class Item(NamedTuple):
    """One env step in the replay buffer (all agents, both camps)."""

    state: EnvState
    actions: chex.Array  # f32[n, 2]
    reward: chex.Array  # f32[n] every agent's reward (unscaled)
    terminated: chex.Array  # bool[]
    next_state: EnvState  # the real next state (before any auto-reset)


def team_view(
    env: PursuitEvasion,
    params: EnvParams,
    items: Item,
    obs: chex.Array,
    next_obs: chex.Array,
    team: int,
    reward_scale: float,
    clock: bool,
) -> TeamBatch:
    """The team transitions of `team` (0 red, 1 blue) in sampled items (leading batch axis);
    obs / next_obs f32[B, n, obs_dim] are the items' observations of all agents. With `clock`
    off (`AlgorithmConfig.clock`) the batch's episode clock reads 0."""
    rows = slice(0, env.n_red) if team == 0 else slice(env.n_red, env.n_agents)
    gstate = jax.vmap(env.global_state, in_axes=(0, None, None))
    flat = lambda s: gstate(s, team, params).reshape(s.pos.shape[0], -1)
    ended = items.terminated | (items.next_state.t >= params.max_steps)  # the return ends
    return TeamBatch(
        obs=obs[:, rows],
        state=flat(items.state),
        actions=items.actions[:, rows],
        alive=items.state.alive[:, rows],
        reward=reward_scale * jnp.sum(items.reward[:, rows], axis=-1),
        agent_reward=reward_scale * items.reward[:, rows],
        terminated=ended.astype(jnp.float32),
        next_obs=next_obs[:, rows],
        next_state=flat(items.next_state),
        next_alive=items.next_state.alive[:, rows],
        clock=read_clock(items.state.t, params, clock),
        next_clock=read_clock(items.next_state.t, params, clock),
        weights=jnp.ones(items.reward.shape[0]),
    )


def episode_clock(t: chex.Array, params: EnvParams) -> chex.Array:
    """f32[...]: the fraction of the episode's max_steps left after t steps."""
    return (params.max_steps - t).astype(jnp.float32) / params.max_steps


def read_clock(t: chex.Array, params: EnvParams, clock: bool) -> chex.Array:
    """f32[...]: the episode clock a value function reads after t steps, 0 with `clock` off."""
    return episode_clock(t, params) if clock else jnp.zeros(jnp.shape(t), jnp.float32)


def sides(x: chex.Array, n: int) -> tuple[chex.Array, chex.Array]:
    """Split f32[E, 2n, ...] into (learner rows, opponent rows), each f32[E, n, ...]: the
    learner is red in the first half of the envs and blue in the second."""
    half = x.shape[0] // 2
    red, blue = x[:, :n], x[:, n:]
    learner = jnp.concatenate([red[:half], blue[half:]])
    opponent = jnp.concatenate([blue[:half], red[half:]])
    return learner, opponent


def unsides(learner: chex.Array, opponent: chex.Array) -> chex.Array:
    """Inverse of `sides`: f32[E, 2n, ...] with red rows first."""
    half = learner.shape[0] // 2
    red = jnp.concatenate([learner[:half], opponent[half:]])
    blue = jnp.concatenate([opponent[:half], learner[half:]])
    return jnp.concatenate([red, blue], axis=1)


def learner_trajectories(
    env: PursuitEvasion,
    params: EnvParams,
    items: Item,
    before: chex.Array,
    reward_scale: float,
    clock: bool,
) -> TeamBatch:
    """The learner's team transitions [T, E] in collected items (time-major Item [T, E], and
    `before` f32[T, E, n, 3] each step's flagged last actions): red in the first half of the
    envs, blue in the second (`sides`)."""
    steps, half = items.terminated.shape[0], items.terminated.shape[1] // 2
    observe = jax.vmap(env.observe, in_axes=(0, None))

    def camp(team, envs):
        part = jax.tree.map(lambda x: x[:, envs].reshape((-1,) + x.shape[2:]), items)
        obs, next_obs = observe(part.state, params), observe(part.next_state, params)
        view = team_view(env, params, part, obs, next_obs, team, reward_scale, clock)
        rows = slice(0, env.n_red) if team == 0 else slice(env.n_red, env.n_agents)
        last = before[:, envs, rows]
        view = view._replace(last_actions=last.reshape((-1,) + last.shape[2:]))
        return jax.tree.map(lambda x: x.reshape((steps, half) + x.shape[1:]), view)

    red, blue = camp(0, slice(0, half)), camp(1, slice(half, None))
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b], axis=1), red, blue)
