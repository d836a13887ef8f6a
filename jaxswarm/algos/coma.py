"""COMA (Foerster et al. 2018): counterfactual multi-agent policy gradients on the discrete
action grid, on policy (docs/model.md §2.5).

Reference: Foerster et al. 2018, "Counterfactual Multi-Agent Policy Gradients"; code
oxwhirl/pymarl (learners/coma_learner.py, modules/critics/coma.py, config/algs/coma.yaml),
whose settings these are. Each agent samples its grid action from a categorical policy, the
softmax of its logits with an ε floor mixed in, π_ε = (1 − ε) softmax + ε/9, ε annealed from
0.5 to 0.01 over the first 5% of the run (pymarl: over 100k of its 2.05M env steps); the
gradient reads the same ε-mixed π. The greedy policy is the logits' argmax. A centralised
critic returns, for every action a of agent i, the team's value with the teammates' actions
held fixed:

    Q_φ(s, τ, o_i, u_{-i}, u_prev, i)_a ∈ R⁹,

from the team-centric state, the episode clock, agent i's observation, the teammates' one-hot
actions (agent i's own zeroed), every agent's one-hot action at the step before and one-hot i
(128-128 ReLU). It learns SARSA TD(λ) returns (λ 0.8, γ 0.99) of the team reward from a target
critic at the actions taken,

    G_t = r_t + γ (1 − terminated_t) [(1 − λ) Q̄(x_{t+1})_{u_{t+1}} + λ G_{t+1}],

the phase's last step bootstrapping from an action sampled from π_ε at s′; the critic takes
one RMSprop step (5e-4, decay 0.99, ε 1e-5 outside the root, clip 10) per time step, the
phase's last step first, and the target critic is copied after the first update that brings
the critic 200 steps past the last copy (every 200 steps at the default T = 100). Then the
actor takes one RMSprop step on −mean_alive A_i log π_ε(u_i|o_i) with the counterfactual
advantage

    A_i = Q(x_t)_{u_i} − Σ_a π_ε(a|o_i) Q(x_t)_a,

each Q(x_t) the critic's just before its own step, which marginalises agent i's own action
alone (no entropy term, as pymarl; `entropy_coef` adds one).

Departures, all deliberate: a feed-forward actor on the observation (its body-frame features)
without the last action or agent id (pymarl's agent is a GRU on observation, last action and id);
the episode clock in the critic (with `clock` on; off by default it reads 0); a phase of every env's
last `max_steps` steps (64 envs, staggered episodes) where pymarl learns from 8 whole episodes a
batch; the trainer's self-play and exploring starts.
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
    returns) at pymarl's values, then its own.

    Attributes:
        actor_lr: RMSprop learning rate of the policy.
        critic_lr: RMSprop learning rate of the critic.
        target_interval: critic steps between copies of the target critic.
        epsilon_start: the floor mixed into the policy, π = (1 − ε) softmax(logits) + ε/9,
            at the start of the run, annealed linearly...
        epsilon_end: ...to this value...
        epsilon_anneal: ...over this fraction of the run's env steps.
    """

    gamma: float = 0.99
    gae_lambda: float = 0.8
    actor_lr: float = 5e-4
    critic_lr: float = 5e-4
    target_interval: int = 200
    epsilon_start: float = 0.5
    epsilon_end: float = 0.01
    epsilon_anneal: float = 0.05

    def __post_init__(self):
        checks = [
            (self.actor_lr > 0, "actor_lr must be > 0"),
            (self.critic_lr > 0, "critic_lr must be > 0"),
            (self.target_interval >= 1, "target_interval must be >= 1"),
            (0.0 <= self.epsilon_end < 1.0, "epsilon_end must be in [0, 1)"),
            (
                self.epsilon_end <= self.epsilon_start < 1.0,
                "epsilon_start must be in [epsilon_end, 1)",
            ),
            (0.0 < self.epsilon_anneal <= 1.0, "epsilon_anneal must be in (0, 1]"),
        ]
        check_config(self, "coma", checks + self.shared_checks())

    def build(self, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
        return make_coma(self, obs_dim, state_dim, team_size)

    def epsilon(self, progress: chex.Array) -> chex.Array:
        """ε at `progress` in [0, 1] of the run."""
        done = jnp.minimum(progress / self.epsilon_anneal, 1.0)
        return self.epsilon_start + (self.epsilon_end - self.epsilon_start) * done


@struct.dataclass
class COMAState:
    actor: Any
    critic: Any
    critic_target: Any
    actor_opt: Any
    critic_opt: Any
    critic_steps: chex.Array  # i32[] critic steps taken
    target_step: chex.Array  # i32[] the critic step of the target's last copy


def counterfactual_advantage(q: chex.Array, probs: chex.Array, index: chex.Array) -> chex.Array:
    """A_i = q_i[a_i] − Σ_a π_i(a) q_i[a]: q and probs f32[..., 9] (agent i's action values with
    the teammates' actions fixed, and its policy), index i32[...] the action taken."""
    return discrete.taken(q, index) - jnp.sum(probs * q, axis=-1)


def critic_inputs(state, clock, obs, index, alive, last) -> chex.Array:
    """f32[..., N, S + 1 + obs + 9N + 9N + N]: agent i's critic input (s, τ, o_i, the one-hot
    actions of the alive teammates with agent i's own zeroed, every agent's one-hot action
    at the step before (`TeamBatch.last_actions`: zeros where there is none), one-hot i)."""
    n = index.shape[-1]
    onehot = jax.nn.one_hot(index, NUM_ACTIONS) * alive[..., None]  # [..., N, 9]
    others = jnp.where(jnp.eye(n, dtype=bool)[:, :, None], 0.0, onehot[..., None, :, :])
    others = others.reshape(index.shape + (n * NUM_ACTIONS,))  # [..., i, 9N]
    before = jax.nn.one_hot(discrete.to_index(last[..., :2]), NUM_ACTIONS) * last[..., 2:]
    before = jnp.broadcast_to(
        before.reshape(index.shape[:-1] + (1, n * NUM_ACTIONS)), index.shape + (n * NUM_ACTIONS,)
    )
    lead = index.shape
    states = jnp.broadcast_to(
        networks.with_clock(state, clock)[..., None, :], lead + (state.shape[-1] + 1,)
    )
    ids = jnp.broadcast_to(jnp.eye(n), lead + (n,))
    return jnp.concatenate([states, obs, others, before, ids], axis=-1)


def next_actions(batch: TeamBatch, sampled: chex.Array) -> tuple[chex.Array, chex.Array]:
    """(u_{t+1} i32[T, E, N], flagged last actions at t + 1 f32[T, E, N, 3]) along trajectories
    [T, E]: the action taken at the next step of the trajectory, the phase's last step taking
    `sampled` (i32[E, N], from π at s′); the next step's last actions are this step's."""
    index = discrete.to_index(batch.actions)
    following = jnp.concatenate([index[1:], sampled[None]], axis=0)
    last = jnp.concatenate([batch.actions, jnp.ones_like(batch.actions[..., :1])], -1)
    return following, last


def returns(q_values, critic_target, batch: TeamBatch, sampled, config) -> chex.Array:
    """TD(λ) returns G f32[T, E, N] of the target critic at the actions taken along the
    trajectories [T, E] (`next_actions`), of the team reward or each agent's own
    (`config.reward`, `onpolicy.rewards`)."""
    index = discrete.to_index(batch.actions)
    x = (batch.state, batch.clock, batch.obs, index, batch.alive, batch.last_actions)
    q = discrete.taken(q_values(critic_target, *x), index)
    following, last = next_actions(batch, sampled)
    x_next = (batch.next_state, batch.next_clock, batch.next_obs, following, batch.next_alive)
    q_next = discrete.taken(q_values(critic_target, *x_next, last), following)
    reward, ends = onpolicy.rewards(config.reward, batch)
    _, g = onpolicy.gae(reward, q, q_next, ends, ends, config.gamma, config.gae_lambda)
    return g


def critic_loss(q_values, critic, step: TeamBatch, g: chex.Array):
    """(the mean over alive agents of (Q(x)_{u_i} − G_i)², Q(x) f32[E, N, 9]) at one time step
    of the trajectories (`step` a TeamBatch [E], g f32[E, N] its returns)."""
    index = discrete.to_index(step.actions)
    x = (step.state, step.clock, step.obs, index, step.alive, step.last_actions)
    q = q_values(critic, *x)
    return common.masked_mean((discrete.taken(q, index) - g) ** 2, step.alive), q


def actor_loss(pi, actor, batch: TeamBatch, q: chex.Array, entropy_coef: float):
    """(−mean over alive agents of A_i log π(u_i|o_i) + c_H H(π(·|o_i)), A f32[..., N]) with
    the counterfactual advantage A of the critic's values q f32[..., N, 9] (held fixed)."""
    index = discrete.to_index(batch.actions)
    dist = pi(actor, batch.obs)
    advantage = counterfactual_advantage(q, jax.lax.stop_gradient(dist.probs), index)
    advantage = jax.lax.stop_gradient(advantage)
    objective = advantage * dist.log_prob(index) + entropy_coef * dist.entropy()
    return -common.masked_mean(objective, batch.alive), advantage


def rmsprop(lr: float, grad_clip: float) -> optax.GradientTransformation:
    """pymarl's optimiser: RMSprop (decay 0.99, ε 1e-5 outside the root) after a global-norm
    clip."""
    return optax.chain(
        optax.clip_by_global_norm(grad_clip),
        optax.rmsprop(lr, decay=0.99, eps=1e-5, eps_in_sqrt=False),
    )


def make_actor(config: COMAConfig, obs_dim: int, rngs: networks.Rngs) -> networks.Actor:
    """The policy network: the logits f32[..., 9] of an observation f32[..., obs_dim]."""
    return networks.Actor(
        obs_dim, config.actor_hidden, NUM_ACTIONS, rngs=rngs, egocentric=config.egocentric
    )


def make_coma(config: COMAConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """COMA for camps of `team_size` agents with observations f32[obs_dim] and flattened
    team-centric global states f32[state_dim]."""
    n = team_size
    features, obs_width = networks.obs_features(obs_dim, config.egocentric)
    critic_width = state_dim + 1 + obs_width + 2 * n * NUM_ACTIONS + n

    def make(key: chex.PRNGKey):
        rngs = networks.Rngs(key)
        actor = make_actor(config, obs_dim, rngs)
        critic = networks.MLP([critic_width, *config.critic_hidden, NUM_ACTIONS], rngs=rngs)
        return networks.split(actor), networks.split(critic)

    (actor_def, _), (critic_def, _) = make(jax.random.key(0))
    actor_tx = rmsprop(config.actor_lr, config.grad_clip)
    critic_tx = rmsprop(config.critic_lr, config.grad_clip)

    def pi(actor, obs, epsilon) -> distrax.Categorical:
        """The sampling policy: the softmax of the logits with the ε floor mixed in."""
        probs = jax.nn.softmax(networks.merge(actor_def, actor)(obs), axis=-1)
        return distrax.Categorical(probs=(1.0 - epsilon) * probs + epsilon / NUM_ACTIONS)

    def q_values(critic, state, clock, obs, index, alive, last):
        """Q(s, τ, o_i, u_{-i}, u_prev, i) f32[..., N, 9]."""
        inputs = critic_inputs(state, clock, features(obs), index, alive, last)
        return networks.merge(critic_def, critic)(inputs)

    def init(key: chex.PRNGKey) -> COMAState:
        (_, actor), (_, critic) = make(key)
        zero = jnp.zeros((), jnp.int32)
        opts = (actor_tx.init(actor), critic_tx.init(critic))
        return COMAState(actor, critic, critic, *opts, zero, zero)

    def policy(actor, obs: chex.Array, key: chex.PRNGKey) -> chex.Array:
        del key
        return discrete.to_action(jnp.argmax(networks.merge(actor_def, actor)(obs), axis=-1))

    def act(actor, obs: chex.Array, key: chex.PRNGKey, progress: chex.Array) -> chex.Array:
        return discrete.to_action(pi(actor, obs, config.epsilon(progress)).sample(seed=key))

    def critic_step(carry, data):
        """One critic step at one time step of the trajectories (the scan runs them last
        first); returns the Q it computed before the step."""
        critic, opt, target, steps, target_step = carry
        step, g = data
        grad_fn = jax.value_and_grad(lambda c: critic_loss(q_values, c, step, g), has_aux=True)
        (loss, q), grads = grad_fn(critic)
        critic, opt = common.apply(critic_tx, grads, opt, critic)
        return (critic, opt, target, steps + 1, target_step), (loss, q)

    def update(state: COMAState, batch: TeamBatch, key: chex.PRNGKey, progress):
        epsilon = config.epsilon(progress)
        sampled = pi(state.actor, batch.next_obs[-1], epsilon).sample(seed=key)
        g = jax.lax.stop_gradient(returns(q_values, state.critic_target, batch, sampled, config))

        # CRITIC: a step per time step, the last first
        carry = (state.critic, state.critic_opt, state.critic_target)
        carry = carry + (state.critic_steps, state.target_step)
        carry, (losses, q) = jax.lax.scan(critic_step, carry, (batch, g), reverse=True)
        critic, critic_opt, target, steps, target_step = carry
        copy = steps - target_step >= config.target_interval
        target = jax.tree.map(lambda new, old: jnp.where(copy, new, old), critic, target)
        target_step = jnp.where(copy, steps, target_step)

        # ACTOR: one step on the whole phase, with each step's Q from before its critic step
        bound = lambda actor: actor_loss(
            lambda a, o: pi(a, o, epsilon), actor, batch, q, config.entropy_coef
        )
        (loss_a, advantage), grads = jax.value_and_grad(bound, has_aux=True)(state.actor)
        actor, actor_opt = common.apply(actor_tx, grads, state.actor_opt, state.actor)
        taken = discrete.taken(q, discrete.to_index(batch.actions))
        metrics = {
            CRITIC_LOSS: jnp.mean(losses),
            "actor_loss": loss_a,
            Q_MEAN: common.masked_mean(taken, batch.alive),
            TARGET_MEAN: common.masked_mean(g, batch.alive),
            "advantage_rms": jnp.sqrt(common.masked_mean(advantage**2, batch.alive)),
            "epsilon": epsilon,
        }
        new = COMAState(actor, critic, target, actor_opt, critic_opt, steps, target_step)
        return new, metrics, None

    return Algorithm(
        init,
        act,
        update,
        policy,
        lambda state: state.actor,
        discrete.random_act,
        on_policy=True,
    )
