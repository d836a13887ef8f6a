"""QMIX (Rashid et al. 2018) on the discrete action grid (docs/model.md §2.5).

Each agent's Q_θ(o_i, ·) over the nine grid actions (one network shared by every agent of both
camps) is mixed into the team's

    Q_tot(s, τ, a) = w₂ᵀ elu(W₁ᵀ q + b₁) + b₂,   q_i = alive_i Q_θ(o_i, a_i),

W₁, b₁, w₂ and b₂ hypernetworks on the team-centric global state s and the episode clock τ,
W₁ and w₂ through absolute values, so that ∂Q_tot/∂q_i ≥ 0 and each agent's greedy action is
the team's (`networks.QMixer`). The TD target of the team reward is

    y = R + γ (1 − terminated) Q̄_tot(s′, τ′, q̄′),   q̄′_i = alive′_i Q_θ̄(o′_i, argmax_a Q_θ(o′_i, a))

(double Q-learning: the online network picks, the target network values). Agents act
ε-greedily, ε annealed linearly from `epsilon_start` to `epsilon_end` over the first
`epsilon_anneal` of the run.

Reference: Rashid et al. 2018, "QMIX: Monotonic Value Function Factorisation for Deep
Multi-Agent Reinforcement Learning"; code oxwhirl/pymarl (learners/q_learner.py,
modules/mixers/qmix.py) and uoe-agents/epymarl. The mixer is pymarl's (embed 32, two-layer
hypernetworks of 64 for W₁ and w₂, a linear b₁, a V(s) head for b₂). Departures, all deliberate:
a feed-forward agent network on the observation (its body-frame features) without the last
action or the agent id (pymarl's agent is a GRU on observation, last action and id; EPyMARL's
default is feed-forward without the last action); the mixer also reads the episode clock with
`clock` on (off by default it reads 0; the agents' utilities stay observation-only, so the
greedy policy needs no clock); Adam (EPyMARL) where pymarl uses RMSprop; Polyak targets (τ 0.005
an update) where pymarl copies them every 200 episodes; replayed team transitions where pymarl
replays batches of 32 whole episodes; ε annealed over 30% of the run where pymarl anneals it
over its first 50k env steps; γ 0.95 (pymarl: 0.99); the q_i of UAVs not alive zeroed (SMAC's
dead agents can only take the no-op).

The losses are module-level functions of the agent network `q_values(agent params, obs
f32[..., obs_dim]) -> f32[..., 9]` and the mixer `mix(mixer params, q f32[B, N], state f32[B,
S + 1]) -> f32[B]` of the state and the clock (`networks.with_clock`), over params {"agent",
"mixer"}.
"""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp

from jaxswarm.algos import common, discrete, networks
from jaxswarm.algos.base import CRITIC_LOSS, Q_MEAN, TARGET_MEAN, Algorithm, TeamBatch, check_config
from jaxswarm.algos.discrete import NUM_ACTIONS


