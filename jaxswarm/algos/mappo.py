"""MAPPO (Yu et al. 2022) and IPPO (de Witt et al. 2020): PPO with a shared Gaussian policy and a
value function of the agent-specific global state (MAPPO) or of the agent's own observation
(IPPO), on policy (docs/model.md §2.5).

Reference: Yu et al. 2022, "The Surprising Effectiveness of PPO in Cooperative Multi-Agent
Games"; code marlbenchmark/on-policy (algorithms/r_mappo/r_mappo.py, rMAPPOPolicy.py,
utils/valuenorm.py), whose defaults these are. IPPO is the same algorithm with the value on
the agent's own observation (`value_input="obs"`; de Witt et al. 2020, "Is Independent
Learning All You Need in the StarCraft Multi-Agent Challenge?"; in the authors' code
`use_centralized_V False`).

Policy: π_θ(·|o_i) = N(μ_θ(o_i), diag σ²), σ = exp(log σ) a learnt state-independent vector
(from 0), one network shared by every agent of both camps; the raw sample goes to the env,
which clips it to [-1, 1], and its own log-probability enters the ratio. The greedy policy is
the mean, clipped. Value: V_φ(x_i) of agent i's own reward r_i (`reward="agent"`: the
reference's buffer holds one reward per agent, the one its env gives that agent; MPE's
collaborative worlds and SMAC give every agent the same team reward, this game each UAV its
own; `reward="team"` trains on the camp's sum instead), x_i the agent-specific global state
(`agent_state`: every UAV's global features re-centred on agent i, agent i's observation and
one-hot index, the episode clock; a UAV not alive reads zeros but for its index and the clock:
death masking) or, for IPPO, [o_i, τ]. Along the learner's trajectories (whole episodes,
`onpolicy`),

    A, R = GAE(r, V(x_t), V(x′_t)),   γ 0.99, λ 0.95,

with V denormalised by ValueNorm (a running mean and variance of the returns, β 0.99999);
advantages normalised over the phase's alive agents. For `num_epochs` (15) passes of
`num_minibatches` (1) minibatches, the actor takes an Adam step (5e-4, ε 1e-5, clip 10) on

    −mean_alive min(ρ A, clip(ρ, 1 ± 0.2) A) − 0.01 mean_alive H(π_θ),   ρ = π_θ(a|o) / π_old(a|o),

and the critic an Adam step of its own on value_coef · mean max(huber(R̂ − V), huber(R̂ −
V_clip)), R̂ the normalised returns (ValueNorm updated on the minibatch's first), V_clip the
collecting value ± 0.2, Huber δ 10, every agent's transition included (a dead agent's value
reads its death-masked input, as in the paper's SMAC runs).

Networks (both): a LayerNorm of the input, hidden layers of 64 with ReLU and LayerNorm,
orthogonal weights (gain √2; the policy's output 0.01), as the reference's MLP.

Departures, all deliberate: feed-forward networks (the reference's default is recurrent: a GRU; its
`use_recurrent_policy False` is this); the observation's body-frame features (`egocentric`), as
every algorithm here; the agent-specific global state is this game's analogue of the reference's
SMAC form (every UAV's features relative to the agent, its own observation and index); the episode
clock in the value (with `clock` on; off by default it reads 0); the time limit ends the return
(the reference's default too), and an agent's return ends where it is caught (the reference's runs
to the episode's end, the steps after death masked out of the losses); one summed log-probability
per agent (the reference's Box path copies it into every action dimension, scaling the policy loss
by the action size); the trainer's self-play and exploring starts.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Literal, NamedTuple

import chex
import distrax
import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxswarm.algos import common, networks, onpolicy
from jaxswarm.algos.base import CRITIC_LOSS, Q_MEAN, TARGET_MEAN, Algorithm, TeamBatch, check_config
from jaxswarm.algos.common import ACTION_DIM
from jaxswarm.env import GLOBAL_DIM

VALUE_NORM_BETA, VALUE_NORM_EPS = 0.99999, 1e-5  # on-policy's ValueNorm


@dataclasses.dataclass(frozen=True)
class MAPPOConfig(onpolicy.OnPolicyConfig):
    """MAPPO: the on-policy hyper-parameters (`critic_hidden` the value network's) at the
    reference's defaults, then its own.

    Attributes:
        num_epochs: passes over each collection phase's trajectories.
        num_minibatches: minibatches per pass (of the phase's env steps).
        actor_lr: Adam learning rate of the policy.
        critic_lr: Adam learning rate of the value function.
        adam_eps: ε of both Adams.
        clip_eps: ε of the clipped objective, and the value's clip.
        value_coef: weight of the value loss.
        huber_delta: δ of the Huber value loss.
        value_norm: normalise the value's targets by a running mean and variance.
        log_std_init: initial log σ of the policy's Gaussian.
        value_input: what the value reads: "agent_state" (MAPPO) or "obs" (IPPO).
        reward: "agent" (each agent's own, as the reference's per-agent buffer) or "team".
    """

    gamma: float = 0.99
    critic_hidden: tuple[int, ...] = (64, 64)
    entropy_coef: float = 0.01
    num_epochs: int = 15
    num_minibatches: int = 1
    actor_lr: float = 5e-4
    critic_lr: float = 5e-4
    adam_eps: float = 1e-5
    clip_eps: float = 0.2
    value_coef: float = 1.0
    huber_delta: float = 10.0
    value_norm: bool = True
    log_std_init: float = 0.0
    value_input: Literal["agent_state", "obs"] = "agent_state"
    reward: Literal["team", "agent"] = "agent"

    section = "mappo"

    def __post_init__(self):
        checks = [
            (self.num_epochs >= 1, "num_epochs must be >= 1"),
            (self.num_minibatches >= 1, "num_minibatches must be >= 1"),
            (self.actor_lr > 0, "actor_lr must be > 0"),
            (self.critic_lr > 0, "critic_lr must be > 0"),
            (self.adam_eps > 0, "adam_eps must be > 0"),
            (self.clip_eps > 0, "clip_eps must be > 0"),
            (self.value_coef >= 0, "value_coef must be >= 0"),
            (self.huber_delta > 0, "huber_delta must be > 0"),
        ]
        check_config(self, self.section, checks + self.shared_checks())

    def build(self, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
        return make_mappo(self, obs_dim, state_dim, team_size)

    def run_checks(self, env_steps_per_phase: int, max_steps: int) -> list[tuple[bool, str]]:
        """A phase's env steps are cut into `num_minibatches` minibatches."""
        del max_steps
        return [
            (
                self.num_minibatches <= env_steps_per_phase,
                "num_minibatches must be <= the env steps of one collection phase, "
                f"collect.num_envs * rollout_len = {env_steps_per_phase}",
            )
        ]


@dataclasses.dataclass(frozen=True)
class IPPOConfig(MAPPOConfig):
    """IPPO: MAPPO with the value on the agent's own observation (and the episode clock)."""

    value_input: Literal["agent_state", "obs"] = "obs"

    section = "ippo"


@struct.dataclass
class ValueNorm:
    """The running statistics of the value's targets (on-policy's `ValueNorm`)."""

    mean: chex.Array  # f32[] debiased by `debias`
    mean_sq: chex.Array
    debias: chex.Array


@struct.dataclass
class MAPPOState:
    actor: Any  # {"mean": network, "log_std": f32[2]}
    critic: Any
    actor_opt: Any
    critic_opt: Any
    value_norm: ValueNorm


def norm_stats(vn: ValueNorm) -> tuple[chex.Array, chex.Array]:
    """(mean, variance) of the debiased running statistics (variance at least 1e-2)."""
    debias = jnp.maximum(vn.debias, VALUE_NORM_EPS)
    mean = vn.mean / debias
    return mean, jnp.maximum(vn.mean_sq / debias - mean**2, 1e-2)


def norm_update(vn: ValueNorm, x: chex.Array) -> ValueNorm:
    """The statistics after a batch x of targets."""
    w = VALUE_NORM_BETA
    return ValueNorm(
        w * vn.mean + (1 - w) * jnp.mean(x),
        w * vn.mean_sq + (1 - w) * jnp.mean(x**2),
        w * vn.debias + (1 - w),
    )


def huber(error: chex.Array, delta: float) -> chex.Array:
    """e²/2 within ±δ, δ(|e| − δ/2) beyond."""
    a = jnp.abs(error)
    return jnp.where(a <= delta, 0.5 * error**2, delta * (a - 0.5 * delta))


def agent_state(state: chex.Array, n: int) -> chex.Array:
    """f32[..., N, S]: the team-centric global state f32[..., S] of every UAV's rows [x, y,
    sin ψ, cos ψ, v, φ, alive], re-centred on each of the camp's N agents (rows first): every
    alive UAV's position relative to agent i, in the team's frame."""
    rows = state.reshape(state.shape[:-1] + (-1, GLOBAL_DIM))  # [..., n_all, 7]
    own = rows[..., :n, None, :2]  # [..., i, 1, 2]
    alive = rows[..., None, :, 6:7]  # [..., 1, j, 1]
    offset = jnp.concatenate([own, jnp.zeros(own.shape[:-1] + (GLOBAL_DIM - 2,))], -1)
    centred = (rows[..., None, :, :] - offset) * alive  # [..., i, j, 7]
    return centred.reshape(centred.shape[:-2] + (-1,))


def value_inputs(features, batch_state, obs, clock, alive, value_input: str) -> chex.Array:
    """f32[..., N, ·]: what agent i's value reads, death-masked: [agent_state, o_i, one-hot i,
    τ] or [o_i, τ] (IPPO), zeros but for the index and the clock where agent i is not alive."""
    n = alive.shape[-1]
    feats = features(obs)
    if value_input == "obs":
        return networks.with_clock(jnp.where(alive[..., None], feats, 0.0), clock)
    x = jnp.concatenate([agent_state(batch_state, n), feats], axis=-1)
    x = jnp.where(alive[..., None], x, 0.0)
    ids = jnp.broadcast_to(jnp.eye(n), x.shape[:-1] + (n,))
    return networks.with_clock(jnp.concatenate([x, ids], -1), clock)


def clipped_objective(
    log_prob: chex.Array, old_log_prob: chex.Array, advantage: chex.Array, eps: float
) -> chex.Array:
    """PPO's per-sample surrogate min(ρ A, clip(ρ, 1 − ε, 1 + ε) A), ρ = exp(log π − log π_old)."""
    ratio = jnp.exp(log_prob - old_log_prob)
    return jnp.minimum(ratio * advantage, jnp.clip(ratio, 1.0 - eps, 1.0 + eps) * advantage)


def phase_data(pi, value, state: MAPPOState, batch: TeamBatch, config) -> dict[str, chex.Array]:
    """What the epochs learn from, per transition of the trajectories [T, E] (flattened to
    [T·E]): the value's inputs, actions and alive flags, π_old's log-probabilities, the
    collecting value's (normalised) outputs, the GAE advantages (normalised over the phase's
    alive agents) and the λ-returns. pi(actor, obs) -> distribution; value(critic, batch,
    next) -> (inputs, V normalised) at the step or the next one."""
    mean, var = norm_stats(state.value_norm)
    denorm = lambda v: v * jnp.sqrt(var) + mean if config.value_norm else v
    x, v_norm = value(state.critic, batch, False)
    _, v_next = value(state.critic, batch, True)
    reward, ends = onpolicy.rewards(config.reward, batch)
    advantage, returns = onpolicy.gae(
        reward, denorm(v_norm), denorm(v_next), ends, ends, config.gamma, config.gae_lambda
    )
    a_mean = common.masked_mean(advantage, batch.alive)
    a_std = jnp.sqrt(common.masked_mean((advantage - a_mean) ** 2, batch.alive))
    data = {
        "obs": batch.obs,
        "value_in": x,
        "actions": batch.actions,
        "alive": batch.alive,
        "old_log_prob": pi(state.actor, batch.obs).log_prob(batch.actions),
        "old_value": v_norm,
        "advantage": (advantage - a_mean) / (a_std + 1e-5),
        "returns": returns,
    }
    return onpolicy.flatten(jax.lax.stop_gradient(data))


def actor_loss(pi, actor, data: dict[str, chex.Array], config):
    """(−mean_alive surrogate − c_H mean_alive entropy, (entropy, clip fraction)) of a
    minibatch of `phase_data`."""
    dist = pi(actor, data["obs"])
    log_prob = dist.log_prob(data["actions"])
    surrogate = clipped_objective(
        log_prob, data["old_log_prob"], data["advantage"], config.clip_eps
    )
    entropy = common.masked_mean(dist.entropy(), data["alive"])
    loss = -common.masked_mean(surrogate, data["alive"]) - config.entropy_coef * entropy
    ratio = jnp.exp(log_prob - data["old_log_prob"])
    clipped = common.masked_mean(jnp.abs(ratio - 1.0) > config.clip_eps, data["alive"])
    return loss, (entropy, clipped)


def critic_loss(v: chex.Array, data: dict[str, chex.Array], targets: chex.Array, config):
    """value_coef · mean max(huber(R̂ − V), huber(R̂ − V_clip)) over every agent's transition,
    V f32[M, N] the value's (normalised) outputs, R̂ the (normalised) targets."""
    old = data["old_value"]
    clipped = old + jnp.clip(v - old, -config.clip_eps, config.clip_eps)
    loss = jnp.maximum(
        huber(targets - v, config.huber_delta), huber(targets - clipped, config.huber_delta)
    )
    return config.value_coef * jnp.mean(loss)


class Networks(NamedTuple):
    """MAPPO's networks as pure functions: init(key) -> (actor, critic) params; pi(actor, obs
    f32[..., obs_dim]) -> the policy's Gaussian; mean(actor, obs) -> its mean; v(critic, x)
    -> V normalised f32[...] of value inputs x (`value_inputs`); value(critic, batch, next) ->
    (inputs, V) at the step of a TeamBatch (or the next one)."""

    init: Callable[[chex.PRNGKey], tuple[Any, Any]]
    pi: Callable[[Any, chex.Array], distrax.Distribution]
    mean: Callable[[Any, chex.Array], chex.Array]
    v: Callable[[Any, chex.Array], chex.Array]
    value: Callable[[Any, TeamBatch, bool], tuple[chex.Array, chex.Array]]


def mappo_networks(config: MAPPOConfig, obs_dim: int, state_dim: int, team_size: int) -> Networks:
    """The policy and value networks of `config` (`networks.NormMLP`s)."""
    n = team_size
    features, obs_width = networks.obs_features(obs_dim, config.egocentric)
    value_width = obs_width + 1
    if config.value_input == "agent_state":
        value_width += state_dim + n

    def make(key: chex.PRNGKey):
        key_actor, key_critic = jax.random.split(key)
        sizes = [obs_width, *config.actor_hidden, ACTION_DIM]
        actor = networks.NormMLP(sizes, rngs=networks.Rngs(key_actor), out_gain=0.01)
        sizes = [value_width, *config.critic_hidden, 1]
        critic = networks.NormMLP(sizes, rngs=networks.Rngs(key_critic))
        return networks.split(actor), networks.split(critic)

    (actor_def, _), (critic_def, _) = make(jax.random.key(0))

    def init(key):
        (_, actor), (_, critic) = make(key)
        log_std = jnp.full(ACTION_DIM, config.log_std_init, jnp.float32)
        return {"mean": actor, "log_std": log_std}, critic

    def mean(actor, obs):
        return networks.merge(actor_def, actor["mean"])(features(obs))

    def pi(actor, obs) -> distrax.Distribution:
        mu = mean(actor, obs)
        return distrax.MultivariateNormalDiag(mu, jnp.exp(actor["log_std"]) * jnp.ones_like(mu))

    def v(critic, x):
        return networks.merge(critic_def, critic)(x)[..., 0]

    def value(critic, batch: TeamBatch, next_: bool):
        if next_:
            args = (batch.next_state, batch.next_obs, batch.next_clock, batch.next_alive)
        else:
            args = (batch.state, batch.obs, batch.clock, batch.alive)
        x = value_inputs(features, *args, config.value_input)
        return x, v(critic, x)

    return Networks(init, pi, mean, v, value)


def make_mappo(config: MAPPOConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """MAPPO (or IPPO) for camps of `team_size` agents with observations f32[obs_dim] and
    flattened team-centric global states f32[state_dim]."""
    nets = mappo_networks(config, obs_dim, state_dim, team_size)
    adam = lambda lr: optax.chain(
        optax.clip_by_global_norm(config.grad_clip), optax.adam(lr, eps=config.adam_eps)
    )
    actor_tx, critic_tx = adam(config.actor_lr), adam(config.critic_lr)

    def init(key: chex.PRNGKey) -> MAPPOState:
        actor, critic = nets.init(key)
        zero = jnp.zeros((), jnp.float32)
        vn = ValueNorm(zero, zero, zero)
        return MAPPOState(actor, critic, actor_tx.init(actor), critic_tx.init(critic), vn)

    def policy(actor, obs: chex.Array, key: chex.PRNGKey) -> chex.Array:
        del key
        return jnp.clip(nets.mean(actor, obs), -1.0, 1.0)

    def act(actor, obs: chex.Array, key: chex.PRNGKey, progress: chex.Array):
        del progress
        return nets.pi(actor, obs).sample(seed=key)

    def step(state: MAPPOState, data):
        if config.value_norm:
            vn = norm_update(state.value_norm, data["returns"])
            mean, var = norm_stats(vn)
            targets = (data["returns"] - mean) / jnp.sqrt(var)
        else:
            vn, targets = state.value_norm, data["returns"]
        bound = lambda actor: actor_loss(nets.pi, actor, data, config)
        (loss_a, (entropy, clipped)), grads = jax.value_and_grad(bound, has_aux=True)(state.actor)
        actor, actor_opt = common.apply(actor_tx, grads, state.actor_opt, state.actor)

        def bound(critic):
            v = nets.v(critic, data["value_in"])
            return critic_loss(v, data, targets, config), v

        (loss_v, v), grads = jax.value_and_grad(bound, has_aux=True)(state.critic)
        critic, critic_opt = common.apply(critic_tx, grads, state.critic_opt, state.critic)
        mean, var = norm_stats(vn)
        v_raw = v * jnp.sqrt(var) + mean if config.value_norm else v
        metrics = {
            "actor_loss": loss_a,
            CRITIC_LOSS: loss_v,
            "entropy": entropy,
            "clip_fraction": clipped,
            Q_MEAN: common.masked_mean(v_raw, data["alive"]),
            TARGET_MEAN: common.masked_mean(data["returns"], data["alive"]),
        }
        return MAPPOState(actor, critic, actor_opt, critic_opt, vn), metrics

    def update(state: MAPPOState, batch: TeamBatch, key: chex.PRNGKey, progress):
        del progress
        data = phase_data(nets.pi, nets.value, state, batch, config)
        state, metrics = onpolicy.minibatch_epochs(
            key, data, config.num_epochs, config.num_minibatches, step, state
        )
        return state, metrics, None

    return Algorithm(init, act, update, policy, lambda state: state.actor, on_policy=True)
