"""SMFMARL's agent view (`SMFMARLConfig.critic_view = "agent"`, the default): a coalition's
value is the sum of its members' own values.

The team view (docs/model.md §2.3, `jaxswarm.algos.smfmarl_team`) learns one coalition value
v(s, m, c) per team state from the team reward. Here each member's value comes from its own
observation and action and the coalition's mean field (eq. 13, mean of the members' actions,
and the size fraction c):

    v(C) = Σ_{j ∈ C} q_φ(o_j, a_j, m_C, c_C, τ),

τ the episode clock (the fraction of the episode left: the game pays its outcome at the time
limit, which ends the return), so the Shapley credit of agent i in sample k is its own value
plus its effect on the members already there:

    v(C ∪ i) − v(C) = q(o_i, a_i, m⁺, c⁺) + Σ_{j ∈ C} [q(o_j, a_j, m⁺, c⁺) − q(o_j, a_j, m⁻, c⁻)].

Critic (`critic_members`): with "joining" (the default) the member who joins each sampled
coalition, agent i, regresses q(o_i, a_i, m_{C⁺_{k,i}}, c_{C⁺_{k,i}}) (buffer actions,
C⁺_{k,i} = C_{k,i} ∪ {i}) onto its own return
y_i = r_i + γ (1 − terminated) alive′_i q̄(o′_i, ā′_i, m′, N′_alive/N, τ′), the bootstrap in the
grand coalition of the target actor's actions at s′ (the minimum over target critics with
`num_critics 2`): K·N (coalition, member) pairs an update, the ones the actor queries. With
"all" every member j of every C⁺_{k,i} regresses q(o_j, a_j, m_C, c_C) onto y_j: K·N² pairs.

Actor: maximise the mean over alive i and samples k of v(C_{k,i} ∪ i) with agent i's action
from μ_θ(o_i) and the members' current-policy actions held by `stop_gradient`; v(C_{k,i}) does
not depend on a_i. `member_weight` scales the members' term (1: the Shapley marginal; 0: agent
i's own value only). With K = 0 every agent's one coalition is the grand coalition of the alive
team: mean field alone, no Shapley sampling.

q is `networks.MemberCritic`: w·relu(P(o_j, a_j) + M(m, c)) + b with P computed once per agent
and the linear M once per coalition, so every (coalition, member) pair costs O(head_width). The
coalitions' mean fields come from cumulative sums over each sampled order
(`shapley.coalition_sums`); N x N member masks are built only where pairs are needed ("all", or
`member_weight` > 0). The losses below take the critic's module; `merge` makes it from params.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from jaxswarm.algos import common, networks, shapley
from jaxswarm.algos.base import Algorithm, TeamBatch


def ranks(key: chex.PRNGKey, alive: chex.Array, k: int) -> chex.Array | None:
    """u f32[B, K, N]: K random orders of each transition's alive agents (None if K = 0)."""
    if k == 0:
        return None
    keys = jax.random.split(key, alive.shape[0])
    return jax.vmap(shapley.coalition_ranks, in_axes=(0, 0, None))(keys, alive, k)


def coalition_sums(u, actions: chex.Array, alive: chex.Array) -> tuple[chex.Array, chex.Array]:
    """(sum f32[B, K, N, d], count f32[B, K, N]) of each C_{k,i} (agent i's coalition, without
    i) of the orders u (`ranks`); with u None (K = 0) one sample, every other alive agent."""
    if u is None:
        alive = alive.astype(actions.dtype)
        live = actions * alive[..., None]
        total = jnp.sum(live, -2, keepdims=True) - live
        return total[:, None], (jnp.sum(alive, -1, keepdims=True) - alive)[:, None]
    return jax.vmap(shapley.coalition_sums)(u, actions, alive)


def member_masks(u, alive: chex.Array) -> chex.Array:
    """f32[B, K, N, N]: C_{k,i} ∪ {i} for alive i (a dead i's row is empty)."""
    n = alive.shape[-1]
    if u is None:
        masks = jax.vmap(shapley.grand_coalition_masks)(alive)
    else:
        masks = jax.vmap(shapley.masks_from_ranks)(u, alive)
    eye = jnp.eye(n, dtype=bool)[None, None]
    masks = (masks | eye) & alive[:, None, :, None] & alive[:, None, None, :]
    return masks.astype(jnp.float32)


def grand(critic, obs: chex.Array, actions: chex.Array, alive: chex.Array, clock) -> chex.Array:
    """q_j f32[B, N] in the grand coalition of the alive agents at the clock f32[B]."""
    n = alive.shape[-1]
    mean, count = common.team_mean(actions, alive)
    f = critic.field_term(mean, count / n)  # [B, H]
    return critic.q(critic.members(obs, actions, clock), f[:, None, :])


def targets(merge, critics_target, next_actions, batch: TeamBatch, gamma: float) -> chex.Array:
    """y f32[B, N]: y_i = r_i + γ (1 − terminated) alive′_i min_c q̄_c(o′_i, a′_i, m′, c′, τ′),
    the grand coalition of the target actor's actions next_actions f32[B, N, 2] at s′."""
    next_ = (batch.next_obs, next_actions, batch.next_alive, batch.next_clock)
    value = lambda p: grand(merge(p), *next_)
    q_next = jax.vmap(value)(critics_target)
    keep = (1.0 - batch.terminated)[:, None] * batch.next_alive
    return jax.lax.stop_gradient(batch.agent_reward + gamma * keep * jnp.min(q_next, 0))


