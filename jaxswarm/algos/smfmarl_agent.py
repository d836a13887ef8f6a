"""SMFMARL with a per-agent decomposed coalition value (`SMFMARLConfig.critic_view = "agent"`).

The team view (SPEC §2.3, `jaxswarm.algos.smfmarl`) learns one coalition value v(s, m, c) per
team state from the team reward. Here a coalition's value is the sum of its members' own
values, each from the member's own observation and action and the coalition's mean field
(eq. 13, mean of the members' actions, and the size fraction c):

    v(C) = Σ_{j ∈ C} q_φ(o_j, a_j, m_C, c_C),

so the Shapley credit of agent i in sample k is its own value plus its effect on the members
already there:

    v(C ∪ i) − v(C) = q(o_i, a_i, m⁺, c⁺) + Σ_{j ∈ C} [q(o_j, a_j, m⁺, c⁺) − q(o_j, a_j, m⁻, c⁻)].

Critic (`critic_members`): with "joining" (the default) the member who joins each sampled
coalition, agent i, regresses q(o_i, a_i, m_{C⁺_{k,i}}, c_{C⁺_{k,i}}) (buffer actions,
C⁺_{k,i} = C_{k,i} ∪ {i}) onto its own return
y_i = r_i + γ (1 − terminated) alive′_i q̄(o′_i, ā′_i, m′, N′_alive/N), the bootstrap taken in the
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
`member_weight` > 0).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxswarm import networks, shapley
from jaxswarm.algos import common
from jaxswarm.algos.base import Algorithm, TeamBatch


def make_smfmarl_agent(config, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """SMFMARL with per-agent decomposed coalition values (see the module docstring)."""
    del state_dim
    n = team_size
    k = config.num_coalitions
    nc = config.num_critics

    actor = common.deterministic_actor(config, obs_dim)

    def make_critic(key):
        return networks.MemberCritic(
            obs_dim,
            config.critic_hidden,
            config.head_width,
            rngs=networks.Rngs(key),
            egocentric=config.egocentric,
        )

    critic_def, _ = networks.split(make_critic(jax.random.key(0)))
    actor_tx, critic_tx = common.optimisers(config)

    def init(key):
        key_actor, key_critic = jax.random.split(key)
        critics = [networks.split(make_critic(c))[1] for c in jax.random.split(key_critic, nc)]
        return common.init_state(actor.init(key_actor), critics, actor_tx, critic_tx)

    pairs = config.critic_members == "all" or config.member_weight > 0  # static

    def ranks(key, alive):
        """u f32[B, K, N]: K random orders of each transition's alive agents (None if K = 0)."""
        if k == 0:
            return None
        keys = jax.random.split(key, alive.shape[0])
        return jax.vmap(shapley.coalition_ranks, in_axes=(0, 0, None))(keys, alive, k)

    def coalition_sums(u, actions, alive):
        """(sum f32[B, K, N, d], count f32[B, K, N]) of each C_{k,i} (agent i's coalition,
        without i); with K = 0 one sample, every other alive agent."""
        if k == 0:
            alive = alive.astype(actions.dtype)
            live = actions * alive[..., None]
            total = jnp.sum(live, -2, keepdims=True) - live
            return total[:, None], (jnp.sum(alive, -1, keepdims=True) - alive)[:, None]
        return jax.vmap(shapley.coalition_sums)(u, actions, alive)

    def member_masks(u, alive):
        """f32[B, K, N, N]: C_{k,i} ∪ {i} for alive i (a dead i's row is empty)."""
        if k == 0:
            masks = jax.vmap(shapley.grand_coalition_masks)(alive)
        else:
            masks = jax.vmap(shapley.masks_from_ranks)(u, alive)
        eye = jnp.eye(n, dtype=bool)[None, None]
        masks = (masks | eye) & alive[:, None, :, None] & alive[:, None, None, :]
        return masks.astype(jnp.float32)

    def grand(critic, obs, actions, alive):
        """q_j in the grand coalition of the alive agents, f32[B, N]."""
        mean, count = common.team_mean(actions, alive)
        f = critic.field_term(mean, count / n)  # [B, H]
        return critic.q(critic.members(obs, actions), f[:, None, :])

    def update(state, batch: TeamBatch, key):
        key_masks, key_smooth = jax.random.split(key)
        u = ranks(key_masks, batch.alive)
        masks = member_masks(u, batch.alive) if pairs else None
        alive = batch.alive.astype(jnp.float32)

        a_next = actor.policy(state.actor_target, batch.next_obs, None)
        a_next = common.smooth_targets(a_next, key_smooth, config.target_noise)
        q_next = jax.vmap(
            lambda p: grand(networks.merge(critic_def, p), batch.next_obs, a_next, batch.next_alive)
        )(state.critic_target)
        keep = (1.0 - batch.terminated)[:, None] * batch.next_alive
        y = jax.lax.stop_gradient(batch.agent_reward + config.gamma * keep * jnp.min(q_next, 0))

        # the mean field of C⁺_{k,i} = C_{k,i} ∪ {i}, buffer actions: [B, K, N, d]
        total, size = coalition_sums(u, batch.actions, batch.alive)
        count = size + 1.0
        means = (total + batch.actions[:, None]) / count[..., None]

        def critic_loss(params):
            critic = networks.merge(critic_def, params)
            p = critic.members(batch.obs, batch.actions)  # [B, N, H]
            f = critic.field_term(means, count / n)  # [B, K, N, H]
            if config.critic_members == "all":
                q = critic.q(p[:, None, None, :, :], f[:, :, :, None, :])  # member j: [B, K, i, j]
                weight, err = masks, masks * (q - y[:, None, None, :]) ** 2
            else:  # the joining member i only
                q = critic.q(p[:, None], f)  # [B, K, N]
                weight = jnp.broadcast_to(alive[:, None, :], q.shape)
                err = weight * (q - y[:, None, :]) ** 2
            axes = tuple(range(1, err.ndim))
            per_transition = jnp.sum(err, axes) / jnp.maximum(jnp.sum(weight, axes), 1.0)
            loss = jnp.mean(batch.weights * per_transition)
            q_all = grand(critic, batch.obs, batch.actions, batch.alive)
            return loss, q_all

        def critics_loss(params):
            losses, q_all = jax.vmap(critic_loss)(params)
            return jnp.sum(losses), q_all[0]

        (loss_c, q_all), grads = jax.value_and_grad(critics_loss, has_aux=True)(state.critic)
        critic_params, critic_opt = common.apply(critic_tx, grads, state.critic_opt, state.critic)

        critic = networks.merge(critic_def, jax.tree.map(lambda x: x[0], state.critic))

        def objective_of(a):  # [B, N, d]
            fixed = jax.lax.stop_gradient(a)
            p_own = critic.members(batch.obs, a)  # [B, N, H], live for agent i's own term
            others, size = coalition_sums(u, fixed, batch.alive)  # C_{k,i} without i, held fixed
            m_plus = (others + a[:, None]) / (size + 1.0)[..., None]
            f = critic.field_term(m_plus, (size + 1.0) / n)  # [B, K, N, H]
            v = critic.q(p_own[:, None], f)  # [B, K, N]
            if config.member_weight > 0:  # static: weight 0 skips the members' pair terms
                p_fixed = jax.lax.stop_gradient(critic.members(batch.obs, fixed))  # [B, N, H]
                q_members = critic.q(p_fixed[:, None, None], f[:, :, :, None])  # [B, K, i, j]
                without_i = masks * (1.0 - jnp.eye(n))[None, None]
                v = v + config.member_weight * jnp.sum(without_i * q_members, -1)
            valid = jnp.broadcast_to(alive[:, None, :], v.shape)
            return jnp.sum(valid * v) / jnp.maximum(jnp.sum(valid), 1.0)

        actor_params, actor_opt, loss_a, objective = common.actor_step(
            actor, actor_tx, config, state, batch.obs, objective_of
        )
        new_state = common.advance(
            state, actor_params, critic_params, actor_opt, critic_opt, config.tau
        )
        n_alive = jnp.maximum(jnp.sum(alive), 1.0)
        metrics = {
            "critic_loss": loss_c / nc,
            "actor_loss": loss_a,
            "q_mean": objective,
            "target_mean": jnp.sum(alive * y) / n_alive,
        }
        td = jnp.abs(q_all - y) * alive
        priorities = jnp.sum(td, -1) / jnp.maximum(jnp.sum(alive, -1), 1.0)
        return new_state, metrics, priorities

    def coalition_value(state, obs, global_state, actions):
        """v(member_mask) = Σ_{j ∈ C} q(o_j, a_j, m_C, |C| / N), the first critic."""
        del global_state
        critic = networks.merge(critic_def, jax.tree.map(lambda x: x[0], state.critic))
        p = critic.members(obs, actions)  # [N, H]

        def value(member):
            mean, count = common.team_mean(actions, member)
            q = critic.q(p, critic.field_term(mean, count / n)[None])  # [N]
            return jnp.sum(jnp.where(member, q, 0.0))

        return value

    return Algorithm(
        init,
        actor.act,
        update,
        actor.policy,
        lambda state: state.actor,
        coalition_value=coalition_value,
    )
