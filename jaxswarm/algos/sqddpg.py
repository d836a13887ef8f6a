"""SQDDPG (Wang et al. 2020): deterministic actors and a Shapley Q critic built from approximate
marginal contributions (SPEC §2.5), the variant that SMFMARL's mean field replaces.

Agent i's Shapley Q-value averages a learnt marginal contribution over K sampled coalitions:

    Q^Φ_i(s, a) = alive_i · (1/K) Σ_k Φ̂_φ(s, a ⊙ 1[C_{k,i} ∪ {i}], i),

C_{k,i} the alive agents before i in the k-th random order (`jaxswarm.shapley.coalition_masks`)
and a ⊙ 1[·] the joint action with the actions outside the coalition (and of UAVs not alive)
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

from jaxswarm import networks, shapley
from jaxswarm.algos import common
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


def make_sqddpg(config: SQDDPGConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """SQDDPG for camps of `team_size` agents with observations f32[obs_dim] and flattened
    team-centric global states f32[state_dim]."""
    nc, n, k = config.num_critics, team_size, config.num_coalitions
    actor = common.deterministic_actor(config, obs_dim)

    def make_critic(key: chex.PRNGKey) -> networks.MarginalCritic:
        return networks.MarginalCritic(
            state_dim, n, config.critic_hidden, ACTION_DIM, rngs=networks.Rngs(key)
        )

    critic_def, _ = networks.split(make_critic(jax.random.key(0)))
    actor_tx, critic_tx = common.optimisers(config)

    def coalitions(key: chex.PRNGKey, alive: chex.Array) -> chex.Array:
        """Fresh coalitions per transition, masks bool[B, K, N, N]."""
        keys = jax.random.split(key, alive.shape[0])
        return jax.vmap(shapley.coalition_masks, in_axes=(0, 0, None))(keys, alive, k)

    def team_q(params, state, actions, alive, masks):
        """Σ_i Q^Φ_i f32[B] when every agent's joint action is `actions` f32[B, N, d]."""
        critic = networks.merge(critic_def, params)
        joints = jnp.broadcast_to(actions[:, None], (actions.shape[0], n) + actions.shape[1:])
        return jnp.sum(shapley_q(critic, state, joints, alive, masks), axis=-1)

    def init(key: chex.PRNGKey) -> common.ActorCriticState:
        key_actor, key_critic = jax.random.split(key)
        params = [networks.split(make_critic(k))[1] for k in jax.random.split(key_critic, nc)]
        return common.init_state(actor.init(key_actor), params, actor_tx, critic_tx)

    def update(state: common.ActorCriticState, batch: TeamBatch, key: chex.PRNGKey):
        key_now, key_next, key_smooth = jax.random.split(key, 3)
        masks = coalitions(key_now, batch.alive)
        masks_next = coalitions(key_next, batch.next_alive)

        a_next = actor.policy(state.actor_target, batch.next_obs, None)
        a_next = common.smooth_targets(a_next, key_smooth, config.target_noise)
        q_next = jax.vmap(team_q, in_axes=(0, None, None, None, None))(
            state.critic_target, batch.next_state, a_next, batch.next_alive, masks_next
        )
        y = batch.reward + config.gamma * (1.0 - batch.terminated) * jnp.min(q_next, axis=0)
        y = jax.lax.stop_gradient(y)

        def critic_loss(params):
            pred = jax.vmap(team_q, in_axes=(0, None, None, None, None))(
                params, batch.state, batch.actions, batch.alive, masks
            )
            return jnp.mean(batch.weights * jnp.sum((pred - y) ** 2, 0)), pred[0]

        (loss_c, pred), grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critic)
        critic, critic_opt = common.apply(critic_tx, grads, state.critic_opt, state.critic)

        first = networks.merge(critic_def, jax.tree.map(lambda x: x[0], state.critic))
        alive = batch.alive.astype(jnp.float32)

        def objective_of(actions):
            joints = common.own_action_joints(actions, batch.actions)  # [B, i, j, d]
            values = shapley_q(first, batch.state, joints, batch.alive, masks)  # [B, i]
            return jnp.sum(alive * values) / jnp.maximum(jnp.sum(alive), 1.0)

        actor_params, actor_opt, loss_a, objective = common.actor_step(
            actor, actor_tx, config, state, batch.obs, objective_of
        )

        new_state = common.advance(state, actor_params, critic, actor_opt, critic_opt, config.tau)
        metrics = {
            "critic_loss": loss_c / nc,
            "actor_loss": loss_a,
            "q_mean": objective,
            "target_mean": jnp.mean(y),
        }
        return new_state, metrics, jnp.abs(pred - y)

    return Algorithm(init, actor.act, update, actor.policy, lambda state: state.actor)
