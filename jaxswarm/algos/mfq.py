"""MFQ: mean-field Q-learning (Yang et al. 2018) on the discrete action grid (docs/model.md §2.5).

Each agent's Q_φ(o_i, ·, ā_{-i}, τ) over the nine grid actions takes ā_{-i} f32[9], the mean
one-hot action of its alive teammates, and the episode clock τ (one network shared by every
agent of both camps), and is learnt from the agent's own reward:

    y_i = r_i + γ (1 − terminated) alive′_i Σ_a π̄(a | o′_i) Q_φ̄(o′_i, a, ā′_{-i}, τ′),

π̄ the Boltzmann policy softmax(Q_φ̄ / temperature) and ā′_{-i} the mean of the alive
teammates' next Boltzmann policies given the step's mean field. The clock enters as a term
that does not depend on the action, Q = A_φ(o_i, a, ā_{-i}) + b_φ(o_i, ā_{-i}, τ), so the
policies (softmax and argmax over a, of A alone) read observations only. The policy is
Boltzmann in `act` and greedy in `policy`; both get each agent's ā_{-i} from the teammates'
Boltzmann policies at the uniform mean field (a policy sees observations only, so it averages
every teammate, alive or not).

Reference: Yang et al. 2018, "Mean Field Multi-Agent Reinforcement Learning"; code mlii/mfrl
(examples/battle_model/algo/q_learning.py, base.py). Departures, all deliberate: the paper's target
(the Boltzmann expectation above), where mfrl's code takes a double-DQN target; the mean field of
the alive teammates' actions at the same step, without agent i (mfrl: the whole team's previous-step
one-hot mean, the same for every agent); Boltzmann acting at temperature 0.1 (mfrl's code acts
greedily: its temperature is fixed when its graph is built); the clock term (with `clock` on; off by
default it reads 0); transitions of agents removed in the step kept, with no future (mfrl masks them
out); the observation's body-frame features and an MLP in place of MAgent's convolutional view;
mfrl's lr 1e-4, batch 64 and buffer 80k against the shared trainer's 5e-4, 64 and 500k.

The losses are module-level functions of the network `q_values(params, obs f32[..., N,
obs_dim], mean_field f32[..., N, 9], clock f32[...] or None) -> f32[..., N, 9]` (None: A alone,
what the policies read).
"""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp

from jaxswarm.algos import common, discrete, networks
from jaxswarm.algos.base import CRITIC_LOSS, Q_MEAN, TARGET_MEAN, Algorithm, TeamBatch, check_config
from jaxswarm.algos.discrete import NUM_ACTIONS
from jaxswarm.algos.mfac import others_mean


