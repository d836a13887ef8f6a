"""MADDPG (Lowe et al. 2017) for a cooperative camp: deterministic actors and one centralised
critic on the global state and every teammate's action (SPEC §2.5).

The camp's critic Q_φ(s, a_1..a_N) values the team reward from the team-centric global state
and the joint action (the actions of UAVs not alive are zeros; one network for both camps):

    y = R + γ (1 − terminated) Q_φ̄(s′, μ_θ̄(o′_1)..μ_θ̄(o′_N)),

the next actions of the UAVs alive after the step. The actor (shared by the agents) ascends,
for each alive agent i, Q_φ(s, a_1..μ_θ(o_i)..a_N): its own action from the actor, its
teammates' from the buffer, so agent i's term sends gradient through a_i alone.

With `reward="agent"` (Lowe et al.'s own form: a critic per agent, each of its agent's reward)
one shared critic Q_φ(s, a_1..a_N, o_i, i) reads agent i's observation and one-hot index too
(so that it knows which slot of the joint action is agent i's) and values agent i's own
reward, its bootstrap cut where agent i is caught:

    y_i = r_i + γ (1 − terminated) alive′_i Q_φ̄(s′, μ_θ̄(o′_1)..μ_θ̄(o′_N), o′_i, i),

and agent i's actor term is its own critic's, Q_φ(s, a_1..μ_θ(o_i)..a_N, o_i, i).

The critic's input grows with the team (N actions), which mean-field critics avoid; it is the
paper's centralised-critic baseline.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import chex
import jax
import jax.numpy as jnp

from jaxswarm import networks
from jaxswarm.algos import common
from jaxswarm.algos.base import Algorithm, TeamBatch, check_config
from jaxswarm.algos.common import ACTION_DIM


@dataclasses.dataclass(frozen=True)
class MADDPGConfig(common.ActorCriticConfig):
    """MADDPG: the actor-critic hyper-parameters every deterministic actor here shares, then
    its own.

    Attributes:
        reward: what the critic values: "team", one Q(s, a) of the team reward, or "agent",
            one Q(s, a, o_i, i) of each agent's own reward (`egocentric` then shapes its o_i;
            with "team" it concerns the actor only).
    """

    reward: Literal["team", "agent"] = "team"

    def __post_init__(self):
        checks = [(self.reward in ("team", "agent"), "reward must be 'team' or 'agent'")]
        check_config(self, "maddpg", checks + self.shared_checks())

    def build(self, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
        return make_maddpg(self, obs_dim, state_dim, team_size)


def make_maddpg(config: MADDPGConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """MADDPG for camps of `team_size` agents with observations f32[obs_dim] and flattened
    team-centric global states f32[state_dim]."""
    nc, n = config.num_critics, team_size
    per_agent = config.reward == "agent"
    actor = common.deterministic_actor(config, obs_dim)
    features = networks.body_frame if config.egocentric else (lambda obs: obs)
    obs_width = networks.body_frame_dim(obs_dim) if config.egocentric else obs_dim
    own_width = obs_width + n if per_agent else 0

    def make_critic(key: chex.PRNGKey) -> networks.MLP:
        sizes = [state_dim + own_width + n * ACTION_DIM, *config.critic_hidden, 1]
        return networks.MLP(sizes, rngs=networks.Rngs(key))

    critic_def, _ = networks.split(make_critic(jax.random.key(0)))
    actor_tx, critic_tx = common.optimisers(config)

    def q(params, state, actions, alive, obs):
        """Q f32[...]: state f32[..., S], joint actions f32[..., N, d] (zeroed where not
        alive), and with `reward="agent"` the valued agent's observation and one-hot index
        obs f32[..., obs_width + N] (`own`)."""
        joint = jnp.where(alive[..., None], actions, 0.0).reshape(actions.shape[:-2] + (-1,))
        inputs = [state, joint] + ([obs] if per_agent else [])
        return networks.merge(critic_def, params)(jnp.concatenate(inputs, -1))[..., 0]

    expand = lambda x: jnp.broadcast_to(x[:, None], (x.shape[0], n) + x.shape[1:])  # [B, i, ...]

    def own(obs):
        """f32[B, N, obs_width + N]: each agent's (features of its) observation and index."""
        ids = jnp.broadcast_to(jnp.eye(n, dtype=obs.dtype), obs.shape[:-1] + (n,))
        return jnp.concatenate([features(obs), ids], -1)

    def values(params, state, obs, actions, alive):
        """The critics' values f32[C, B] (team) or f32[C, B, N] (agent i's, agent)."""
        if per_agent:
            args = (expand(state), expand(actions), expand(alive), own(obs))
        else:
            args = (state, actions, alive, None)
        return jax.vmap(q, in_axes=(0, None, None, None, None))(params, *args)

    def init(key: chex.PRNGKey) -> common.ActorCriticState:
        key_actor, key_critic = jax.random.split(key)
        params = [networks.split(make_critic(k))[1] for k in jax.random.split(key_critic, nc)]
        return common.init_state(actor.init(key_actor), params, actor_tx, critic_tx)

    def update(state: common.ActorCriticState, batch: TeamBatch, key: chex.PRNGKey):
        a_next = actor.policy(state.actor_target, batch.next_obs, None)
        a_next = common.smooth_targets(a_next, key, config.target_noise)
        args = (batch.next_state, batch.next_obs, a_next, batch.next_alive)
        q_next = jnp.min(values(state.critic_target, *args), axis=0)
        alive = batch.alive.astype(jnp.float32)
        if per_agent:  # y f32[B, N]: an agent caught in the step has no future reward
            keep = (1.0 - batch.terminated)[:, None] * batch.next_alive
            y = batch.agent_reward + config.gamma * keep * q_next
            weights = batch.weights[:, None] * alive
        else:  # y f32[B]
            y = batch.reward + config.gamma * (1.0 - batch.terminated) * q_next
            weights = batch.weights
        y = jax.lax.stop_gradient(y)
        alive_count = jnp.maximum(jnp.sum(alive), 1.0)
        count = alive_count if per_agent else y.shape[0]

        def critic_loss(params):
            pred = values(params, batch.state, batch.obs, batch.actions, batch.alive)
            return jnp.sum(weights * jnp.sum((pred - y) ** 2, 0)) / count, pred[0]

        (loss_c, pred), grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critic)
        critic, critic_opt = common.apply(critic_tx, grads, state.critic_opt, state.critic)

        first = jax.tree.map(lambda x: x[0], state.critic)

        def objective_of(actions):
            joints = common.own_action_joints(actions, batch.actions)  # [B, i, j, d]
            mine = own(batch.obs) if per_agent else None
            value = q(first, expand(batch.state), joints, expand(batch.alive), mine)  # [B, i]
            return jnp.sum(alive * value) / alive_count

        actor_params, actor_opt, loss_a, objective = common.actor_step(
            actor, actor_tx, config, state, batch.obs, objective_of
        )

        new_state = common.advance(state, actor_params, critic, actor_opt, critic_opt, config.tau)
        metrics = {
            "critic_loss": loss_c / nc,
            "actor_loss": loss_a,
            "q_mean": objective,
            "target_mean": jnp.sum(alive * y) / count if per_agent else jnp.mean(y),
        }
        td = jnp.abs(pred - y)
        if per_agent:  # a team transition's priority: its alive agents' mean TD error
            td = jnp.sum(alive * td, -1) / jnp.maximum(jnp.sum(alive, -1), 1.0)
        return new_state, metrics, td

    return Algorithm(init, actor.act, update, actor.policy, lambda state: state.actor)
