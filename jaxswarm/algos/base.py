"""What the trainer needs from an algorithm: a config that builds it, a batch layout, its
data path and six pure functions.

Every algorithm is an `Algorithm` built by its `AlgorithmConfig`. It declares one of two data
paths: off-policy (the default) learns from batches sampled from the run's one replay buffer;
on-policy learns from the learner's own trajectories of each collection phase (the same
vmapped collection, no buffer). The trainer collects the same way for all of them and never
branches on which one it runs.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from collections.abc import Callable
from typing import Any, NamedTuple

import chex
import jax

# What every algorithm's `update` reports (its metrics may hold more): the loss of its critic
# or value function, and the means of that critic's values and of their targets.
CRITIC_LOSS, Q_MEAN, TARGET_MEAN = "critic_loss", "q_mean", "target_mean"
METRICS = (CRITIC_LOSS, Q_MEAN, TARGET_MEAN)


def check_config(config: Any, section: str, checks: list[tuple[bool, str]]) -> None:
    """Raises ValueError "<section>.<field> <rule>, got <value>" for the first failed
    (ok, "<field> <rule>") check of `config`: the `__post_init__` validation of every config
    dataclass. A check's field may be dotted ("replay.buffer_size" in `TrainConfig`); the
    top-level `TrainConfig` passes section "" (its fields are flags of their own).

    Every field is first checked against its type (`check_types`), so a value read from a
    config.json of the wrong type, a NaN or an infinity is refused before the rules run."""
    check_types(config, section)
    for ok, message in checks:
        if not ok:
            field = message.split()[0]
            value = config
            for name in field.split("."):
                value = getattr(value, name)
            raise ValueError(f"{section + '.' if section else ''}{message}, got {value!r}")


INT32 = (-(2**31), 2**31 - 1)  # the range of the run's counters and of JAX's default ints


@functools.cache
def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _type_error(value: Any, kind: Any) -> str | None:
    """What is wrong with `value` as a field of type `kind` (None when nothing is)."""
    if kind is bool:
        return None if isinstance(value, bool) else "must be true or false"
    if kind is int:
        if not isinstance(value, int) or isinstance(value, bool):
            return "must be an integer"
        low, high = INT32
        return None if low <= value <= high else f"must be in [{low}, {high}] (int32)"
    if kind is float:
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            return "must be a number"
        return None if math.isfinite(value) else "must be finite"
    if kind is str:
        return None if isinstance(value, str) else "must be a string"
    if typing.get_origin(kind) is typing.Literal:
        choices = typing.get_args(kind)
        return None if value in choices else f"must be one of {list(choices)}"
    if typing.get_origin(kind) is tuple:
        if not isinstance(value, tuple):
            return "must be a list"
        (item, *_) = typing.get_args(kind)
        errors = [(i, _type_error(x, item)) for i, x in enumerate(value)]
        return next((f"entry {i} {e}" for i, e in errors if e), None)
    return None  # a nested section checks itself


def check_types(config: Any, section: str, cls: type | None = None) -> None:
    """ValueError "<section>.<field> must be finite, got nan" (an integer, a number, a string,
    true or false, one of [...], in the int32 range) for the first field of the dataclass
    `config` (or of the fields of `cls` that the namespace `config` holds) whose value its
    annotation does not admit."""
    for name, kind in _field_types(cls or type(config)).items():
        if not hasattr(config, name):
            continue
        value = getattr(config, name)
        error = _type_error(value, kind)
        if error:
            raise ValueError(f"{section + '.' if section else ''}{name} {error}, got {value!r}")


@dataclasses.dataclass(frozen=True)
class AlgorithmConfig:
    """Base of every algorithm's frozen config dataclass: its fields are the algorithm's own
    hyper-parameters (a section `--NAME.field` of `jaxswarm train`), validated in
    `__post_init__`, and `build` makes the algorithm.

    Attributes:
        clock: the value functions read the episode clock, the fraction of max_steps left
            (`TeamBatch.clock`); off (the default, for every algorithm: SMFMARL learns less
            with it, docs/benchmarks.md "Learning"), that input reads 0. The time limit ends
            the return either way.
    """

    clock: bool = False

    def build(self, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
        """The algorithm for camps of `team_size` agents with observations f32[obs_dim] and
        flattened team-centric global states f32[state_dim]."""
        raise NotImplementedError

    def rollout_steps(self, collect_rollout_len: int, max_steps: int) -> int:
        """Steps per env of a collection phase: the run's `collect.rollout_len` (off policy)
        unless the algorithm sets its own (on policy: whole episodes of `max_steps`)."""
        del max_steps
        return collect_rollout_len

    def run_checks(self, env_steps_per_phase: int, max_steps: int) -> list[tuple[bool, str]]:
        """The (ok, "<field> <rule>") checks of these fields against a run's collection phase
        of `env_steps_per_phase` env steps and its episodes of `max_steps` (`TrainConfig`
        runs them); none by default."""
        del env_steps_per_phase, max_steps
        return []


class TeamBatch(NamedTuple):
    """Team transitions, each in its own camp's frame (B transitions of one camp of N agents).

    Off-policy updates get a batch with one leading axis [B]; on-policy updates get the
    learner's trajectories, time-major [T, E] (T collection steps of E envs), so that
    returns can be computed along the time axis.

    Attributes:
        obs: f32[B, N, obs_dim] the camp's observations; next_obs likewise after the step.
        state: f32[B, S] flattened team-centric global state; next_state likewise.
        actions: f32[B, N, action_dim] the actions the algorithm's `act` returned (the env
            clips them to [-1, 1]).
        alive: bool[B, N] before the step; next_alive after it.
        reward: f32[B] team reward (sum over the camp's agents, times the reward scale).
        agent_reward: f32[B, N] each agent's reward (times the reward scale).
        terminated: f32[B] 1 where the episode ended: a camp was eliminated, or the episode
            reached its last step, where the game pays its outcome (docs/model.md §2.3).
            Either way the return ends there: no bootstrap, and the next transition of a
            trajectory belongs to a new episode.
        clock: f32[B] the episode clock at the step, the fraction of max_steps left (1 at
            the first step); next_clock after it (0 at the last); both 0 where the run's
            `AlgorithmConfig.clock` is off (the default). Every value function reads it.
        weights: f32[B] importance weights (all one without prioritised replay).
        last_actions: on-policy trajectories only (None in replay batches): f32[T, E, N,
            action_dim + 1] the actions the camp's agents took at the step before and a flag
            1 where there is one (all zeros at an episode's first step), as COMA's critic
            reads them.
    """

    obs: chex.Array
    state: chex.Array
    actions: chex.Array
    alive: chex.Array
    reward: chex.Array
    agent_reward: chex.Array
    terminated: chex.Array
    next_obs: chex.Array
    next_state: chex.Array
    next_alive: chex.Array
    clock: chex.Array
    next_clock: chex.Array
    weights: chex.Array
    last_actions: chex.Array | None = None


def uniform_act(key: chex.PRNGKey, shape: tuple[int, ...]) -> chex.Array:
    """f32[*shape, 2]: uniform random continuous actions in [-1, 1]."""
    return jax.random.uniform(key, (*shape, 2), minval=-1.0, maxval=1.0)


class Algorithm(NamedTuple):
    """An algorithm as pure functions over its own state pytree (parameters, targets,
    optimiser states).

    init(key) -> algo_state
    act(policy_params, obs f32[..., N, obs_dim], key, progress) -> actions f32[..., N, 2]: the
        exploring policy at `progress` (f32[], the fraction of the run's env steps done), the
        learner's and the frozen opponents' alike; the algorithm owns its exploration
    update(algo_state, batch: TeamBatch, key, progress) -> (algo_state, metrics dict,
        priorities): off policy, a replay batch [B] and the new priorities f32[B] of its
        items; on policy, the learner's trajectories [T, E] (collected at `progress`) and
        priorities None
    policy(policy_params, obs f32[N, obs_dim], key) -> actions f32[N, 2]: the greedy policy,
        in the same form as the reference policies of `jaxswarm.evaluation.policies`
    policy_params(algo_state) -> policy_params (what an opponent copy or a checkpoint keeps)
    random_act(key, shape) -> actions f32[*shape, 2]: the uniform random policy of the
        algorithm's action space (the warm-up's; continuous by default, the grid for discrete
        algorithms)
    on_policy: the data path: False learns from the replay buffer, True from the learner's
        trajectories of the collection phase just played (the algorithm's own epochs and
        minibatches)
    coalition_value: algorithms with a coalition critic (SMFMARL) only, None otherwise;
        coalition_value(algo_state, obs f32[N, obs_dim], state f32[S], clock f32[], actions
        f32[N, 2]) -> v(member_mask bool[N]) -> f32[]: the learnt value of a coalition of the
        camp at one step, from which `jaxswarm.analysis.credit` estimates each agent's
        Shapley credit
    """

    init: Callable[[chex.PRNGKey], Any]
    act: Callable[[Any, chex.Array, chex.PRNGKey, chex.Array], chex.Array]
    update: Callable[
        [Any, TeamBatch, chex.PRNGKey, chex.Array], tuple[Any, dict[str, chex.Array], chex.Array]
    ]
    policy: Callable[[Any, chex.Array, chex.PRNGKey], chex.Array]
    policy_params: Callable[[Any], Any]
    random_act: Callable[[chex.PRNGKey, tuple[int, ...]], chex.Array] = uniform_act
    on_policy: bool = False
    coalition_value: Callable[..., Callable] | None = None
