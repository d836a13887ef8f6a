"""MADDPG (Lowe et al. 2017) for a cooperative camp: deterministic actors and one centralised
critic on the global state and every teammate's action (SPEC §2.5).

The camp's critic Q_φ(s, a_1..a_N) values the team reward from the team-centric global state
and the joint action (the actions of UAVs not alive are zeros; one network for both camps):

    y = R + γ (1 − terminated) Q_φ̄(s′, μ_θ̄(o′_1)..μ_θ̄(o′_N)),

the next actions of the UAVs alive after the step. The actor (shared by the agents) ascends,
for each alive agent i, Q_φ(s, a_1..μ_θ(o_i)..a_N): its own action from the actor, its
teammates' from the buffer, so agent i's term sends gradient through a_i alone.

The critic's input grows with the team (N actions), which mean-field critics avoid; it is the
paper's centralised-critic baseline.
"""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp

from jaxswarm import networks
from jaxswarm.algos import common
from jaxswarm.algos.base import Algorithm, TeamBatch, check_config
from jaxswarm.algos.common import ACTION_DIM


@dataclasses.dataclass(frozen=True)
class MADDPGConfig(common.ActorCriticConfig):
    """MADDPG: the actor-critic hyper-parameters every deterministic actor here shares (the
    critic reads the global state, so `egocentric` concerns the actor only)."""

    def __post_init__(self):
        check_config(self, "maddpg", self.shared_checks())

    def build(self, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
        return make_maddpg(self, obs_dim, state_dim, team_size)


def make_maddpg(config: MADDPGConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """MADDPG for camps of `team_size` agents with observations f32[obs_dim] and flattened
    team-centric global states f32[state_dim]."""
    nc, n = config.num_critics, team_size
    actor = common.deterministic_actor(config, obs_dim)

    def make_critic(key: chex.PRNGKey) -> networks.MLP:
        sizes = [state_dim + n * ACTION_DIM, *config.critic_hidden, 1]
        return networks.MLP(sizes, rngs=networks.Rngs(key))

    critic_def, _ = networks.split(make_critic(jax.random.key(0)))
    actor_tx, critic_tx = common.optimisers(config)

    def q(params, state, actions, alive):
        """Q(s, a) f32[...]: joint actions f32[..., N, d], zero where not alive."""
        joint = jnp.where(alive[..., None], actions, 0.0).reshape(actions.shape[:-2] + (-1,))
        return networks.merge(critic_def, params)(jnp.concatenate([state, joint], -1))[..., 0]

    critics = lambda params, *args: jax.vmap(q, in_axes=(0,) + (None,) * len(args))(params, *args)

    def init(key: chex.PRNGKey) -> common.ActorCriticState:
        key_actor, key_critic = jax.random.split(key)
        params = [networks.split(make_critic(k))[1] for k in jax.random.split(key_critic, nc)]
        return common.init_state(actor.init(key_actor), params, actor_tx, critic_tx)

    def update(state: common.ActorCriticState, batch: TeamBatch, key: chex.PRNGKey):
        a_next = actor.policy(state.actor_target, batch.next_obs, None)
        a_next = common.smooth_targets(a_next, key, config.target_noise)
        q_next = critics(state.critic_target, batch.next_state, a_next, batch.next_alive)
        q_next = jnp.min(q_next, axis=0)
        y = batch.reward + config.gamma * (1.0 - batch.terminated) * q_next
        y = jax.lax.stop_gradient(y)

        def critic_loss(params):
            pred = critics(params, batch.state, batch.actions, batch.alive)
            return jnp.mean(batch.weights * jnp.sum((pred - y) ** 2, 0)), pred[0]

        (loss_c, pred), grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critic)
        critic, critic_opt = common.apply(critic_tx, grads, state.critic_opt, state.critic)

        first = jax.tree.map(lambda x: x[0], state.critic)
        alive = batch.alive.astype(jnp.float32)

        def objective_of(actions):
            joints = common.own_action_joints(actions, batch.actions)  # [B, i, j, d]
            per_agent = lambda x: jnp.broadcast_to(x[:, None], (x.shape[0], n) + x.shape[1:])
            values = q(first, per_agent(batch.state), joints, per_agent(batch.alive))  # [B, i]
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
