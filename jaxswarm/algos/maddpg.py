"""MADDPG (Lowe et al. 2017): deterministic actors and a centralised critic per agent on the
teammates' observations and actions (docs/model.md §2.5).

Reference: Lowe et al. 2017, "Multi-Agent Actor-Critic for Mixed Cooperative-Competitive
Environments"; code openai/maddpg (maddpg/trainer/maddpg.py). Agent i's critic reads every
agent's observation and action and learns agent i's own reward. Here one critic, shared by
the agents of both camps, reads agent i's own observation and action in a fixed first slot,
then its teammates' in index order, and the episode clock τ:

    Q_φ(o_i, a_i, o_{-i}, a_{-i}, τ),   o_{-i}, a_{-i} the N − 1 teammates' (zeros if not alive),

    y_i = r_i + γ (1 − terminated) alive′_i Q_φ̄(o′_i, μ_θ̄(o′_i), o′_{-i}, μ_θ̄(o′_{-i}), τ′),

a UAV removed in the step having no future. The actor (shared by the agents) ascends, for
each alive agent i, Q_φ(o_i, μ_θ(o_i), o_{-i}, a_{-i}, τ) with the teammates' buffer actions,
as the reference's actor update does, so agent i's term sends gradient through a_i alone.

Departures, all deliberate: one critic and one actor shared by the agents (the reference has a
network per agent; the own-first slot tells the shared critic whose value it is, in place of a
network of its own); the critic reads the teammates, not the opponents (the camp's agents are its
learners); the episode clock is an input (with `clock` on; off by default it reads 0); a
deterministic actor with Gaussian exploration noise and the observation's body-frame features
(`egocentric`), as every deterministic actor here (the reference samples a Gaussian of learnt std
for continuous actions); the shared trainer's update schedule (replay batches of 64, 16 updates per
512 env steps where the reference updates a batch of 1024 every 100 steps) and a global-norm clip of
the gradient (10, as every actor-critic here) where the reference clips each variable's norm at 0.5;
Adam at the actor-critics' 1e-4 (actor) and 5e-4 (critic) where the reference's is 1e-2 for both
(set for MPE's small inputs: on the one-step credit task of the learning tests,
tests/algos/credit.py, on 15v15 states it learnt nothing in 2,000 updates, greedy error 1.357 →
1.353, where 1e-4 / 5e-4 brought it to 0.347). The reference's other settings are the defaults: τ
0.01, γ 0.95, 64-64 layers, one critic without target smoothing, the actor's 1e-3 L2 on its pre-tanh
outputs. With `reward="team"` every agent's critic values the camp's reward instead of its own.

The losses are module-level functions of the critic `q(params, own f32[..., obs_width + 2],
others f32[..., (N − 1)·(obs_width + 2)], clock f32[...]) -> f32[...]`.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.algos import common, networks
from jaxswarm.algos.base import Algorithm, TeamBatch, check_config
from jaxswarm.algos.common import ACTION_DIM


@dataclasses.dataclass(frozen=True)
class MADDPGConfig(common.ActorCriticConfig):
    """MADDPG: the actor-critic hyper-parameters every deterministic actor here shares, where
    openai/maddpg's differ at its values (but the learning rates and the clip), then its own.

    Attributes:
        reward: what agent i's critic values: "agent", its own reward (the reference), or
            "team", the camp's.
    """

    tau: float = 0.01
    critic_hidden: tuple[int, ...] = (64, 64)
    num_critics: int = 1
    target_noise: float = 0.0
    reward: Literal["agent", "team"] = "agent"

    def __post_init__(self):
        check_config(self, "maddpg", self.shared_checks())

    def build(self, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
        return make_maddpg(self, obs_dim, state_dim, team_size)


def critic_inputs(features, obs, actions, alive) -> tuple[chex.Array, chex.Array]:
    """(own f32[B, N, w + 2], others f32[B, N, (N − 1)(w + 2)]): agent i's (observation
    features, action) and its teammates' in index order, the actions of UAVs not alive
    zeroed; obs f32[B, N, obs_dim], actions f32[B, N, 2], alive bool[B, N]."""
    n = alive.shape[-1]
    pairs = jnp.concatenate([features(obs), jnp.where(alive[..., None], actions, 0.0)], -1)
    others = np.array([[j for j in range(n) if j != i] for i in range(n)], np.int32)
    rest = pairs[:, others].reshape(pairs.shape[:2] + (-1,))  # [B, i, (N - 1)(w + 2)]
    return pairs, rest


def targets(q, features, critics_target, next_actions, batch: TeamBatch, gamma, team: bool):
    """y f32[B, N], the minimum over the target critics (stacked [C]): y_i = r_i (or R with
    `team`) + γ (1 − terminated) alive′_i Q̄(o′_i, a′_i, o′_{-i}, a′_{-i}, τ′); next_actions
    f32[B, N, 2] the target actor's at o′."""
    own, rest = critic_inputs(features, batch.next_obs, next_actions, batch.next_alive)
    q_next = jax.vmap(q, in_axes=(0, None, None, None))(
        critics_target, own, rest, batch.next_clock[:, None]
    )
    keep = (1.0 - batch.terminated)[:, None] * batch.next_alive
    reward = batch.reward[:, None] if team else batch.agent_reward
    return jax.lax.stop_gradient(reward + gamma * keep * jnp.min(q_next, axis=0))


