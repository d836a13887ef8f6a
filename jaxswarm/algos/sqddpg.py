"""SQDDPG (Wang et al. 2020): deterministic actors and a Shapley Q critic built from approximate
marginal contributions (docs/model.md §2.5), the variant that SMFMARL's mean field replaces.

Reference: Wang et al. 2020, "Shapley Q-value: A Local Reward Approach to Solve Global Reward
Games"; the authors' code hsvgbkhgbv/SQDDPG (models/sqddpg.py). Agent i's Shapley Q-value
averages a learnt marginal contribution over K sampled coalitions:

    Q^Φ_i(o, a) = alive_i · (1/K) Σ_k Φ̂_φ(o_1..o_N, τ, a ⊙ 1[C_{k,i} ∪ {i}], 1[C_{k,i} ∪ {i}], i),

o_1..o_N the camp's observations (the reference's critic reads every agent's observation, not
a global state), τ the episode clock, C_{k,i} the alive agents before i in the k-th random
order (`shapley.coalition_masks`), a ⊙ 1[·] the joint action in agent-id slots with the
actions outside the coalition zeroed, and 1[·] the coalition's membership flags. The critic
regresses the team's Σ_i Q^Φ_i(o, a) on the buffer's actions onto

    y = R + γ (1 − terminated) Σ_i Q^Φ̄_i(o′, μ_θ̄(o′)),

with fresh coalitions of the agents alive after the step. The shared actor ascends, for each
alive agent i, Q^Φ_i(o, a) with every agent's action from the current actor, the teammates'
held fixed (the reference's actor update: the current policies' actions, gradient to agent
i's policy alone).

Departures, all deliberate: one Φ̂ and one actor shared by the agents (the reference has a network
per agent), so Φ̂ also reads one-hot i; the membership flags (the reference only zeroes the actions
outside the coalition: with continuous actions a zero is a real action); the episode clock is an
input (with `clock` on; off by default it reads 0); a deterministic actor with Gaussian exploration
(the reference's continuous path is untested; its runs sample Gumbel-softmax actions); the shared
actor-critic recipe and update schedule (twin critics, target smoothing, one critic step per actor
step, where the reference takes ten critic steps and one actor step every 100 env steps, soft
targets τ 0.1 every 200 steps and clamps each gradient element at ±1); K = 2 samples, as SMFMARL's
(the reference uses 1, and 5 in cooperative navigation).

Φ̂ reads the whole joint action, so its input and the number of evaluations (K · N per state)
grow with the team; SMFMARL's coalition enters only through its mean field.
"""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp

from jaxswarm.algos import common, networks, shapley
from jaxswarm.algos.base import Algorithm, TeamBatch, check_config
from jaxswarm.algos.common import ACTION_DIM


