"""MADDPG (Lowe et al. 2017) for a cooperative camp: deterministic actors and one centralised
critic on the global state and every teammate's action (docs/model.md §2.5).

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

The losses are module-level functions of the critic `q(params, state f32[..., S], joint actions
f32[..., N, 2], alive bool[..., N], own f32[..., obs_width + N] or None) -> f32[...]` (`own`:
with `reward="agent"`, the valued agent's observation features and one-hot index).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import chex
import jax
import jax.numpy as jnp

from jaxswarm.algos import common, networks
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


def expand(x: chex.Array, n: int) -> chex.Array:
    """x f32[B, ...] repeated for each of the N agents: f32[B, N, ...] (agent i's copy)."""
    return jnp.broadcast_to(x[:, None], (x.shape[0], n) + x.shape[1:])


def critic_values(q, critics, state, own, actions, alive) -> chex.Array:
    """The critics' values f32[C, B] of the team (own None) or f32[C, B, N] of each agent i
    (own f32[B, N, obs_width + N], `reward="agent"`), critics stacked [C]; state f32[B, S],
    actions f32[B, N, 2], alive bool[B, N]."""
    if own is None:
        args = (state, actions, alive, None)
    else:
        n = alive.shape[-1]
        args = (expand(state, n), expand(actions, n), expand(alive, n), own)
    return jax.vmap(q, in_axes=(0, None, None, None, None))(critics, *args)


def targets(q, critics_target, own_next, next_actions, batch: TeamBatch, gamma: float):
    """y, the minimum over the target critics: y = R + γ (1 − terminated) Q̄(s′, a′) f32[B] of
    the team reward (own_next None), or y_i = r_i + γ (1 − terminated) alive′_i Q̄(s′, a′, o′_i,
    i) f32[B, N] of each agent's own (own_next: `own` of o′); next_actions f32[B, N, 2]."""
    values = critic_values(
        q, critics_target, batch.next_state, own_next, next_actions, batch.next_alive
    )
    q_next = jnp.min(values, axis=0)
    if own_next is None:
        y = batch.reward + gamma * (1.0 - batch.terminated) * q_next
    else:  # an agent caught in the step has no future reward
        keep = (1.0 - batch.terminated)[:, None] * batch.next_alive
        y = batch.agent_reward + gamma * keep * q_next
    return jax.lax.stop_gradient(y)


def critic_loss(q, critics, own, batch: TeamBatch, y: chex.Array):
    """(loss, the first critic's values): Σ_c of the importance-weighted squared TD errors
    on the buffer's actions, averaged over transitions (team) or over alive agents (agent)."""
    pred = critic_values(q, critics, batch.state, own, batch.actions, batch.alive)
    if own is None:
        weights, count = batch.weights, y.shape[0]
    else:
        alive = batch.alive.astype(jnp.float32)
        weights, count = batch.weights[:, None] * alive, jnp.maximum(jnp.sum(alive), 1.0)
    return jnp.sum(weights * jnp.sum((pred - y) ** 2, 0)) / count, pred[0]


def actor_objective(q, critic, own, batch: TeamBatch, actions: chex.Array) -> chex.Array:
    """f32[]: the mean over alive agents i of Q(s, a_1..a_i..a_N(, o_i, i)) with a_i from
    `actions` f32[B, N, 2] (the actor's) and the teammates' from the buffer, so that agent i's
    term sends gradient through its own action alone."""
    n = batch.alive.shape[-1]
    joints = common.own_action_joints(actions, batch.actions)  # [B, i, j, d]
    value = q(critic, expand(batch.state, n), joints, expand(batch.alive, n), own)  # [B, i]
    return common.masked_mean(value, batch.alive)


def make_maddpg(config: MADDPGConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """MADDPG for camps of `team_size` agents with observations f32[obs_dim] and flattened
    team-centric global states f32[state_dim]."""
    n = team_size
    per_agent = config.reward == "agent"
    features, obs_width = networks.obs_features(obs_dim, config.egocentric)
    own_width = obs_width + n if per_agent else 0

    def make_critic(key: chex.PRNGKey) -> networks.MLP:
        sizes = [state_dim + own_width + n * ACTION_DIM, *config.critic_hidden, 1]
        return networks.MLP(sizes, rngs=networks.Rngs(key))

    parts = common.parts(config, obs_dim, make_critic)

    def q(params, state, actions, alive, own):
        joint = jnp.where(alive[..., None], actions, 0.0).reshape(actions.shape[:-2] + (-1,))
        inputs = [state, joint] + ([own] if per_agent else [])
        return parts.merge(params)(jnp.concatenate(inputs, -1))[..., 0]

    def own(obs):
        """f32[B, N, obs_width + N] with `reward="agent"`: each agent's (features of its)
        observation and one-hot index; None with "team"."""
        if not per_agent:
            return None
        ids = jnp.broadcast_to(jnp.eye(n, dtype=obs.dtype), obs.shape[:-1] + (n,))
        return jnp.concatenate([features(obs), ids], -1)

    def update(state: common.ActorCriticState, batch: TeamBatch, key: chex.PRNGKey):
        a_next = parts.actor.policy(state.actor_target, batch.next_obs, None)
        a_next = common.smooth_targets(a_next, key, config.target_noise)
        y = targets(q, state.critic_target, own(batch.next_obs), a_next, batch, config.gamma)
        mine = own(batch.obs)
        state, step = common.update(
            parts,
            config,
            state,
            batch.obs,
            lambda critics: critic_loss(q, critics, mine, batch, y),
            lambda critic, actions, _: actor_objective(q, critic, mine, batch, actions),
        )
        td = step.critic_aux - y
        if per_agent:  # a team transition's priority: its alive agents' mean TD error
            target_mean = common.masked_mean(y, batch.alive)
            priorities = common.per_transition(td, batch.alive)
        else:
            target_mean, priorities = jnp.mean(y), jnp.abs(td)
        return state, common.metrics(config, step, target_mean), priorities

    return common.algorithm(parts, update)
