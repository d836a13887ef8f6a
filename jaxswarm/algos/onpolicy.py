"""What the on-policy algorithms share (COMA, MAPPO, IPPO): whole-episode collection phases,
returns along the learner's trajectories (GAE), shuffled minibatch epochs, and the masked
statistics they take over alive agents.

An on-policy update gets the learner's trajectories of one collection phase, time-major
TeamBatch [T, E, ...] (`jaxswarm.algos.base`): T steps of E envs, the policy that collected
them being the one the update starts from. A phase is at least one episode long (`rollout_len`
0: `max_steps` steps) and the envs' episode clocks are staggered (`jaxswarm.training.train`),
so every update sees every phase of the game, from the approach to the outcome.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Literal

import chex
import jax
import jax.numpy as jnp

from jaxswarm.algos.base import AlgorithmConfig, TeamBatch


@dataclasses.dataclass(frozen=True)
class OnPolicyConfig(AlgorithmConfig):
    """Hyper-parameters the on-policy algorithms share (each sets its own defaults).

    Attributes:
        gamma: discount.
        gae_lambda: λ of the returns along the trajectories.
        grad_clip: global-norm clip of each gradient.
        actor_hidden: widths of the policy network's hidden layers.
        critic_hidden: widths of the critic's (value function's) hidden layers.
        egocentric: the policy and the critic's observation input read `body_frame(o)`.
        entropy_coef: weight of the policy's entropy in its objective.
        reward: what the returns follow: "team", the camp's reward shared by its agents, or
            "agent", each agent's own (`rewards`).
        rollout_len: steps per env of a collection phase, one update each (0: one episode,
            `env.max_steps`); it replaces `collect.rollout_len`.
    """

    gamma: float = 0.95
    gae_lambda: float = 0.95
    grad_clip: float = 10.0
    actor_hidden: tuple[int, ...] = (64, 64)
    critic_hidden: tuple[int, ...] = (128, 128)
    egocentric: bool = True
    entropy_coef: float = 0.0
    reward: Literal["team", "agent"] = "team"
    rollout_len: int = 0

    def shared_checks(self) -> list[tuple[bool, str]]:
        """The (ok, message) checks of these fields, for a subclass's `check_config`."""
        return [
            (0.0 <= self.gamma < 1.0, "gamma must be in [0, 1)"),
            (0.0 <= self.gae_lambda <= 1.0, "gae_lambda must be in [0, 1]"),
            (self.grad_clip > 0, "grad_clip must be > 0"),
            (min(self.actor_hidden, default=0) >= 1, "actor_hidden must be positive widths"),
            (min(self.critic_hidden, default=0) >= 1, "critic_hidden must be positive widths"),
            (self.entropy_coef >= 0, "entropy_coef must be >= 0"),
            (self.rollout_len >= 0, "rollout_len must be >= 0 (0: one episode)"),
        ]

    def rollout_steps(self, collect_rollout_len: int, max_steps: int) -> int:
        del collect_rollout_len
        return self.rollout_len or max_steps


def _like(x: chex.Array, ref: chex.Array) -> chex.Array:
    """x f32[T, E] with trailing unit axes to broadcast against ref f32[T, E, ...]."""
    return x.reshape(x.shape + (1,) * (ref.ndim - x.ndim))


def gae(
    reward: chex.Array,
    value: chex.Array,
    next_value: chex.Array,
    terminated: chex.Array,
    done: chex.Array,
    gamma: float,
    lam: float,
) -> tuple[chex.Array, chex.Array]:
    """Generalised advantage estimation (Schulman et al. 2016) along axis 0 (time):

        δ_t = r_t + γ (1 − terminated_t) V′_t − V_t,
        A_t = δ_t + γ λ (1 − done_t) A_{t+1},   A_T = 0,

    V′_t the value of step t's real next state, terminated_t where step t's return ends (no
    bootstrap from V′_t) and done_t where its episode ends (no advantage carried back across
    it); the phase's last step bootstraps. COMA and MAPPO pass `TeamBatch.terminated` (the
    camp eliminated or the time limit) for both: no return crosses the game's outcome.
    reward, terminated, done f32[T, E]; value, next_value f32[T, E, ...] (e.g. one per
    agent). Returns
    (advantages, λ-returns A + V), both shaped like value.
    """
    reward, terminated, done = (_like(x, value) for x in (reward, terminated, done))
    delta = reward + gamma * (1.0 - terminated) * next_value - value

    def back(later, step):
        delta_t, done_t = step
        advantage = delta_t + gamma * lam * (1.0 - done_t) * later
        return advantage, advantage

    done = jnp.broadcast_to(done, delta.shape)
    _, advantages = jax.lax.scan(back, jnp.zeros_like(delta[0]), (delta, done), reverse=True)
    return advantages, advantages + value


def rewards(reward: Literal["team", "agent"], batch: TeamBatch) -> tuple[chex.Array, chex.Array]:
    """(reward, end) for `gae` along trajectories: "team", the camp's f32[T, E] and its
    episodes' ends; "agent", each agent's own f32[T, E, N], its return ending with the camp's
    episode or where the agent is caught (next_alive false)."""
    if reward == "team":
        return batch.reward, batch.terminated
    caught = 1.0 - batch.next_alive.astype(jnp.float32)
    return batch.agent_reward, jnp.maximum(batch.terminated[..., None], caught)


def flatten(batch: Any) -> Any:
    """[T, E, ...] -> [T·E, ...] on every leaf: trajectories become a set of transitions."""
    return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), batch)


def minibatch_epochs(
    key: chex.PRNGKey,
    data: Any,
    num_epochs: int,
    num_minibatches: int,
    step: Callable[[Any, Any], tuple[Any, dict[str, chex.Array]]],
    carry: Any,
) -> tuple[Any, dict[str, chex.Array]]:
    """`num_epochs` passes over the transitions `data` (a pytree, leading axis M), each
    shuffled and cut into `num_minibatches` (the M mod num_minibatches left over sit out that
    pass); `step(carry, minibatch) -> (carry, metrics)`. Returns (carry, metrics averaged
    over every step)."""
    m = jax.tree.leaves(data)[0].shape[0]
    size = m // num_minibatches

    def epoch(carry, key):
        order = jax.random.permutation(key, m)[: size * num_minibatches]
        cut = lambda x: x[order].reshape((num_minibatches, size) + x.shape[1:])
        return jax.lax.scan(step, carry, jax.tree.map(cut, data))

    carry, metrics = jax.lax.scan(epoch, carry, jax.random.split(key, num_epochs))
    return carry, jax.tree.map(jnp.mean, metrics)
