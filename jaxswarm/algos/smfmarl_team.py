"""SMFMARL's team view (`SMFMARLConfig.critic_view = "team"`, docs/model.md §2.3): one value
v_φ(s, τ, m, c) of the team-centric state and the episode clock τ for every coalition.

Critic ("coalition TD", `critic_loss="coalition_td"`): the value of every distinct sampled
coalition (the N_alive + 1 prefixes of each of the K random orders, so each coalition counts
once), computed from the buffer's actions, regresses onto one team target

    y = R + γ (1 − terminated) v_φ̄(s′, τ′, ā′, N′_alive / N),

ā′ the mean target-actor item of the alive agents. "sum_td" (the SQDDPG form) regresses the
sum of the agents' Shapley credits (eq. 14) onto R + γ (1 − terminated) Σ_i Q̄^sh_i(s′, a′).

Actor: maximise the mean over alive i and samples k of
v_φ(s, (S_{k,i} + φ(o_i, μ_θ(o_i))) / (n_{k,i} + 1), (n_{k,i} + 1) / N), S_{k,i} the sum of the
teammates' current-policy items over C_{k,i}, held fixed; plus a small L2 on the pre-tanh
outputs. A coalition averages learned features φ(o_j, a_j) of its members' observations and
actions (with φ(o, a) = a it is eq. 13; with raw actions the critic cannot tell which agent
did what, docs/design.md).

K = 0 is plain mean-field actor-critic: the one coalition of agent i is every other alive
agent. The critic is `networks.MeanFieldCritic`: `encode(s, τ)` once per state, `items(o, a)`
once per agent, `head(z, m, c)` once per coalition. The losses below take its module; `merge`
makes it from a critic's params.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from jaxswarm.algos import common, networks, shapley
from jaxswarm.algos.base import Algorithm, TeamBatch
from jaxswarm.algos.common import ACTION_DIM, team_mean


def credits(critic, z, masks, items, alive) -> chex.Array:
    """Q^sh f32[B, N] (eq. 14) for encoded states z f32[B, H], masks bool[B, K, N, N] and the
    agents' items f32[B, N, d]."""

    def one(z_b, masks_b, items_b, alive_b):
        value = lambda mean, frac: critic.head(z_b, mean, frac)
        return shapley.shapley_mean_field_q(value, items_b, alive_b, masks_b)

    return jax.vmap(one)(z, masks, items, alive)


def coalition_values(critic, z, masks, items, alive, k: int):
    """(v f32[B, P], valid f32[B, P]) of every distinct sampled coalition, each once: the
    coalitions C_{k,i} of the alive agents (in each order, its prefixes of sizes 0 to
    N_alive − 1) and the grand coalition once per order (weight K); with K = 0 the grand
    coalition alone.

    The last entry of v is v(s, ā_all, N_alive / N), from which priorities are taken.
    """
    n = alive.shape[-1]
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


def targets(
    merge, critics_target, next_actions, masks_next, batch: TeamBatch, gamma: float
) -> chex.Array:
    """y f32[B], the minimum over the target critics (params stacked [C]) of
    R + γ (1 − terminated) v̄(s′, ā′, N′_alive / N) (masks_next None), or with masks_next
    bool[B, K, N, N] (`sum_td`) of R + γ (1 − terminated) Σ_i Q̄^sh_i(s′, a′); next_actions
    f32[B, N, 2] the target actor's actions at o′."""
    n = batch.alive.shape[-1]
    bootstrap = gamma * (1.0 - batch.terminated)

    def target(params) -> chex.Array:
        critic = merge(params)
        items = critic.items(batch.next_obs, next_actions)
        z_next = critic.encode(networks.with_clock(batch.next_state, batch.next_clock))
        if masks_next is None:
            mean_next, count_next = team_mean(items, batch.next_alive)
            v_next = critic.head(z_next, mean_next, count_next / n)
        else:
            v_next = jnp.sum(credits(critic, z_next, masks_next, items, batch.next_alive), -1)
        return batch.reward + bootstrap * v_next

    return jax.lax.stop_gradient(jnp.min(jax.vmap(target)(critics_target), axis=0))


