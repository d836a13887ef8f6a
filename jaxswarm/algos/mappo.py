"""MAPPO (Yu et al. 2022): PPO with a centralised value function, on policy (docs/model.md §2.5).

Each agent samples its continuous action from a squashed Gaussian policy
π_θ(·|o_i) = tanh(N(μ_θ(o_i), diag σ²)), σ a learnt state-independent vector (one network
shared by every agent of both camps); the greedy policy is tanh(μ_θ(o_i)). The value function
V_φ(s, o_i) reads the team-centric global state and the agent's own observation (MAPPO's
agent-specific global state) and values the team reward, or with `reward="agent"` agent i's
own reward (its returns cut where it is caught: `onpolicy.rewards`). Along the learner's
trajectories,

    A, R = GAE(reward, V_φ(s_t, o_i), V_φ(s′_t, o′_i)),   λ = `gae_lambda`

(`onpolicy.gae`; the advantages normalised over the phase's alive agents), and for
`num_epochs` passes of `num_minibatches` minibatches one Adam step descends

    −min(ρ A, clip(ρ, 1 − ε, 1 + ε) A) + c_v (V_φ − R)² − c_H H(π_θ) + c_μ μ_θ²,
    ρ = π_θ(a|o) / π_old(a|o),

π_old the policy that collected the phase, ε `clip_eps`, c_μ `action_l2` on the Gaussian's
pre-tanh mean, averaged over the alive agents. The
entropy of a squashed Gaussian has no closed form; H is its Gaussian's (up to the squashing's
Jacobian, which does not depend on σ).

Two bounds keep the ratio finite. log σ is clipped to `LOG_STD_RANGE`, and log ρ to ±`MAX_LOG_RATIO`
(its gradient is zero beyond, where the clipped objective gives none anyway). Without them a
run of the defaults diverged after 1.6M env steps of 15v15: σ shrank and the policy's means
saturated the tanh, where the env's actions, rounded to ±1 in float32, are read at the edge of
(−1, 1), far from the sample they came from; ρ overflowed.

The losses are module-level functions of the policy `pi(params, obs f32[..., obs_dim]) ->
(distribution, pre-tanh mean)` and the value `value(params, state f32[..., S], obs f32[..., N,
obs_dim]) -> f32[..., N]`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import chex
import jax
import jax.numpy as jnp
from flax import struct

from jaxswarm.algos import common, networks, onpolicy
from jaxswarm.algos.base import CRITIC_LOSS, Q_MEAN, TARGET_MEAN, Algorithm, TeamBatch, check_config
from jaxswarm.algos.common import ACTION_DIM

LOG_STD_RANGE = (-5.0, 1.0)  # bounds of the policy's log σ
MAX_LOG_RATIO = 20.0  # |log ρ| beyond which the clipped objective is flat


@dataclasses.dataclass(frozen=True)
class MAPPOConfig(onpolicy.OnPolicyConfig):
    """MAPPO: the on-policy hyper-parameters (`critic_hidden` the value network's), then its
    own.

    Attributes:
        lr: Adam learning rate of the policy and the value function (one optimiser).
        clip_eps: ε of the clipped objective.
        value_coef: weight c_v of the value loss.
        log_std_init: initial log σ of the policy's Gaussian.
        action_l2: weight of the L2 penalty on the Gaussian's mean (pre-tanh), as the
            deterministic actors' `action_l2`: it keeps the means off the tanh's flat ends.
    """

    grad_clip: float = 0.5
    num_epochs: int = 4
    lr: float = 3e-4
    clip_eps: float = 0.2
    value_coef: float = 0.5
    log_std_init: float = -0.5
    action_l2: float = 1e-3

    def __post_init__(self):
        checks = [
            (self.lr > 0, "lr must be > 0"),
            (self.clip_eps > 0, "clip_eps must be > 0"),
            (self.value_coef >= 0, "value_coef must be >= 0"),
            (self.action_l2 >= 0, "action_l2 must be >= 0"),
        ]
        check_config(self, "mappo", checks + self.shared_checks())

    def build(self, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
        return make_mappo(self, obs_dim, state_dim, team_size)


@struct.dataclass
class MAPPOState:
    params: Any  # {"actor": network, "log_std": f32[2], "value": network}
    opt: Any


def clipped_objective(
    log_prob: chex.Array, old_log_prob: chex.Array, advantage: chex.Array, eps: float
) -> chex.Array:
    """PPO's per-sample surrogate min(ρ A, clip(ρ, 1 − ε, 1 + ε) A), ρ = exp(log π − log π_old)
    with log ρ clipped to ±MAX_LOG_RATIO."""
    ratio = jnp.exp(jnp.clip(log_prob - old_log_prob, -MAX_LOG_RATIO, MAX_LOG_RATIO))
    return jnp.minimum(ratio * advantage, jnp.clip(ratio, 1.0 - eps, 1.0 + eps) * advantage)


def phase_data(pi, value, params, batch: TeamBatch, config) -> dict[str, chex.Array]:
    """What the epochs learn from, per transition of the trajectories [T, E] (flattened to
    [T·E]): observations, states, actions and alive flags, π_old's log-probabilities, the GAE
    advantages (normalised over the phase's alive agents) and the λ-returns."""
    v = value(params["value"], batch.state, batch.obs)
    v_next = value(params["value"], batch.next_state, batch.next_obs)
    reward, terminated, done = onpolicy.rewards(config.reward, batch)
    advantage, returns = onpolicy.gae(
        reward, v, v_next, terminated, done, config.gamma, config.gae_lambda
    )
    mean = common.masked_mean(advantage, batch.alive)
    std = jnp.sqrt(common.masked_mean((advantage - mean) ** 2, batch.alive))
    old = onpolicy.tanh_gaussian_log_prob(pi(params, batch.obs)[0], batch.actions)
    data = {
        "obs": batch.obs,
        "state": batch.state,
        "actions": batch.actions,
        "alive": batch.alive,
        "old_log_prob": old,
        "advantage": (advantage - mean) / (std + 1e-8),
        "returns": returns,
    }
    return onpolicy.flatten(jax.lax.stop_gradient(data))


def loss(pi, value, params, batch: dict[str, chex.Array], config):
    """(total, (policy loss, value loss, entropy, clip fraction, V)) of a minibatch of
    `phase_data`: −min(ρ A, clip(ρ) A) + c_v (V − R)² − c_H H + c_μ mean(μ²), each term's
    mean over alive agents."""
    dist, mean = pi(params, batch["obs"])
    log_prob = onpolicy.tanh_gaussian_log_prob(dist, batch["actions"])
    surrogate = clipped_objective(
        log_prob, batch["old_log_prob"], batch["advantage"], config.clip_eps
    )
    v = value(params["value"], batch["state"], batch["obs"])
    entropy = dist.distribution.entropy()
    alive = batch["alive"]
    terms = (
        -common.masked_mean(surrogate, alive),
        common.masked_mean((v - batch["returns"]) ** 2, alive),
        common.masked_mean(entropy, alive),
    )
    total = terms[0] + config.value_coef * terms[1] - config.entropy_coef * terms[2]
    total = total + config.action_l2 * jnp.mean(mean**2)
    clipped = jnp.abs(jnp.exp(log_prob - batch["old_log_prob"]) - 1.0) > config.clip_eps
    return total, terms + (common.masked_mean(clipped, alive), v)


def make_mappo(config: MAPPOConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """MAPPO for camps of `team_size` agents with observations f32[obs_dim] and flattened
    team-centric global states f32[state_dim]."""
    features, obs_width = networks.obs_features(obs_dim, config.egocentric)

    def make(key: chex.PRNGKey):
        rngs = networks.Rngs(key)
        actor = networks.Actor(
            obs_dim, config.actor_hidden, ACTION_DIM, rngs=rngs, egocentric=config.egocentric
        )
        value = networks.MLP([state_dim + obs_width, *config.critic_hidden, 1], rngs=rngs)
        return networks.split(actor), networks.split(value)

    (actor_def, _), (value_def, _) = make(jax.random.key(0))
    tx = common.adam(config.lr, config.grad_clip)

    def squashed(policy_params, mean):
        return onpolicy.tanh_gaussian(mean, jnp.clip(policy_params["log_std"], *LOG_STD_RANGE))

    def pi(policy_params, obs):
        """(the squashed Gaussian policy, its pre-tanh mean)."""
        mean = networks.merge(actor_def, policy_params["actor"])(obs)
        return squashed(policy_params, mean), mean

    def value(params, state, obs):
        """V(s, o_i) f32[..., N]."""
        states = jnp.broadcast_to(state[..., None, :], obs.shape[:-1] + state.shape[-1:])
        inputs = jnp.concatenate([states, features(obs)], axis=-1)
        return networks.merge(value_def, params)(inputs)[..., 0]

    def init(key: chex.PRNGKey) -> MAPPOState:
        (_, actor), (_, value_params) = make(key)
        log_std = jnp.full(ACTION_DIM, config.log_std_init, jnp.float32)
        params = {"actor": actor, "log_std": log_std, "value": value_params}
        return MAPPOState(params, tx.init(params))

    def policy_params(state: MAPPOState):
        return {"actor": state.params["actor"], "log_std": state.params["log_std"]}

    def policy(policy_params, obs: chex.Array, key: chex.PRNGKey) -> chex.Array:
        del key
        return jnp.tanh(networks.merge(actor_def, policy_params["actor"])(obs))

    def act(policy_params, obs: chex.Array, key: chex.PRNGKey, progress: chex.Array):
        del progress
        return pi(policy_params, obs)[0].sample(seed=key)

    def step(state: MAPPOState, batch):
        bound = lambda params: loss(pi, value, params, batch, config)
        (_, aux), grads = jax.value_and_grad(bound, has_aux=True)(state.params)
        params, opt = common.apply(tx, grads, state.opt, state.params)
        loss_a, loss_v, entropy, clip_fraction, v = aux
        metrics = {
            "actor_loss": loss_a,
            CRITIC_LOSS: loss_v,
            "entropy": entropy,
            "clip_fraction": clip_fraction,
            Q_MEAN: common.masked_mean(v, batch["alive"]),
            TARGET_MEAN: common.masked_mean(batch["returns"], batch["alive"]),
        }
        return MAPPOState(params, opt), metrics

    def update(state: MAPPOState, batch: TeamBatch, key: chex.PRNGKey):
        data = phase_data(pi, value, state.params, batch, config)
        state, metrics = onpolicy.minibatch_epochs(
            key, data, config.num_epochs, config.num_minibatches, step, state
        )
        return state, metrics, None

    return Algorithm(init, act, update, policy, policy_params, on_policy=True)
