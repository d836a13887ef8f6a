"""SMFMARL: a deterministic actor with a Shapley mean-field critic (SPEC §2.2-2.3).

Two views of a coalition's value, `SMFMARLConfig.critic_view`:

- "agent" (the default): the sum of its members' own values, each learnt from the member's own
  reward (`jaxswarm.algos.smfmarl_agent`).
- "team" (SPEC §2.3, this module): one value v_φ(s, m, c) of the team-centric state. Critic
  ("coalition TD"): the value of every distinct sampled coalition (the N_alive + 1 prefixes of
  each of the K random orders, so each coalition counts once), computed from the buffer's
  actions, regresses onto one team target
      y = R + γ (1 − terminated) v_φ̄(s′, ā′, N′_alive / N),
  ā′ the mean target-actor item of the alive agents. "sum_td" (the SQDDPG form) regresses the
  sum of the agents' Shapley credits (eq. 14) onto R + γ (1 − terminated) Σ_i Q̄^sh_i(s′, a′).
  Actor: maximise the mean over alive i and samples k of
  v_φ(s, (S_{k,i} + φ(o_i, μ_θ(o_i))) / (n_{k,i} + 1), (n_{k,i} + 1) / N), S_{k,i} the sum of
  the teammates' current-policy items over C_{k,i}, held fixed; plus a small L2 on the pre-tanh
  outputs. A coalition averages learned features φ(o_j, a_j) of its members' observations and
  actions (with φ(o, a) = a it is eq. 13; with raw actions the critic cannot tell which agent
  did what, docs/design.md).

K = 0 is plain mean-field actor-critic: the one coalition of agent i is every other alive agent.
`Algorithm.coalition_value` gives the learnt v(C) of any coalition, for the credit view
(`jaxswarm.credit`).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import chex
import jax
import jax.numpy as jnp

from jaxswarm import networks, shapley
from jaxswarm.algos import common
from jaxswarm.algos.base import Algorithm, TeamBatch, check_config
from jaxswarm.algos.common import ACTION_DIM, team_mean
from jaxswarm.algos.smfmarl_agent import make_smfmarl_agent


@dataclasses.dataclass(frozen=True)
class SMFMARLConfig(common.ActorCriticConfig):
    """SMFMARL: the actor-critic hyper-parameters every deterministic actor here shares, then
    its own.

    Attributes:
        num_coalitions: K, coalition samples per transition and update (0: plain mean field,
            each agent's one coalition is every other alive agent, in either view).
        critic_view: "agent" (default): a coalition's value is the sum of its members' own
            values q(o_j, a_j, m_C, c_C), each learnt from the member's own reward
            (`jaxswarm.algos.smfmarl_agent`). "team": one coalition value v(s, m, c) of the
            team state, learnt from the team reward (SPEC §2.3).
        head_width: width of the critic's hidden layer on the coalition's mean field.
        member_weight: agent view: the weight of agent i's effect on the coalition's members
            in its actor objective (1: the Shapley marginal, 0: its own value only).
        critic_members: agent view: which members of each sampled coalition C_{k,i} ∪ {i}
            the critic regresses onto their own returns: "joining" (default: agent i only,
            K·N pairs an update, the values the actor reads) or "all" (every member, K·N²).
        critic_loss: team view: "coalition_td" (default) or "sum_td" (the SQDDPG form).
        embed_dim: team view: width of the learned member features φ(o_j, a_j) a coalition
            averages.
    """

    num_coalitions: int = 2
    critic_view: Literal["team", "agent"] = "agent"
    head_width: int = 32
    member_weight: float = 0.0
    critic_members: Literal["joining", "all"] = "joining"
    critic_loss: Literal["coalition_td", "sum_td"] = "coalition_td"
    embed_dim: int = 16

    def __post_init__(self):
        checks = [
            (self.num_coalitions >= 0, "num_coalitions must be >= 0"),
            (self.critic_view in ("team", "agent"), "critic_view must be team or agent"),
            (self.head_width >= 1, "head_width must be >= 1"),
            (self.member_weight >= 0, "member_weight must be >= 0"),
            (self.critic_members in ("joining", "all"), "critic_members must be joining or all"),
            (
                self.critic_loss in ("coalition_td", "sum_td"),
                "critic_loss must be coalition_td or sum_td",
            ),
            (self.embed_dim >= 1, "embed_dim must be >= 1"),
            *self.shared_checks(),
        ]
        check_config(self, "smfmarl", checks)

    def build(self, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
        return make_smfmarl(self, obs_dim, state_dim, team_size)


def coalition_actor_values(value_fn, masks: chex.Array, actions: chex.Array) -> chex.Array:
    """f32[K, N]: v at agent i joining C_{k,i}, with the coalition's actions held fixed.

    value_fn(mean f32[K, N, d], frac f32[K, N]) -> f32[K, N]. Agent i's value depends on
    actions[i] only: the teammates' sum is taken through `stop_gradient`.
    """
    n = actions.shape[0]
    weights = masks.astype(actions.dtype)
    others = jax.lax.stop_gradient(jnp.einsum("kij,jd->kid", weights, actions))
    count = jnp.sum(weights, axis=-1) + 1.0
    return value_fn((others + actions[None]) / count[..., None], count / n)


def make_smfmarl(config: SMFMARLConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """SMFMARL for camps of `team_size` agents with observations f32[obs_dim] and team-centric
    global states f32[state_dim]."""
    if config.critic_view == "agent":
        return make_smfmarl_agent(config, obs_dim, state_dim, team_size)
    n = team_size
    k = config.num_coalitions
    nc = config.num_critics

    actor = common.deterministic_actor(config, obs_dim)

    def make_critic(key: chex.PRNGKey) -> networks.MeanFieldCritic:
        return networks.MeanFieldCritic(
            state_dim,
            config.critic_hidden,
            config.head_width,
            ACTION_DIM,
            rngs=networks.Rngs(key),
            obs_dim=obs_dim,
            embed_dim=config.embed_dim,
            egocentric=config.egocentric,
        )

    critic_def, _ = networks.split(make_critic(jax.random.key(0)))
    actor_tx, critic_tx = common.optimisers(config)

    def coalitions(key: chex.PRNGKey, alive: chex.Array) -> chex.Array:
        """Fresh coalitions per transition, masks bool[B, K, N, N]; with K = 0 the single
        coalition of each agent is every other alive agent."""
        if k == 0:
            return jax.vmap(shapley.grand_coalition_masks)(alive)
        keys = jax.random.split(key, alive.shape[0])
        return jax.vmap(shapley.coalition_masks, in_axes=(0, 0, None))(keys, alive, k)

    def init(key: chex.PRNGKey) -> common.ActorCriticState:
        key_actor, key_critic = jax.random.split(key)
        critics = [networks.split(make_critic(k))[1] for k in jax.random.split(key_critic, nc)]
        return common.init_state(actor.init(key_actor), critics, actor_tx, critic_tx)

    def credits(critic, z, masks, items, alive):
        """Q^sh f32[B, N] (eq. 14) for encoded states z f32[B, H]."""

        def one(z_b, masks_b, items_b, alive_b):
            value = lambda mean, frac: critic.head(z_b, mean, frac)
            return shapley.shapley_mean_field_q(value, items_b, alive_b, masks_b)

        return jax.vmap(one)(z, masks, items, alive)

    def coalition_values(critic, z, masks, items, alive):
        """(v f32[B, P], valid f32[B, P]) of every distinct sampled coalition, each once: the
        coalitions C_{k,i} of the alive agents (in each order, its prefixes of sizes 0 to
        N_alive − 1) and the grand coalition once per order; with K = 0 the grand coalition.

        The last entry of v is v(s, ā_all, N_alive / N), from which priorities are taken.
        """
        mean_all, count_all = team_mean(items, alive)
        v_all = critic.head(z, mean_all, count_all / n)  # [B]
        if k == 0:
            return v_all[:, None], jnp.ones_like(v_all)[:, None]
        means, count = jax.vmap(shapley.coalition_means, in_axes=(0, 0, None))(
            masks, items, False
        )  # [B, K, N, d], [B, K, N]
        v = critic.head(z[:, None, None, :], means, count / n)  # [B, K, N]
        batch = v.shape[0]
        valid = jnp.broadcast_to(alive[:, None, :], v.shape).astype(v.dtype).reshape(batch, -1)
        grand_weight = jnp.full((batch, 1), float(k))  # one grand coalition per order
        v = jnp.concatenate([v.reshape(batch, -1), v_all[:, None]], axis=-1)
        return v, jnp.concatenate([valid, grand_weight], axis=-1)

    def update(state: common.ActorCriticState, batch: TeamBatch, key: chex.PRNGKey):
        key_now, key_next, key_smooth = jax.random.split(key, 3)
        masks = coalitions(key_now, batch.alive)
        alive_f = batch.alive.astype(jnp.float32)

        # TARGET
        a_next_raw = actor.policy(state.actor_target, batch.next_obs, None)
        a_next_raw = common.smooth_targets(a_next_raw, key_smooth, config.target_noise)
        bootstrap = config.gamma * (1.0 - batch.terminated)

        def targets(params) -> chex.Array:
            """The team target y f32[B] of one target critic."""
            critic_t = networks.merge(critic_def, params)
            a_next = critic_t.items(batch.next_obs, a_next_raw)
            z_next = critic_t.encode(batch.next_state)  # once, for every value below
            if config.critic_loss == "sum_td" and k > 0:
                masks_next = coalitions(key_next, batch.next_alive)
                credit = credits(critic_t, z_next, masks_next, a_next, batch.next_alive)
                v_next = jnp.sum(credit, -1)
            else:
                mean_next, count_next = team_mean(a_next, batch.next_alive)
                v_next = critic_t.head(z_next, mean_next, count_next / n)
            return batch.reward + bootstrap * v_next

        y = jax.lax.stop_gradient(jnp.min(jax.vmap(targets)(state.critic_target), axis=0))

        # CRITIC
        def critic_loss(params):
            critic = networks.merge(critic_def, params)
            z = critic.encode(batch.state)  # [B, H]
            items = critic.items(batch.obs, batch.actions)  # [B, N, item_dim]
            if config.critic_loss == "sum_td" and k > 0:
                pred = jnp.sum(credits(critic, z, masks, items, batch.alive), -1)
                per_transition = (pred - y) ** 2
                mean_all, count_all = team_mean(items, batch.alive)
                v_all = critic.head(z, mean_all, count_all / n)
            else:
                v, valid = coalition_values(critic, z, masks, items, batch.alive)
                per_transition = jnp.sum(valid * (v - y[:, None]) ** 2, -1) / jnp.sum(valid, -1)
                v_all = v[:, -1]
            loss = jnp.mean(batch.weights * per_transition)
            return loss, (z, v_all)

        def critics_loss(params):
            losses, aux = jax.vmap(critic_loss)(params)
            return jnp.sum(losses), jax.tree.map(lambda x: x[0], aux)

        (loss_c, (z, v_all)), grads = jax.value_and_grad(critics_loss, has_aux=True)(state.critic)
        critic_params, critic_opt = common.apply(critic_tx, grads, state.critic_opt, state.critic)

        # ACTOR (against the critic before this step's update, as in DDPG)
        critic = networks.merge(critic_def, jax.tree.map(lambda x: x[0], state.critic))
        z = jax.lax.stop_gradient(z)

        def objective_of(actions):
            a = critic.items(batch.obs, actions)

            def one(z_b, masks_b, a_b):
                value = lambda mean, frac: critic.head(z_b, mean, frac)
                return coalition_actor_values(value, masks_b, a_b)

            v = jax.vmap(one)(z, masks, a)  # [B, K, N]
            valid = jnp.broadcast_to(alive_f[:, None, :], v.shape)
            return jnp.sum(valid * v) / jnp.maximum(jnp.sum(valid), 1.0)

        actor_params, actor_opt, loss_a, objective = common.actor_step(
            actor, actor_tx, config, state, batch.obs, objective_of
        )
        new_state = common.advance(
            state, actor_params, critic_params, actor_opt, critic_opt, config.tau
        )
        metrics = {
            "critic_loss": loss_c / nc,
            "actor_loss": loss_a,
            "q_mean": objective,
            "target_mean": jnp.mean(y),
        }
        priorities = jnp.abs(y - v_all)
        return new_state, metrics, priorities

    def coalition_value(state: common.ActorCriticState, obs, global_state, actions):
        """v(member_mask) = v_φ(s, mean of the members' items, |C| / N), the first critic."""
        critic = networks.merge(critic_def, jax.tree.map(lambda x: x[0], state.critic))
        z = critic.encode(global_state)
        items = critic.items(obs, actions)

        def value(member: chex.Array) -> chex.Array:
            mean, count = team_mean(items, member)
            return critic.head(z, mean, count / n)

        return value

    return Algorithm(
        init,
        actor.act,
        update,
        actor.policy,
        lambda state: state.actor,
        coalition_value=coalition_value,
    )