@dataclasses.dataclass(frozen=True)
class SQDDPGConfig(common.ActorCriticConfig):
    """SQDDPG: the actor-critic hyper-parameters every deterministic actor here shares, then
    its own.

    Attributes:
        num_coalitions: K, coalition samples per transition and update (as SMFMARL's).
    """

    num_coalitions: int = 2

    def __post_init__(self):
        checks = [(self.num_coalitions >= 1, "num_coalitions must be >= 1")]
        check_config(self, "sqddpg", checks + self.shared_checks())

    def build(self, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
        return make_sqddpg(self, obs_dim, state_dim, team_size)


def coalition_joints(masks: chex.Array, joints: chex.Array) -> tuple[chex.Array, chex.Array]:
    """(joint f32[..., K, N, N, d], members f32[..., K, N, N]): agent i's joint action
    joints[..., i, :, :] (f32[..., N, N, d]) masked to C_{k,i} ∪ {i} by masks bool[..., K, N,
    N] (row i: the members of C_{k,i}), and the membership flags of that coalition."""
    n = masks.shape[-1]
    members = masks | jnp.eye(n, dtype=bool)
    joint = jnp.where(members[..., None], joints[..., None, :, :, :], 0.0)
    return joint, members.astype(joints.dtype)


def team_inputs(features, obs: chex.Array, clock: chex.Array) -> chex.Array:
    """f32[B, N·obs_width + 1]: the camp's observation features and the episode clock."""
    flat = features(obs).reshape(obs.shape[0], -1)
    return networks.with_clock(flat, clock)


def shapley_q(critic, team: chex.Array, joints, alive: chex.Array, masks) -> chex.Array:
    """Q^Φ f32[B, N]: agent i's Shapley Q of its joint action joints[:, i] f32[B, N, N, d],
    alive_i · (1/K) Σ_k Φ̂(o, τ, joint ⊙ 1[C_{k,i} ∪ {i}], 1[C_{k,i} ∪ {i}], i) for masks
    bool[B, K, N, N], team f32[B, ·] the camp's `team_inputs`."""
    n = alive.shape[-1]
    z = critic.encode(team)[:, None, None, :]  # [B, 1, 1, H]: once per state
    joint, members = coalition_joints(masks, joints)
    phi = critic.contribution(z, joint, members, jnp.eye(n))  # [B, K, N]
    return jnp.where(alive, jnp.mean(phi, axis=1), 0.0)


def team_q(critic, team, actions, alive, masks) -> chex.Array:
    """Σ_i Q^Φ_i f32[B] when every agent's joint action is `actions` f32[B, N, d]."""
    n = alive.shape[-1]
    joints = jnp.broadcast_to(actions[:, None], (actions.shape[0], n) + actions.shape[1:])
    return jnp.sum(shapley_q(critic, team, joints, alive, masks), axis=-1)


def targets(merge, critics_target, team_next, next_actions, masks_next, batch, gamma: float):
    """y f32[B] = R + γ (1 − terminated) min_c Σ_i Q^Φ̄_{c,i}(o′, μ̄(o′)): critics_target the
    target critics' params (stacked [C]; merge(params) -> `MarginalCritic`), team_next the
    next step's `team_inputs`, next_actions f32[B, N, 2] the target actor's, masks_next
    bool[B, K, N, N] fresh coalitions of the agents alive after the step."""
    value = lambda p: team_q(merge(p), team_next, next_actions, batch.next_alive, masks_next)
    q_next = jax.vmap(value)(critics_target)
    y = batch.reward + gamma * (1.0 - batch.terminated) * jnp.min(q_next, axis=0)
    return jax.lax.stop_gradient(y)


def critic_loss(merge, critics, team, batch: TeamBatch, y: chex.Array, masks: chex.Array):
    """(loss, Σ_i Q^Φ_i f32[B] of the first critic): Σ_c of the importance-weighted mean
    squared error of Σ_i Q^Φ_{c,i}(o, a) on the buffer's actions against y (critics' params
    stacked [C])."""
    value = lambda p: team_q(merge(p), team, batch.actions, batch.alive, masks)
    pred = jax.vmap(value)(critics)
    return jnp.mean(batch.weights * jnp.sum((pred - y) ** 2, 0)), pred[0]


def actor_objective(critic, team, batch: TeamBatch, actions: chex.Array, masks: chex.Array):
    """f32[]: the mean over alive agents i of Q^Φ_i(o, a) with every agent's action from
    `actions` f32[B, N, 2] (the actor's), the teammates' held fixed in agent i's term."""
    fixed = jax.lax.stop_gradient(actions)
    joints = common.own_action_joints(actions, fixed)  # [B, i, j, d]: live in slot i only
    values = shapley_q(critic, team, joints, batch.alive, masks)  # [B, i]
    return common.masked_mean(values, batch.alive)


def make_sqddpg(config: SQDDPGConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """SQDDPG for camps of `team_size` agents with observations f32[obs_dim] (the global state
    is not read: Φ̂ reads the camp's observations)."""
    del state_dim
    n, k = team_size, config.num_coalitions
    features, obs_width = networks.obs_features(obs_dim, config.egocentric)

    def make_critic(key: chex.PRNGKey) -> networks.MarginalCritic:
        return networks.MarginalCritic(
            n * obs_width + 1, n, config.critic_hidden, ACTION_DIM, rngs=networks.Rngs(key)
        )

    parts = common.parts(config, obs_dim, make_critic)
    merge = parts.merge

    def update(state: common.ActorCriticState, batch: TeamBatch, key: chex.PRNGKey, progress):
        del progress
        key_now, key_next, key_smooth = jax.random.split(key, 3)
        masks = shapley.sample_masks(key_now, batch.alive, k)
        masks_next = shapley.sample_masks(key_next, batch.next_alive, k)
        a_next = parts.actor.policy(state.actor_target, batch.next_obs, None)
        a_next = common.smooth_targets(a_next, key_smooth, config.target_noise)
        team, team_next = (
            team_inputs(features, o, c)
            for o, c in ((batch.obs, batch.clock), (batch.next_obs, batch.next_clock))
        )
        y = targets(merge, state.critic_target, team_next, a_next, masks_next, batch, config.gamma)
        state, step = common.update(
            parts,
            config,
            state,
            batch.obs,
            lambda critics: critic_loss(merge, critics, team, batch, y, masks),
            lambda first, actions, _: actor_objective(merge(first), team, batch, actions, masks),
        )
        metrics = common.metrics(config, step, jnp.mean(y))
        return state, metrics, jnp.abs(step.critic_aux - y)

    return common.algorithm(parts, update)