def critic_loss(q, features, critics, batch: TeamBatch, y: chex.Array):
    """(loss, the first critic's Q f32[B, N]): Σ_c Σ_{b,i} w_b alive_i (Q_c − y_i)² / N_alive
    on the buffer's actions."""
    own, rest = critic_inputs(features, batch.obs, batch.actions, batch.alive)
    pred = jax.vmap(q, in_axes=(0, None, None, None))(critics, own, rest, batch.clock[:, None])
    alive = batch.alive.astype(jnp.float32)
    weights = batch.weights[:, None] * alive
    loss = jnp.sum(weights * jnp.sum((pred - y) ** 2, 0)) / jnp.maximum(jnp.sum(alive), 1.0)
    return loss, pred[0]


def actor_objective(q, features, critic, batch: TeamBatch, actions: chex.Array) -> chex.Array:
    """f32[]: the mean over alive agents i of Q(o_i, a_i, o_{-i}, a_{-i}, τ) with a_i from
    `actions` f32[B, N, 2] (the actor's) and the teammates' from the buffer."""
    own, rest = critic_inputs(features, batch.obs, batch.actions, batch.alive)
    mine, _ = critic_inputs(features, batch.obs, actions, batch.alive)
    value = q(critic, mine, rest, batch.clock[:, None])  # [B, i]
    return common.masked_mean(value, batch.alive)


def make_maddpg(config: MADDPGConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """MADDPG for camps of `team_size` agents with observations f32[obs_dim] (the global state
    is not read: agent i's critic reads its camp's observations)."""
    del state_dim
    n = team_size
    features, obs_width = networks.obs_features(obs_dim, config.egocentric)

    def make_critic(key: chex.PRNGKey) -> networks.MLP:
        sizes = [n * (obs_width + ACTION_DIM) + 1, *config.critic_hidden, 1]
        return networks.MLP(sizes, rngs=networks.Rngs(key))

    parts = common.parts(config, obs_dim, make_critic)
    team = config.reward == "team"

    def q(params, own, rest, clock):
        x = networks.with_clock(jnp.concatenate([own, rest], -1), clock)
        return parts.merge(params)(x)[..., 0]

    def update(state: common.ActorCriticState, batch: TeamBatch, key: chex.PRNGKey, progress):
        del progress
        a_next = parts.actor.policy(state.actor_target, batch.next_obs, None)
        a_next = common.smooth_targets(a_next, key, config.target_noise)
        y = targets(q, features, state.critic_target, a_next, batch, config.gamma, team)
        state, step = common.update(
            parts,
            config,
            state,
            batch.obs,
            lambda critics: critic_loss(q, features, critics, batch, y),
            lambda critic, actions, _: actor_objective(q, features, critic, batch, actions),
        )
        metrics = common.metrics(config, step, common.masked_mean(y, batch.alive))
        return state, metrics, common.per_transition(step.critic_aux - y, batch.alive)

    return common.algorithm(parts, update)
