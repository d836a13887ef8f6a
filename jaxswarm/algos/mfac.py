"""MFAC: mean-field actor-critic (Yang et al. 2018), the continuous-action form (docs/model.md
§2.5).

Each agent i has its own value Q_φ(o_i, a_i, ā_{-i}, τ), ā_{-i} the mean action of its alive
teammates and τ the episode clock, learnt from its own reward (one network shared by every
agent of both camps):

    y_i = r_i + γ (1 − terminated) alive′_i Q_φ̄(o′_i, μ_θ̄(o′_i), ā′_{-i}, τ′),

ā′_{-i} the mean target-actor action of the teammates alive after the step; a UAV removed in
the step has no future. The deterministic actor maximises Q_φ(o_i, μ_θ(o_i), ā_{-i}) with the
teammates' buffer actions in ā_{-i}, plus a small L2 on the pre-tanh outputs.

Unlike SMFMARL it assigns credit by giving each agent only its own reward: no team critic, no
coalitions. It is the "mean field" half of the method.

Reference: Yang et al. 2018, "Mean Field Multi-Agent Reinforcement Learning"; code mlii/mfrl
(examples/battle_model/algo/ac.py). Departures, all deliberate: mfrl's MF-AC is on-policy (A2C-like:
a categorical actor on o_i alone, a state value V(o_i, ā) of the team's mean previous-step one-hot
action, one full-batch step an episode, value and entropy weights 0.1 and 0.08); this is its
off-policy continuous-action form, a deterministic actor (DDPG) with an action value Q(o_i, a_i,
ā_{-i}) of the alive teammates' current actions, on the replay buffer and the actor-critic recipe
every deterministic actor here shares (twin critics, target smoothing, Gaussian exploration); the
value reads the episode clock (with `clock` on; off by default it reads 0).

The losses are module-level functions of a value function `q(params, obs f32[..., N, obs_dim],
actions f32[..., N, 2], mean_others f32[..., N, 2], clock f32[...]) -> f32[..., N]`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import chex
import jax
import jax.numpy as jnp

from jaxswarm.algos import common, networks
from jaxswarm.algos.base import Algorithm, TeamBatch, check_config
from jaxswarm.algos.common import ACTION_DIM

QFn = Callable[[chex.ArrayTree, chex.Array, chex.Array, chex.Array, chex.Array], chex.Array]


@dataclasses.dataclass(frozen=True)
class MFACConfig(common.ActorCriticConfig):
    """MFAC: the actor-critic hyper-parameters every deterministic actor here shares (the
    critic reads `body_frame(o)` with `egocentric`)."""

    def __post_init__(self):
        check_config(self, "mfac", self.shared_checks())

    def build(self, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
        return make_mfac(self, obs_dim, state_dim, team_size)


def others_mean(actions: chex.Array, alive: chex.Array) -> chex.Array:
    """ā_{-i} f32[..., N, d]: the mean action of agent i's alive teammates (0 with none)."""
    a = jnp.where(alive[..., None], actions, 0.0)
    total = jnp.sum(a, axis=-2, keepdims=True) - a
    count = jnp.sum(alive, axis=-1)[..., None] - alive.astype(actions.dtype)
    return total / jnp.maximum(count, 1.0)[..., None]


def targets(
    q: QFn, critics_target, next_actions: chex.Array, batch: TeamBatch, gamma: float
) -> chex.Array:
    """y f32[B, N]: y_i = r_i + γ (1 − terminated) alive′_i min_c Q̄_c(o′_i, a′_i, ā′_{-i}, τ′).

    critics_target: the target critics' params, stacked [C]; next_actions f32[B, N, 2]: the
    target actor's actions at o′ (smoothed)."""
    mean_next = others_mean(next_actions, batch.next_alive)
    q_next = jax.vmap(q, in_axes=(0, None, None, None, None))(
        critics_target, batch.next_obs, next_actions, mean_next, batch.next_clock
    )
    keep = (1.0 - batch.terminated)[:, None] * batch.next_alive
    return jax.lax.stop_gradient(batch.agent_reward + gamma * keep * jnp.min(q_next, axis=0))


def critic_loss(q: QFn, critics, batch: TeamBatch, y: chex.Array) -> tuple[chex.Array, chex.Array]:
    """(loss, Q f32[B, N] of the first critic): Σ_c Σ_{b,i} w_b alive_i (Q_c(o_i, a_i, ā_{-i})
    − y_i)² / N_alive, the buffer's actions, w the importance weights f32[B]."""
    alive = batch.alive.astype(jnp.float32)
    weights = batch.weights[:, None] * alive
    mean_now = others_mean(batch.actions, batch.alive)
    args = (batch.obs, batch.actions, mean_now, batch.clock)
    pred = jax.vmap(q, in_axes=(0, None, None, None, None))(critics, *args)
    loss = jnp.sum(weights * (pred - y) ** 2) / jnp.maximum(jnp.sum(alive), 1.0)
    return loss, pred[0]


def actor_objective(q: QFn, critic, batch: TeamBatch, actions: chex.Array) -> chex.Array:
    """f32[]: the mean over alive agents of Q(o_i, a_i, ā_{-i}) with each agent's action from
    `actions` f32[B, N, 2] (the actor's) and ā_{-i} of the buffer's."""
    mean_now = others_mean(batch.actions, batch.alive)
    return common.masked_mean(q(critic, batch.obs, actions, mean_now, batch.clock), batch.alive)


def make_mfac(config: MFACConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """MFAC for camps of `team_size` agents with observations f32[obs_dim] (the global state
    is not used: every value is an agent's own)."""
    del state_dim, team_size
    features, width = networks.obs_features(obs_dim, config.egocentric)

    def make_critic(key: chex.PRNGKey) -> networks.MLP:
        sizes = [width + 2 * ACTION_DIM + 1, *config.critic_hidden, 1]
        return networks.MLP(sizes, rngs=networks.Rngs(key))

    parts = common.parts(config, obs_dim, make_critic)

    def q(params, obs, actions, mean_others, clock):
        x = jnp.concatenate([features(obs), actions, mean_others], axis=-1)
        return parts.merge(params)(networks.with_clock(x, clock))[..., 0]

    def update(state: common.ActorCriticState, batch: TeamBatch, key: chex.PRNGKey, progress):
        del progress
        a_next = parts.actor.policy(state.actor_target, batch.next_obs, None)
        a_next = common.smooth_targets(a_next, key, config.target_noise)
        y = targets(q, state.critic_target, a_next, batch, config.gamma)
        state, step = common.update(
            parts,
            config,
            state,
            batch.obs,
            lambda critics: critic_loss(q, critics, batch, y),
            lambda critic, actions, _: actor_objective(q, critic, batch, actions),
        )
        metrics = common.metrics(config, step, common.masked_mean(y, batch.alive))
        return state, metrics, common.per_transition(step.critic_aux - y, batch.alive)

    return common.algorithm(parts, update)
