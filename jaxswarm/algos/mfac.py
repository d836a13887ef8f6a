"""MFAC: mean-field actor-critic (Yang et al. 2018), the continuous-action form (SPEC §2.5).

Each agent i has its own value Q_φ(o_i, a_i, ā_{-i}), ā_{-i} the mean action of its alive
teammates, learnt from its own reward (one network shared by every agent of both camps):

    y_i = r_i + γ (1 − terminated) alive′_i Q_φ̄(o′_i, μ_θ̄(o′_i), ā′_{-i}),

ā′_{-i} the mean target-actor action of the teammates alive after the step; a UAV removed in
the step has no future. The deterministic actor maximises Q_φ(o_i, μ_θ(o_i), ā_{-i}) with the
teammates' buffer actions in ā_{-i}, plus a small L2 on the pre-tanh outputs.

Unlike SMFMARL it assigns credit by giving each agent only its own reward: no team critic, no
coalitions. It is the "mean field" half of the method, and the baseline that shows whether a
learning problem lies in the trainer or in the team credit signal.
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


def make_mfac(config: MFACConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """MFAC for camps of `team_size` agents with observations f32[obs_dim] (the global state
    is not used: every value is an agent's own)."""
    del state_dim, team_size
    nc = config.num_critics

    actor = common.deterministic_actor(config, obs_dim)
    features = networks.body_frame if config.egocentric else (lambda obs: obs)
    width = networks.body_frame_dim(obs_dim) if config.egocentric else obs_dim

    def make_critic(key: chex.PRNGKey) -> networks.MLP:
        sizes = [width + 2 * ACTION_DIM, *config.critic_hidden, 1]
        return networks.MLP(sizes, rngs=networks.Rngs(key))

    critic_def, _ = networks.split(make_critic(jax.random.key(0)))
    actor_tx, critic_tx = common.optimisers(config)

    def q(params, obs, actions, mean_others):
        x = jnp.concatenate([features(obs), actions, mean_others], axis=-1)
        return networks.merge(critic_def, params)(x)[..., 0]

    def init(key: chex.PRNGKey) -> common.ActorCriticState:
        key_actor, key_critic = jax.random.split(key)
        critics = [networks.split(make_critic(k))[1] for k in jax.random.split(key_critic, nc)]
        return common.init_state(actor.init(key_actor), critics, actor_tx, critic_tx)

    def update(state: common.ActorCriticState, batch: TeamBatch, key: chex.PRNGKey):
        alive = batch.alive.astype(jnp.float32)  # [B, N]
        weights = batch.weights[:, None] * alive

        a_next = actor.policy(state.actor_target, batch.next_obs, None)
        a_next = common.smooth_targets(a_next, key, config.target_noise)
        mean_next = others_mean(a_next, batch.next_alive)
        q_next = jax.vmap(q, in_axes=(0, None, None, None))(
            state.critic_target, batch.next_obs, a_next, mean_next
        )
        q_next = jnp.min(q_next, axis=0)
        keep = (1.0 - batch.terminated)[:, None] * batch.next_alive
        y = jax.lax.stop_gradient(batch.agent_reward + config.gamma * keep * q_next)
        mean_now = others_mean(batch.actions, batch.alive)

        def critic_loss(params):
            pred = jax.vmap(q, in_axes=(0, None, None, None))(
                params, batch.obs, batch.actions, mean_now
            )
            loss = jnp.sum(weights * (pred - y) ** 2) / jnp.maximum(jnp.sum(alive), 1.0)
            return loss, pred[0]

        (loss_c, pred), grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critic)
        critic, critic_opt = common.apply(critic_tx, grads, state.critic_opt, state.critic)

        first = jax.tree.map(lambda x: x[0], state.critic)

        def objective_of(actions):
            value = q(first, batch.obs, actions, mean_now)
            return jnp.sum(alive * value) / jnp.maximum(jnp.sum(alive), 1.0)

        actor_params, actor_opt, loss_a, objective = common.actor_step(
            actor, actor_tx, config, state, batch.obs, objective_of
        )

        new_state = common.advance(state, actor_params, critic, actor_opt, critic_opt, config.tau)
        metrics = {
            "critic_loss": loss_c / nc,
            "actor_loss": loss_a,
            "q_mean": objective,
            "target_mean": jnp.sum(alive * y) / jnp.maximum(jnp.sum(alive), 1.0),
        }
        td = jnp.abs(pred - y) * alive
        priorities = jnp.sum(td, -1) / jnp.maximum(jnp.sum(alive, -1), 1.0)
        return new_state, metrics, priorities

    return Algorithm(init, actor.act, update, actor.policy, lambda state: state.actor)