def critic_loss(merge, critics, batch: TeamBatch, y, u, masks, members: str):
    """(loss, q f32[B, N] of the first critic in the grand coalition): Σ_c of the
    importance-weighted mean over transitions of the squared errors of q(o_j, a_j, m_{C⁺},
    c_{C⁺}) against y_j, for the member who joins each sampled coalition (members "joining")
    or every member of it ("all", masks from `member_masks`); buffer actions."""
    n = batch.alive.shape[-1]
    alive = batch.alive.astype(jnp.float32)
    total, size = coalition_sums(u, batch.actions, batch.alive)  # the mean field of C⁺_{k,i}
    count = size + 1.0
    means = (total + batch.actions[:, None]) / count[..., None]  # [B, K, N, d]

    def one(params):
        critic = merge(params)
        p = critic.members(batch.obs, batch.actions, batch.clock)  # [B, N, H]
        f = critic.field_term(means, count / n)  # [B, K, N, H]
        if members == "all":
            q = critic.q(p[:, None, None, :, :], f[:, :, :, None, :])  # member j: [B, K, i, j]
            weight, err = masks, masks * (q - y[:, None, None, :]) ** 2
        else:  # the joining member i only
            q = critic.q(p[:, None], f)  # [B, K, N]
            weight = jnp.broadcast_to(alive[:, None, :], q.shape)
            err = weight * (q - y[:, None, :]) ** 2
        axes = tuple(range(1, err.ndim))
        per_transition = jnp.sum(err, axes) / jnp.maximum(jnp.sum(weight, axes), 1.0)
        loss = jnp.mean(batch.weights * per_transition)
        return loss, grand(critic, batch.obs, batch.actions, batch.alive, batch.clock)

    losses, q_all = jax.vmap(one)(critics)
    return jnp.sum(losses), q_all[0]


def actor_objective(critic, batch: TeamBatch, actions, u, masks, member_weight: float):
    """f32[]: the mean over alive agents i and samples k of v(C_{k,i} ∪ i) with a_i from
    `actions` f32[B, N, 2] (the actor's) and the members' actions held fixed: agent i's own
    q, plus `member_weight` times its effect on the members' values (masks from
    `member_masks`, needed only then)."""
    n = batch.alive.shape[-1]
    fixed = jax.lax.stop_gradient(actions)
    p_own = critic.members(batch.obs, actions, batch.clock)  # [B, N, H], live for agent i
    others, size = coalition_sums(u, fixed, batch.alive)  # C_{k,i} without i, held fixed
    m_plus = (others + actions[:, None]) / (size + 1.0)[..., None]
    f = critic.field_term(m_plus, (size + 1.0) / n)  # [B, K, N, H]
    v = critic.q(p_own[:, None], f)  # [B, K, N]
    if member_weight > 0:  # static: weight 0 skips the members' pair terms
        p_fixed = jax.lax.stop_gradient(critic.members(batch.obs, fixed, batch.clock))
        q_members = critic.q(p_fixed[:, None, None], f[:, :, :, None])  # [B, K, i, j]
        without_i = masks * (1.0 - jnp.eye(n))[None, None]
        v = v + member_weight * jnp.sum(without_i * q_members, -1)
    return common.masked_mean(v, jnp.broadcast_to(batch.alive[:, None, :], v.shape))


def make_smfmarl_agent(config, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """SMFMARL's agent view (see the module docstring; `config` an `SMFMARLConfig`)."""
    del state_dim
    n, k = team_size, config.num_coalitions

    def make_critic(key: chex.PRNGKey) -> networks.MemberCritic:
        return networks.MemberCritic(
            obs_dim,
            config.critic_hidden,
            config.head_width,
            rngs=networks.Rngs(key),
            egocentric=config.egocentric,
        )

    parts = common.parts(config, obs_dim, make_critic)
    pairs = config.critic_members == "all" or config.member_weight > 0  # static

    def update(state: common.ActorCriticState, batch: TeamBatch, key: chex.PRNGKey, progress):
        del progress
        key_masks, key_smooth = jax.random.split(key)
        u = ranks(key_masks, batch.alive, k)
        masks = member_masks(u, batch.alive) if pairs else None
        a_next = parts.actor.policy(state.actor_target, batch.next_obs, None)
        a_next = common.smooth_targets(a_next, key_smooth, config.target_noise)
        y = targets(parts.merge, state.critic_target, a_next, batch, config.gamma)
        members, weight = config.critic_members, config.member_weight
        state, step = common.update(
            parts,
            config,
            state,
            batch.obs,
            lambda critics: critic_loss(parts.merge, critics, batch, y, u, masks, members),
            lambda first, a, _: actor_objective(parts.merge(first), batch, a, u, masks, weight),
        )
        metrics = common.metrics(config, step, common.masked_mean(y, batch.alive))
        return state, metrics, common.per_transition(step.critic_aux - y, batch.alive)

    def coalition_value(state: common.ActorCriticState, obs, global_state, clock, actions):
        """v(member_mask) = Σ_{j ∈ C} q(o_j, a_j, m_C, |C| / N, τ), the first critic."""
        del global_state
        critic = parts.merge(jax.tree.map(lambda x: x[0], state.critic))
        p = critic.members(obs, actions, clock)  # [N, H]

        def value(member):
            mean, count = common.team_mean(actions, member)
            q = critic.q(p, critic.field_term(mean, count / n)[None])  # [N]
            return jnp.sum(jnp.where(member, q, 0.0))

        return value

    return common.algorithm(parts, update, coalition_value)
