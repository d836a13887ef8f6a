"""COMA (Foerster et al. 2018): counterfactual multi-agent policy gradients on the discrete
action grid, on policy (docs/model.md §2.5).

Each agent samples its grid action from a categorical policy π_θ(·|o_i), the softmax of its
logits with an ε floor mixed in (one network shared by every agent of both camps); the greedy
policy is the logits' argmax. A centralised critic, told which agent it values, returns for every
action a of agent i the team's value with the teammates' actions held fixed:

    Q_φ(s, a_−i, ·)_i ∈ R⁹    from (s, o_i, the teammates' one-hot actions, one-hot i),

agent i's own action left out of the input (and the actions of UAVs not alive zeroed). The
critic learns TD(λ) returns of the team reward (or with `reward="agent"` of agent i's own,
`onpolicy.rewards`) along the learner's trajectories,

    G_t = λ-returns (`onpolicy.gae`) of Q_φ̄(s_t, a_t)_i, bootstrapped from
          V̄_i(s′) = Σ_a π_θ(a|o′_i) Q_φ̄(s′, a′_−i, a)_i with a′ ~ π_θ at the next state,

φ̄ a Polyak target. The actor ascends Σ_i A_i log π_θ(a_i|o_i) with the counterfactual
advantage

    A_i = Q_φ(s, a)_i − Σ_a′ π_θ(a′|o_i) Q_φ(s, (a_−i, a′))_i,

which marginalises agent i's own action alone, plus `entropy_coef` times the policy's
entropy. Each minibatch takes one critic step, then one actor step with the updated critic.

The losses are module-level functions of the critic `q_values(params, state f32[..., S], obs
f32[..., N, obs_dim], index i32[..., N], alive bool[..., N]) -> Q(s, a_−i, ·)_i f32[..., N, 9]`
and the sampling policy `pi(params, obs) -> distrax.Categorical`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import chex
import distrax
import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxswarm.algos import common, discrete, networks, onpolicy
from jaxswarm.algos.base import CRITIC_LOSS, Q_MEAN, TARGET_MEAN, Algorithm, TeamBatch, check_config
from jaxswarm.algos.discrete import NUM_ACTIONS


@dataclasses.dataclass(frozen=True)
class COMAConfig(onpolicy.OnPolicyConfig):
    """COMA: the on-policy hyper-parameters (`gae_lambda` the λ of the critic's TD(λ)
    returns), then its own.

    Attributes:
        tau: Polyak rate of the target critic (per minibatch step).
        actor_lr: Adam learning rate of the policy.
        critic_lr: Adam learning rate of the critic.
        epsilon: the floor mixed into the policy, π = (1 − ε) softmax(logits) + ε/9, in the
            actions it samples and in the gradient (COMA's exploration, kept on policy).
    """

    gae_lambda: float = 0.8
    entropy_coef: float = 0.01
    tau: float = 0.01
    actor_lr: float = 1e-4
    critic_lr: float = 5e-4
    epsilon: float = 0.05

    def __post_init__(self):
        checks = [
            (0.0 < self.tau <= 1.0, "tau must be in (0, 1]"),
            (self.actor_lr > 0, "actor_lr must be > 0"),
            (self.critic_lr > 0, "critic_lr must be > 0"),
            (0.0 <= self.epsilon < 1.0, "epsilon must be in [0, 1)"),
        ]
        check_config(self, "coma", checks + self.shared_checks())

    def build(self, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
        return make_coma(self, obs_dim, state_dim, team_size)


@struct.dataclass
class COMAState:
    actor: Any
    critic: Any
    critic_target: Any
    actor_opt: Any
    critic_opt: Any


def counterfactual_advantage(q: chex.Array, probs: chex.Array, index: chex.Array) -> chex.Array:
    """A_i = q_i[a_i] − Σ_a π_i(a) q_i[a]: q and probs f32[..., 9] (agent i's action values with
    the teammates' actions fixed, and its policy), index i32[...] the action taken."""
    return discrete.taken(q, index) - jnp.sum(probs * q, axis=-1)


def critic_inputs(
    state: chex.Array, obs: chex.Array, index: chex.Array, alive: chex.Array
) -> chex.Array:
    """f32[..., N, S + obs + 9N + N]: agent i's critic input (s, o_i, the one-hot actions of
    the alive teammates with agent i's own row zeroed, one-hot i)."""
    n = index.shape[-1]
    onehot = jax.nn.one_hot(index, NUM_ACTIONS) * alive[..., None]  # [..., N, 9]
    others = jnp.where(jnp.eye(n, dtype=bool)[:, :, None], 0.0, onehot[..., None, :, :])
    others = others.reshape(index.shape + (n * NUM_ACTIONS,))  # [..., i, 9N]
    lead = index.shape
    states = jnp.broadcast_to(state[..., None, :], lead + state.shape[-1:])
    ids = jnp.broadcast_to(jnp.eye(n), lead + (n,))
    return jnp.concatenate([states, obs, others, ids], axis=-1)


def returns(q_values, pi, critic_target, actor, batch: TeamBatch, key, config) -> chex.Array:
    """TD(λ) returns G f32[T, E, N] of the target critic along the trajectories [T, E],
    bootstrapped from V̄_i(s′) = Σ_a π(a|o′_i) Q̄(s′, a′_−i, a)_i with a′ ~ π at s′ (`key`);
    the team reward, or each agent's own (`config.reward`, `onpolicy.rewards`)."""
    index = discrete.to_index(batch.actions)
    q = q_values(critic_target, batch.state, batch.obs, index, batch.alive)
    next_pi = pi(actor, batch.next_obs)
    next_index = next_pi.sample(seed=key)
    q_next = q_values(critic_target, batch.next_state, batch.next_obs, next_index, batch.next_alive)
    v_next = jnp.sum(next_pi.probs * q_next, axis=-1)
    reward, terminated, done = onpolicy.rewards(config.reward, batch)
    _, g = onpolicy.gae(
        reward, discrete.taken(q, index), v_next, terminated, done, config.gamma, config.gae_lambda
    )
    return g


def critic_loss(q_values, critic, batch: TeamBatch, g: chex.Array):
    """(the mean over alive agents of (Q(s, a)_i − G_i)², Q(s, a)_i) for a minibatch of
    transitions [M] and their returns g f32[M, N]."""
    index = discrete.to_index(batch.actions)
    pred = discrete.taken(q_values(critic, batch.state, batch.obs, index, batch.alive), index)
    return common.masked_mean((pred - g) ** 2, batch.alive), pred


def actor_loss(pi, actor, batch: TeamBatch, q: chex.Array, entropy_coef: float):
    """(−mean over alive agents of A_i log π(a_i|o_i) + c_H H(π(·|o_i)), A f32[M, N]) with
    the counterfactual advantage A of the critic's values q f32[M, N, 9] (held fixed)."""
    index = discrete.to_index(batch.actions)
    dist = pi(actor, batch.obs)
    advantage = counterfactual_advantage(q, jax.lax.stop_gradient(dist.probs), index)
    objective = advantage * dist.log_prob(index) + entropy_coef * dist.entropy()
    return -common.masked_mean(objective, batch.alive), advantage


def make_coma(config: COMAConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """COMA for camps of `team_size` agents with observations f32[obs_dim] and flattened
    team-centric global states f32[state_dim]."""
    n = team_size
    features, obs_width = networks.obs_features(obs_dim, config.egocentric)
    critic_width = state_dim + obs_width + n * NUM_ACTIONS + n

    def make(key: chex.PRNGKey):
        rngs = networks.Rngs(key)
        actor = networks.Actor(
            obs_dim, config.actor_hidden, NUM_ACTIONS, rngs=rngs, egocentric=config.egocentric
        )
        critic = networks.MLP([critic_width, *config.critic_hidden, NUM_ACTIONS], rngs=rngs)
        return networks.split(actor), networks.split(critic)

    (actor_def, _), (critic_def, _) = make(jax.random.key(0))
    actor_tx = common.adam(config.actor_lr, config.grad_clip)
    critic_tx = common.adam(config.critic_lr, config.grad_clip)

    def pi(actor, obs) -> distrax.Categorical:
        """The sampling policy: the softmax of the logits with the ε floor mixed in."""
        probs = jax.nn.softmax(networks.merge(actor_def, actor)(obs), axis=-1)
        floor = config.epsilon / NUM_ACTIONS
        return distrax.Categorical(probs=(1.0 - config.epsilon) * probs + floor)

    def q_values(critic, state, obs, index, alive):
        """Q(s, a_−i, ·)_i f32[..., N, 9]."""
        inputs = critic_inputs(state, features(obs), index, alive)
        return networks.merge(critic_def, critic)(inputs)

    def init(key: chex.PRNGKey) -> COMAState:
        (_, actor), (_, critic) = make(key)
        return COMAState(actor, critic, critic, actor_tx.init(actor), critic_tx.init(critic))

    def policy(actor, obs: chex.Array, key: chex.PRNGKey) -> chex.Array:
        del key
        return discrete.to_action(jnp.argmax(networks.merge(actor_def, actor)(obs), axis=-1))

    def act(actor, obs: chex.Array, key: chex.PRNGKey, progress: chex.Array) -> chex.Array:
        del progress
        return discrete.to_action(pi(actor, obs).sample(seed=key))

    def step(state: COMAState, data):
        batch, g = data
        index = discrete.to_index(batch.actions)
        bound = lambda critic: critic_loss(q_values, critic, batch, g)
        (loss_c, pred), grads = jax.value_and_grad(bound, has_aux=True)(state.critic)
        critic, critic_opt = common.apply(critic_tx, grads, state.critic_opt, state.critic)
        q = jax.lax.stop_gradient(q_values(critic, batch.state, batch.obs, index, batch.alive))
        bound = lambda actor: actor_loss(pi, actor, batch, q, config.entropy_coef)
        (loss_a, advantage), grads = jax.value_and_grad(bound, has_aux=True)(state.actor)
        actor, actor_opt = common.apply(actor_tx, grads, state.actor_opt, state.actor)
        target = optax.incremental_update(critic, state.critic_target, config.tau)
        metrics = {
            CRITIC_LOSS: loss_c,
            "actor_loss": loss_a,
            Q_MEAN: common.masked_mean(pred, batch.alive),
            TARGET_MEAN: common.masked_mean(g, batch.alive),
            "advantage_rms": jnp.sqrt(common.masked_mean(advantage**2, batch.alive)),
        }
        return COMAState(actor, critic, target, actor_opt, critic_opt), metrics

    def update(state: COMAState, batch: TeamBatch, key: chex.PRNGKey):
        key_next, key_epochs = jax.random.split(key)
        g = returns(q_values, pi, state.critic_target, state.actor, batch, key_next, config)
        data = onpolicy.flatten((batch, jax.lax.stop_gradient(g)))
        state, metrics = onpolicy.minibatch_epochs(
            key_epochs, data, config.num_epochs, config.num_minibatches, step, state
        )
        return state, metrics, None

    return Algorithm(
        init,
        act,
        update,
        policy,
        lambda state: state.actor,
        discrete.random_act,
        on_policy=True,
    )