def critic_loss(merge, critics, batch: TeamBatch, y, masks, k: int, sum_td: bool):
    """(loss, (z f32[B, H], v_all f32[B])) of the critics (params stacked [C]): Σ_c of the
    importance-weighted mean over transitions of the coalition TD error (every distinct
    sampled coalition's value against y, `coalition_values`), or with `sum_td` of
    (Σ_i Q^sh_i − y)²; z and v_all = v(s, ā_all, N_alive / N) are the first critic's."""
    n = batch.alive.shape[-1]

    def one(params):
        critic = merge(params)
        z = critic.encode(networks.with_clock(batch.state, batch.clock))  # [B, H], once
        items = critic.items(batch.obs, batch.actions)  # [B, N, item_dim]
        if sum_td:
            pred = jnp.sum(credits(critic, z, masks, items, batch.alive), -1)
            per_transition = (pred - y) ** 2
            mean_all, count_all = team_mean(items, batch.alive)
            v_all = critic.head(z, mean_all, count_all / n)
        else:
            v, valid = coalition_values(critic, z, masks, items, batch.alive, k)
            per_transition = jnp.sum(valid * (v - y[:, None]) ** 2, -1) / jnp.sum(valid, -1)
            v_all = v[:, -1]
        return jnp.mean(batch.weights * per_transition), (z, v_all)

    losses, aux = jax.vmap(one)(critics)
    return jnp.sum(losses), jax.tree.map(lambda x: x[0], aux)


def actor_objective(critic, z, batch: TeamBatch, masks, actions) -> chex.Array:
    """f32[]: the mean over alive agents i and samples k of v(s, m⁺, c⁺) at agent i joining
    C_{k,i} with its action from `actions` f32[B, N, 2] (the actor's) and the members' items
    held fixed (`coalition_actor_values`); z f32[B, H] the encoded states, held fixed."""
    items = critic.items(batch.obs, actions)

    def one(z_b, masks_b, items_b):
        value = lambda mean, frac: critic.head(z_b, mean, frac)
        return coalition_actor_values(value, masks_b, items_b)

    v = jax.vmap(one)(z, masks, items)  # [B, K, N]
    return common.masked_mean(v, jnp.broadcast_to(batch.alive[:, None, :], v.shape))


def make_smfmarl_team(config, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """SMFMARL's team view for camps of `team_size` agents with observations f32[obs_dim] and
    team-centric global states f32[state_dim] (`config` an `SMFMARLConfig`)."""
    n, k = team_size, config.num_coalitions
    sum_td = config.critic_loss == "sum_td" and k > 0

    def make_critic(key: chex.PRNGKey) -> networks.MeanFieldCritic:
        return networks.MeanFieldCritic(
            state_dim + 1,  # the state and the episode clock
            config.critic_hidden,
            config.head_width,
            ACTION_DIM,
            rngs=networks.Rngs(key),
            obs_dim=obs_dim,
            embed_dim=config.embed_dim,
            egocentric=config.egocentric,
        )

    parts = common.parts(config, obs_dim, make_critic)

    def update(state: common.ActorCriticState, batch: TeamBatch, key: chex.PRNGKey, progress):
        del progress
        key_now, key_next, key_smooth = jax.random.split(key, 3)
        masks = shapley.sample_masks(key_now, batch.alive, k)
        a_next = parts.actor.policy(state.actor_target, batch.next_obs, None)
        a_next = common.smooth_targets(a_next, key_smooth, config.target_noise)
        masks_next = shapley.sample_masks(key_next, batch.next_alive, k) if sum_td else None
        y = targets(parts.merge, state.critic_target, a_next, masks_next, batch, config.gamma)

        def objective(first, actions, aux):
            z = jax.lax.stop_gradient(aux[0])
            return actor_objective(parts.merge(first), z, batch, masks, actions)

        state, step = common.update(
            parts,
            config,
            state,
            batch.obs,
            lambda critics: critic_loss(parts.merge, critics, batch, y, masks, k, sum_td),
            objective,
        )
        priorities = jnp.abs(y - step.critic_aux[1])
        return state, common.metrics(config, step, jnp.mean(y)), priorities

    def coalition_value(state: common.ActorCriticState, obs, global_state, clock, actions):
        """v(member_mask) = v_φ(s, τ, mean of the members' items, |C| / N), the first critic."""
        critic = parts.merge(jax.tree.map(lambda x: x[0], state.critic))
        z = critic.encode(networks.with_clock(global_state, clock))
        items = critic.items(obs, actions)

        def value(member: chex.Array) -> chex.Array:
            mean, count = team_mean(items, member)
            return critic.head(z, mean, count / n)

        return value

    return common.algorithm(parts, update, coalition_value)
