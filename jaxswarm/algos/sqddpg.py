"""SQDDPG (Wang et al. 2020): deterministic actors and a Shapley Q critic built from approximate
marginal contributions (docs/model.md §2.5), the variant that SMFMARL's mean field replaces.

Agent i's Shapley Q-value averages a learnt marginal contribution over K sampled coalitions:

    Q^Φ_i(s, a) = alive_i · (1/K) Σ_k Φ̂_φ(s, a ⊙ 1[C_{k,i} ∪ {i}], i),

C_{k,i} the alive agents before i in the k-th random order (`shapley.coalition_masks`) and
a ⊙ 1[·] the joint action with the actions outside the coalition (and of UAVs not alive)
masked by zeros. The critic regresses the team's Σ_i Q^Φ_i(s, a) on the buffer's actions onto

    y = R + γ (1 − terminated) Σ_i Q^Φ̄_i(s′, μ_θ̄(o′)),

with fresh coalitions of the agents alive after the step. The shared actor ascends, for each
alive agent i, Q^Φ_i(s, a) with its own action from the actor and its teammates' from the
buffer (as MADDPG's actor, `common.own_action_joints`).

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


def coalition_joints(masks: chex.Array, joints: chex.Array) -> chex.Array:
    """f32[..., K, N, N, d]: agent i's joint action joints[..., i, :, :] (f32[..., N, N, d])
    masked to C_{k,i} ∪ {i} by masks bool[..., K, N, N] (row i: the members of C_{k,i})."""
    n = masks.shape[-1]
    members = masks | jnp.eye(n, dtype=bool)
    return jnp.where(members[..., None], joints[..., None, :, :, :], 0.0)


def shapley_q(
    critic: networks.MarginalCritic,
    state: chex.Array,
    joints: chex.Array,
    alive: chex.Array,
    masks: chex.Array,
) -> chex.Array:
    """Q^Φ f32[B, N]: agent i's Shapley Q of its joint action joints[:, i] f32[B, N, N, d],
    alive_i · (1/K) Σ_k Φ̂(s, joint ⊙ 1[C_{k,i} ∪ {i}], i) for masks bool[B, K, N, N]."""
    n = alive.shape[-1]
    z = critic.encode(state)[:, None, None, :]  # [B, 1, 1, H]: once per state
    phi = critic.contribution(z, coalition_joints(masks, joints), jnp.eye(n))  # [B, K, N]
    return jnp.where(alive, jnp.mean(phi, axis=1), 0.0)


def team_q(critic, state, actions, alive, masks) -> chex.Array:
    """Σ_i Q^Φ_i f32[B] when every agent's joint action is `actions` f32[B, N, d]."""
    n = alive.shape[-1]
    joints = jnp.broadcast_to(actions[:, None], (actions.shape[0], n) + actions.shape[1:])
    return jnp.sum(shapley_q(critic, state, joints, alive, masks), axis=-1)


def targets(merge, critics_target, next_actions, masks_next, batch: TeamBatch, gamma: float):
    """y f32[B] = R + γ (1 − terminated) min_c Σ_i Q^Φ̄_{c,i}(s′, a′): critics_target the
    target critics' params (stacked [C]; merge(params) -> `MarginalCritic`), next_actions
    f32[B, N, 2] the target actor's, masks_next bool[B, K, N, N] fresh coalitions of the agents
    alive after the step."""
    value = lambda p: team_q(merge(p), batch.next_state, next_actions, batch.next_alive, masks_next)
    q_next = jax.vmap(value)(critics_target)
    y = batch.reward + gamma * (1.0 - batch.terminated) * jnp.min(q_next, axis=0)
    return jax.lax.stop_gradient(y)


def critic_loss(merge, critics, batch: TeamBatch, y: chex.Array, masks: chex.Array):
    """(loss, Σ_i Q^Φ_i f32[B] of the first critic): Σ_c of the importance-weighted mean
    squared error of Σ_i Q^Φ_{c,i}(s, a) on the buffer's actions against y (critics' params
    stacked [C])."""
    value = lambda p: team_q(merge(p), batch.state, batch.actions, batch.alive, masks)
    pred = jax.vmap(value)(critics)
    return jnp.mean(batch.weights * jnp.sum((pred - y) ** 2, 0)), pred[0]


def actor_objective(critic, batch: TeamBatch, actions: chex.Array, masks: chex.Array):
    """f32[]: the mean over alive agents i of Q^Φ_i(s, a) with a_i from `actions` f32[B, N, 2]
    (the actor's) and the teammates' from the buffer (as MADDPG's actor)."""
    joints = common.own_action_joints(actions, batch.actions)  # [B, i, j, d]
    values = shapley_q(critic, batch.state, joints, batch.alive, masks)  # [B, i]
    return common.masked_mean(values, batch.alive)


def make_sqddpg(config: SQDDPGConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """SQDDPG for camps of `team_size` agents with observations f32[obs_dim] and flattened
    team-centric global states f32[state_dim]."""
    n, k = team_size, config.num_coalitions

    def make_critic(key: chex.PRNGKey) -> networks.MarginalCritic:
        return networks.MarginalCritic(
            state_dim, n, config.critic_hidden, ACTION_DIM, rngs=networks.Rngs(key)
        )

    parts = common.parts(config, obs_dim, make_critic)
    merge = parts.merge

    def update(state: common.ActorCriticState, batch: TeamBatch, key: chex.PRNGKey):
        key_now, key_next, key_smooth = jax.random.split(key, 3)
        masks = shapley.sample_masks(key_now, batch.alive, k)
        masks_next = shapley.sample_masks(key_next, batch.next_alive, k)
        a_next = parts.actor.policy(state.actor_target, batch.next_obs, None)
        a_next = common.smooth_targets(a_next, key_smooth, config.target_noise)
        y = targets(merge, state.critic_target, a_next, masks_next, batch, config.gamma)
        state, step = common.update(
            parts,
            config,
            state,
            batch.obs,
            lambda critics: critic_loss(merge, critics, batch, y, masks),
            lambda first, actions, _: actor_objective(merge(first), batch, actions, masks),
        )
        metrics = common.metrics(config, step, jnp.mean(y))
        return state, metrics, jnp.abs(step.critic_aux - y)

    return common.algorithm(parts, update)