@dataclasses.dataclass(frozen=True)
class QMIXConfig(discrete.ValueConfig):
    """QMIX: the value-based hyper-parameters, then its own.

    Attributes:
        mixer_embed: width E of the mixing network.
        hyper_hidden: hidden width of the hypernetworks that make W₁ and w₂.
        epsilon_start: ε of the ε-greedy exploration at the start of the run, annealed
            linearly...
        epsilon_end: ...to this value...
        epsilon_anneal: ...over this fraction of the run's env steps.
    """

    mixer_embed: int = 32
    hyper_hidden: int = 64
    epsilon_start: float = 1.0
    epsilon_end: float = 0.05
    epsilon_anneal: float = 0.3

    def __post_init__(self):
        checks = [
            (self.mixer_embed >= 1, "mixer_embed must be >= 1"),
            (self.hyper_hidden >= 1, "hyper_hidden must be >= 1"),
            (0.0 <= self.epsilon_end <= 1.0, "epsilon_end must be in [0, 1]"),
            (
                self.epsilon_end <= self.epsilon_start <= 1.0,
                "epsilon_start must be in [epsilon_end, 1]",
            ),
            (0.0 < self.epsilon_anneal <= 1.0, "epsilon_anneal must be in (0, 1]"),
        ]
        check_config(self, "qmix", checks + self.shared_checks())

    def build(self, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
        return make_qmix(self, obs_dim, state_dim, team_size)

    def epsilon(self, progress: chex.Array) -> chex.Array:
        """ε at `progress` in [0, 1] of the run."""
        done = jnp.minimum(progress / self.epsilon_anneal, 1.0)
        return self.epsilon_start + (self.epsilon_end - self.epsilon_start) * done


def targets(q_values, mix, params, target, batch: TeamBatch, gamma: float) -> chex.Array:
    """y f32[B] = R + γ (1 − terminated) Q̄_tot(s′, q̄′), q̄′_i = alive′_i Q_θ̄(o′_i, argmax_a
    Q_θ(o′_i, a)): the online network picks, the target network (`target`) values."""
    pick = jnp.argmax(q_values(params["agent"], batch.next_obs), axis=-1)
    q_next = discrete.taken(q_values(target["agent"], batch.next_obs), pick)
    q_next = jnp.where(batch.next_alive, q_next, 0.0)
    q_tot_next = mix(
        target["mixer"], q_next, networks.with_clock(batch.next_state, batch.next_clock)
    )
    y = batch.reward + gamma * (1.0 - batch.terminated) * q_tot_next
    return jax.lax.stop_gradient(y)


def loss(q_values, mix, params, batch: TeamBatch, y: chex.Array) -> tuple[chex.Array, chex.Array]:
    """(the importance-weighted mean of (Q_tot(s, a) − y)², Q_tot f32[B]) on the buffer's grid
    actions, the q_i of UAVs not alive zeroed."""
    index = discrete.to_index(batch.actions)
    q = discrete.taken(q_values(params["agent"], batch.obs), index)
    state = networks.with_clock(batch.state, batch.clock)
    q_tot = mix(params["mixer"], jnp.where(batch.alive, q, 0.0), state)
    return jnp.mean(batch.weights * (q_tot - y) ** 2), q_tot


def make_qmix(config: QMIXConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """QMIX for camps of `team_size` agents with observations f32[obs_dim] and flattened
    team-centric global states f32[state_dim]."""

    def make(key: chex.PRNGKey):
        rngs = networks.Rngs(key)
        agent = networks.Actor(
            obs_dim, config.hidden, NUM_ACTIONS, rngs=rngs, egocentric=config.egocentric
        )
        mixer = networks.QMixer(
            state_dim + 1, team_size, config.mixer_embed, config.hyper_hidden, rngs=rngs
        )
        return networks.split(agent), networks.split(mixer)

    (agent_def, _), (mixer_def, _) = make(jax.random.key(0))
    tx = common.adam(config.lr, config.grad_clip)
    q_values = lambda agent, obs: networks.merge(agent_def, agent)(obs)
    mix = lambda mixer, q, state: networks.merge(mixer_def, mixer)(q, state)

    def init(key: chex.PRNGKey) -> discrete.ValueState:
        (_, agent), (_, mixer) = make(key)
        return discrete.init_state({"agent": agent, "mixer": mixer}, tx)

    def policy(agent, obs: chex.Array, key: chex.PRNGKey) -> chex.Array:
        del key
        return discrete.to_action(jnp.argmax(q_values(agent, obs), axis=-1))

    def act(agent, obs: chex.Array, key: chex.PRNGKey, progress: chex.Array) -> chex.Array:
        index = discrete.epsilon_greedy(key, q_values(agent, obs), config.epsilon(progress))
        return discrete.to_action(index)

    def update(state: discrete.ValueState, batch: TeamBatch, key: chex.PRNGKey, progress):
        del key, progress
        y = targets(q_values, mix, state.params, state.target, batch, config.gamma)
        bound = lambda params: loss(q_values, mix, params, batch, y)
        state, loss_q, q_tot = discrete.value_step(tx, state, bound, config.tau)
        metrics = {CRITIC_LOSS: loss_q, Q_MEAN: jnp.mean(q_tot), TARGET_MEAN: jnp.mean(y)}
        return state, metrics, jnp.abs(q_tot - y)

    return Algorithm(
        init, act, update, policy, lambda state: state.params["agent"], discrete.random_act
    )