@dataclasses.dataclass(frozen=True)
class MFQConfig(discrete.ValueConfig):
    """MFQ: the value-based hyper-parameters, then its own.

    Attributes:
        temperature: of the Boltzmann policy softmax(Q / temperature), in acting and in the
            target's expected value.
    """

    temperature: float = 0.1

    def __post_init__(self):
        checks = [(self.temperature > 0, "temperature must be > 0")]
        check_config(self, "mfq", checks + self.shared_checks())

    def build(self, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
        return make_mfq(self, obs_dim, state_dim, team_size)


def boltzmann(q: chex.Array, temperature: float) -> chex.Array:
    """softmax(q / temperature) over the nine actions."""
    return jax.nn.softmax(q / temperature, axis=-1)


def buffer_mean_field(batch: TeamBatch) -> chex.Array:
    """ā_{-i} f32[B, N, 9]: the mean one-hot buffer action of each agent's alive teammates."""
    index = discrete.to_index(batch.actions)
    return others_mean(jax.nn.one_hot(index, NUM_ACTIONS), batch.alive)


def targets(q_values, target, batch: TeamBatch, gamma: float, temperature: float):
    """y f32[B, N]: y_i = r_i + γ (1 − terminated) alive′_i Σ_a π̄(a|o′_i) Q̄(o′_i, a, ā′_{-i}),
    π̄ Boltzmann of the target network and ā′_{-i} the mean of the alive teammates' next
    Boltzmann policies given the step's mean field."""
    now = buffer_mean_field(batch)
    teammates_next = boltzmann(q_values(target, batch.next_obs, now), temperature)
    mean_next = others_mean(teammates_next, batch.next_alive)
    q_next = q_values(target, batch.next_obs, mean_next, batch.next_clock)
    v_next = jnp.sum(boltzmann(q_next, temperature) * q_next, axis=-1)
    keep = (1.0 - batch.terminated)[:, None] * batch.next_alive
    return jax.lax.stop_gradient(batch.agent_reward + gamma * keep * v_next)


def loss(q_values, params, batch: TeamBatch, y: chex.Array) -> tuple[chex.Array, chex.Array]:
    """(Σ_{b,i} w_b alive_i (Q(o_i, a_i, ā_{-i}) − y_i)² / N_alive, Q f32[B, N]) on the
    buffer's grid actions."""
    alive = batch.alive.astype(jnp.float32)
    index = discrete.to_index(batch.actions)
    q_all = q_values(params, batch.obs, buffer_mean_field(batch), batch.clock)
    q = discrete.taken(q_all, index)
    weights = batch.weights[:, None] * alive
    return jnp.sum(weights * (q - y) ** 2) / jnp.maximum(jnp.sum(alive), 1.0), q


def make_mfq(config: MFQConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """MFQ for camps of `team_size` agents with observations f32[obs_dim] (the global state
    is not used: every value is an agent's own)."""
    del state_dim, team_size
    features, width = networks.obs_features(obs_dim, config.egocentric)

    def make(key: chex.PRNGKey):
        rngs = networks.Rngs(key)
        a = networks.MLP([width + NUM_ACTIONS, *config.hidden, NUM_ACTIONS], rngs=rngs)
        b = networks.MLP([width + NUM_ACTIONS + 1, *config.hidden, 1], rngs=rngs)
        return networks.split(a), networks.split(b)

    (a_def, _), (b_def, _) = make(jax.random.key(0))
    tx = common.adam(config.lr, config.grad_clip)

    def q_values(params, obs, mean_field, clock=None):
        """A_φ(o, ·, ā) f32[..., 9] for ā f32[..., 9], plus b_φ(o, ā, τ) with a clock."""
        x = jnp.concatenate([features(obs), mean_field], axis=-1)
        a = networks.merge(a_def, params["a"])(x)
        if clock is None:
            return a
        return a + networks.merge(b_def, params["b"])(networks.with_clock(x, clock))

    def acting_q(params, obs):
        """Q at each agent's ā_{-i}: the mean of its teammates' Boltzmann policies at the
        uniform mean field."""
        uniform = jnp.full(obs.shape[:-1] + (NUM_ACTIONS,), 1.0 / NUM_ACTIONS)
        everyone = jnp.ones(obs.shape[:-1], bool)
        teammates = boltzmann(q_values(params, obs, uniform), config.temperature)
        return q_values(params, obs, others_mean(teammates, everyone))

    def init(key: chex.PRNGKey) -> discrete.ValueState:
        (_, a), (_, b) = make(key)
        return discrete.init_state({"a": a, "b": b}, tx)

    def policy(params, obs: chex.Array, key: chex.PRNGKey) -> chex.Array:
        del key
        return discrete.to_action(jnp.argmax(acting_q(params, obs), axis=-1))

    def act(params, obs: chex.Array, key: chex.PRNGKey, progress: chex.Array) -> chex.Array:
        del progress
        logits = acting_q(params, obs) / config.temperature
        return discrete.to_action(jax.random.categorical(key, logits))

    def update(state: discrete.ValueState, batch: TeamBatch, key: chex.PRNGKey, progress):
        del key, progress
        y = targets(q_values, state.target, batch, config.gamma, config.temperature)
        bound = lambda params: loss(q_values, params, batch, y)
        state, loss_q, q = discrete.value_step(tx, state, bound, config.tau)
        metrics = {
            CRITIC_LOSS: loss_q,
            Q_MEAN: common.masked_mean(q, batch.alive),
            TARGET_MEAN: common.masked_mean(y, batch.alive),
        }
        return state, metrics, common.per_transition(q - y, batch.alive)

    return Algorithm(init, act, update, policy, lambda state: state.params, discrete.random_act)
