"""Self-play training: collection and learning as one compiled program (SPEC §2.4).

`make_train(config)` returns a `Trainer` of pure functions over one `TrainState` pytree
(algorithm state, frozen opponent, replay buffer, env states, key, counters):

    trainer = make_train(TrainConfig())
    state = trainer.init(jax.random.key(0))
    state, metrics = jax.jit(trainer.chunk)(state)   # chunk_env_steps of collect + learn
    final = jax.jit(trainer.train)(jax.random.key(0))  # the whole run in one program
    finals = jax.jit(jax.vmap(trainer.train))(jax.random.split(key, 4))  # over seeds

One iteration collects `rollout_len` steps of `num_envs` envs (a `lax.scan`), adds them to the
buffer, then runs `updates_per_rollout` updates (a `lax.scan`). In half the envs the learner
plays red, in the other half blue; the opposing camp acts with a frozen copy of the learner's
policy, replaced every `selfplay_interval` env steps. Both camps explore with the same Gaussian
noise, σ annealed linearly from `sigma_start` to `sigma_end` over the run.

Replay stores one joint item per env step: the compact env state before and after the step, all
agents' actions and rewards. A sampled item is read from both camps' frames
(observations and team-centric global states recomputed from the states), so each item is the
two team transitions of that step, red's and blue's, in one buffer.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from jaxswarm.algos import ALGORITHMS, Algorithm, MFACConfig, SMFMARLConfig, TeamBatch
from jaxswarm.algos.base import check_config
from jaxswarm.env import GLOBAL_DIM, EnvParams, EnvState, PursuitEvasion, VecEnv
from jaxswarm.policies import REFERENCE_POLICIES
from jaxswarm.replay import Replay, make_replay


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """A training run. The CLI (`jaxswarm train`) is generated from this dataclass.

    Attributes:
        algo: algorithm name (see `jaxswarm.algos.ALGORITHMS`).
        total_env_steps: env steps to collect (rounded up to whole chunks).
        num_envs: parallel envs (even: the learner plays red in half, blue in the other half).
        rollout_len: steps per env collected between learning phases.
        updates_per_rollout: gradient updates after each collection phase.
        batch_size: team transitions per update (even: each sampled env step gives two).
        buffer_size: replay capacity in team transitions.
        prioritised: prioritised replay (alpha, beta annealed from per_beta to 1).
        warmup_env_steps: env steps of uniform random learner actions before learning starts.
        selfplay_interval: env steps between replacements of the frozen opponent.
        opponent_pool: frozen snapshots played at once (1: the paper's single frozen copy).
            The envs of each side assignment are split into that many groups, one snapshot
            each; a replacement overwrites the oldest snapshot.
        keep_initial_opponent: with a pool of 2 or more, snapshot 0 stays the initial policy
            and replacements cycle through the others.
        scripted_opponent: the reference policy that plays the opposing camp in the
            `scripted_fraction` of the envs.
        scripted_fraction: in this fraction of the envs (of each side assignment) the opposing
            camp is `scripted_opponent` instead of the frozen copy (default 0: pure self-play,
            as the paper). Its transitions go into the buffer like any other.
        sigma_start: exploration noise (Gaussian std) at the start, annealed linearly...
        sigma_end: ...to this value at the end of the run.
        opponent_noise_max: 0 (default): the frozen opponents explore with the learner's
            sigma. Above 0: within each snapshot's group of envs, the opponents' noise scale is
            spread evenly from sigma to this value (1 is about as erratic as uniform random
            actions), so the learner also meets noisy, unpredictable copies of itself.
        anneal_lr: the algorithm's learning rates fall linearly to 0 over the run's updates
            (its `lr_decay_updates`); off (constant rates) by default, as the paper.
        policy_average: the run's policy (`TrainState.policy`: what evaluation plays,
            checkpoints keep and `load_policy` returns) is a Polyak average of the actor whose
            horizon is this fraction of the run: after every collection-and-learning iteration
            policy <- (1 - rate) policy + rate latest actor, rate = 1 / (policy_average x the
            run's iterations), at most 1. 0 (the default, the paper): the latest actor.
            Collection always uses the latest actor. See docs/design.md ("Averaged policy").
        average_opponents: opponent replacements copy the averaged policy instead of the
            latest actor.
        select_best: the run's output policy (the checkpoints' "policy" item, what
            `load_policy` returns and the final evaluation plays) is the policy of the chunk
            whose evaluation against the reference policies scored best (`select_score` of the
            `random` and `pursuit` win rates over its `eval_episodes`; later chunks win ties)
            instead of the last one. The final evaluation also plays the last policy on the
            same episodes. Off by default. See docs/design.md ("Selected policy").
        select_candidates: with select_best, the policies of this many best-scoring chunks
            are kept (default 1: the best one). With 2 or more, at the end of the run each
            candidate plays `select_episodes` fresh episodes against each reference policy
            (the same episodes for every candidate), and the output policy is the candidate
            that scores best there: a re-selection on more episodes than a chunk's
            evaluation, which damps the luck of the best of many noisy scores. The final
            evaluation then plays the output on episodes of its own.
        select_episodes: episodes per reference policy in the re-selection (even).
        select_score: how a chunk's (and the re-selection's) win rates against the reference
            policies (`random`, `pursuit`) make one score: each rate's margin over its
            `select_targets` entry, then "mean" (the default) or "min", the worst margin, so
            that a policy is chosen for meeting every target rather than for a high average.
        select_targets: the win rates against `random` and `pursuit` whose margins
            `select_score` compares (default 0 0; with "mean" they shift every score alike).
        exploring_starts: the fraction of training episodes (drawn per episode) that start
            scattered: every UAV at a uniform position in 0.9 x the arena and a uniform heading
            (EnvParams.spawn_scatter) instead of the two facing formations, so that the
            policy also meets the arena edge and empty radar in training. 0 (the default, the
            paper): every episode starts in formation. Evaluation always does.
        reward_scale: multiplies the team reward (sum over a camp's agents) before learning.
        chunk_env_steps: env steps per compiled chunk (logging, evaluation, checkpoint).
        checkpoint_every: chunks between checkpoints (the last chunk is always saved); a
            checkpoint holds the whole replay buffer, so with a large `buffer_size` writing it
            every chunk costs compute. `--resume` replays the chunks after the last one.
        eval_episodes: episodes per evaluation match during training (both sides, even).
        final_eval_episodes: episodes per match of the evaluation at the end of the run.
        team_size: UAVs a side (the env's other constants stay at EnvParams' defaults).
        max_steps: decision steps per episode.
        n_obs: nearest enemies in an observation.
        n_obs_allies: nearest allies in an observation.
        advantage_weight: training reward: weight of eq. 18's advantage term (EnvParams).
        advantage_range: training reward: R > 0 puts R in place of D_catch in eq. 18's last
            factor (D_catch - dr) / D_catch; 0 keeps it as written (docs/design.md).
        draw_reward: training reward for a drawn episode (0, as the paper).
        caught_penalty: training reward: eq. 17's reward for being caught or leaving the arena
            (-5, the negative of a catch's +5); more negative makes a UAV value its own
            survival above a catch. Win / loss / draw, and so every evaluation, depend on
            none of the training-reward options.
        seed: the first seed; the run covers `seed .. seed + num_seeds - 1`.
        num_seeds: seeds run at once, vmapped.
        out: run directory.
        resume: continue the run in `out` from its last checkpoint.
        smfmarl: SMFMARL's hyper-parameters (used with algo smfmarl).
        mfac: MFAC's hyper-parameters (used with algo mfac).
    """

    algo: str = "smfmarl"
    total_env_steps: int = 400_000
    num_envs: int = 64
    rollout_len: int = 8
    updates_per_rollout: int = 2
    batch_size: int = 256
    buffer_size: int = 500_000
    prioritised: bool = False
    per_alpha: float = 0.6
    per_beta: float = 0.4
    warmup_env_steps: int = 10_000
    selfplay_interval: int = 100_000
    opponent_pool: int = 1
    keep_initial_opponent: bool = False
    scripted_opponent: str = "evade"
    scripted_fraction: float = 0.0
    sigma_start: float = 0.2
    sigma_end: float = 0.05
    opponent_noise_max: float = 0.0
    anneal_lr: bool = False
    policy_average: float = 0.0
    average_opponents: bool = False
    select_best: bool = False
    select_candidates: int = 1
    select_episodes: int = 200
    select_score: str = "mean"
    select_targets: tuple[float, float] = (0.0, 0.0)
    exploring_starts: float = 0.0
    reward_scale: float = 0.1
    chunk_env_steps: int = 50_000
    checkpoint_every: int = 5
    eval_episodes: int = 64
    final_eval_episodes: int = 200
    team_size: int = 15
    max_steps: int = 100
    n_obs: int = 5
    n_obs_allies: int = 4
    advantage_weight: float = 1.0
    advantage_range: float = 0.0
    draw_reward: float = 0.0
    caught_penalty: float = -5.0
    seed: int = 0
    num_seeds: int = 1
    out: str = "runs/train"
    resume: bool = False
    smfmarl: SMFMARLConfig = dataclasses.field(default_factory=SMFMARLConfig)
    mfac: MFACConfig = dataclasses.field(default_factory=MFACConfig)

    def __post_init__(self):
        checks = [
            (self.algo in ALGORITHMS, f"algo must be one of {sorted(ALGORITHMS)}"),
            (self.total_env_steps >= 1, "total_env_steps must be >= 1"),
            (self.num_envs >= 2 and self.num_envs % 2 == 0, "num_envs must be even and >= 2"),
            (self.rollout_len >= 1, "rollout_len must be >= 1"),
            (self.updates_per_rollout >= 0, "updates_per_rollout must be >= 0"),
            (self.batch_size >= 2 and self.batch_size % 2 == 0, "batch_size must be even, >= 2"),
            (
                self.buffer_size >= 2 * self.steps_per_iteration,
                "buffer_size must hold at least "
                "one collection phase (2 * num_envs * rollout_len team transitions)",
            ),
            (0.0 <= self.per_alpha <= 1.0, "per_alpha must be in [0, 1]"),
            (0.0 <= self.per_beta <= 1.0, "per_beta must be in [0, 1]"),
            (self.warmup_env_steps >= 0, "warmup_env_steps must be >= 0"),
            (self.selfplay_interval >= 1, "selfplay_interval must be >= 1"),
            (
                self.opponent_pool >= 1 and (self.num_envs // 2) % self.opponent_pool == 0,
                "opponent_pool must be >= 1 and divide num_envs / 2",
            ),
            (
                self.scripted_opponent in ("", *REFERENCE_POLICIES),
                f"scripted_opponent must be '' or one of {sorted(REFERENCE_POLICIES)}",
            ),
            (0.0 <= self.scripted_fraction <= 1.0, "scripted_fraction must be in [0, 1]"),
            (self.sigma_start >= 0 and self.sigma_end >= 0, "sigma_start/end must be >= 0"),
            (self.opponent_noise_max >= 0, "opponent_noise_max must be >= 0"),
            (0.0 <= self.policy_average <= 1.0, "policy_average must be in [0, 1]"),
            (
                self.policy_average > 0 or not self.average_opponents,
                "average_opponents needs policy_average > 0",
            ),
            (0.0 <= self.exploring_starts <= 1.0, "exploring_starts must be in [0, 1]"),
            (self.select_candidates >= 1, "select_candidates must be >= 1"),
            (
                self.select_episodes >= 2 and self.select_episodes % 2 == 0,
                "select_episodes must be even and >= 2",
            ),
            (
                self.select_score in SELECTION_SCORES,
                f"select_score must be one of {list(SELECTION_SCORES)}",
            ),
            (
                len(self.select_targets) == len(SELECTION_RIVALS)
                and all(0.0 <= t <= 1.0 for t in self.select_targets),
                f"select_targets must be {len(SELECTION_RIVALS)} win rates in [0, 1] "
                f"(for {', '.join(SELECTION_RIVALS)})",
            ),
            (self.reward_scale > 0, "reward_scale must be > 0"),
            (self.chunk_env_steps >= 1, "chunk_env_steps must be >= 1"),
            (self.checkpoint_every >= 1, "checkpoint_every must be >= 1"),
            (
                min(self.eval_episodes, self.final_eval_episodes) >= 2
                and self.eval_episodes % 2 == 0
                and self.final_eval_episodes % 2 == 0,
                "eval_episodes and final_eval_episodes must be even and >= 2",
            ),
            (self.team_size >= 1, "team_size must be >= 1"),
            (self.max_steps >= 1, "max_steps must be >= 1"),
            (self.n_obs >= 1 and self.n_obs_allies >= 0, "n_obs must be >= 1, n_obs_allies >= 0"),
            (self.advantage_range >= 0, "advantage_range must be >= 0 (0: the paper's form)"),
            (self.caught_penalty <= 0, "caught_penalty must be <= 0"),
            (self.num_seeds >= 1, "num_seeds must be >= 1"),
        ]
        check_config("train", checks)

    @property
    def steps_per_iteration(self) -> int:
        return self.num_envs * self.rollout_len

    @property
    def iterations_per_chunk(self) -> int:
        return max(1, math.ceil(self.chunk_env_steps / self.steps_per_iteration))

    @property
    def steps_per_chunk(self) -> int:
        return self.iterations_per_chunk * self.steps_per_iteration

    @property
    def num_chunks(self) -> int:
        return max(1, math.ceil(self.total_env_steps / self.steps_per_chunk))

    @property
    def num_iterations(self) -> int:
        """Collection-and-learning iterations in the whole run."""
        return self.num_chunks * self.iterations_per_chunk

    @property
    def num_updates(self) -> int:
        """Updates in the whole run: every iteration after the warm-up makes
        updates_per_rollout."""
        warm = math.ceil(self.warmup_env_steps / self.steps_per_iteration)
        return max(self.num_iterations - warm, 0) * self.updates_per_rollout

    @property
    def policy_average_rate(self) -> float:
        """Polyak rate per iteration of the averaged policy (0: no averaging)."""
        if self.policy_average == 0:
            return 0.0
        return min(1.0, 1.0 / (self.policy_average * self.num_iterations))

    @property
    def algo_config(self) -> Any:
        return getattr(self, self.algo)


class Item(NamedTuple):
    """One env step in the replay buffer (all agents, both camps)."""

    state: EnvState
    actions: chex.Array  # f32[n, 2]
    reward: chex.Array  # f32[n] every agent's reward (unscaled)
    terminated: chex.Array  # bool[]
    next_state: EnvState  # the real next state (before any auto-reset)


@struct.dataclass
class TrainState:
    algo: Any
    policy: Any  # the run's policy params (the latest actor, or its average: policy_average)
    opponent: Any  # frozen policy params, stacked on a leading opponent_pool axis
    buffer: Any
    env_state: EnvState  # [num_envs, ...]
    obs: chex.Array  # f32[num_envs, n, obs_dim]
    key: chex.PRNGKey
    env_steps: chex.Array  # i32[]
    updates: chex.Array  # i32[]
    last_swap: chex.Array  # i32[] env step of the last opponent replacement
    swaps: chex.Array  # i32[] replacements so far
    # select_best: the policies of the select_candidates best-evaluated chunks so far, stacked
    # on a leading axis, best first (`best_policy`); empty slots score -1 and have chunk 0
    best: Any
    best_score: chex.Array  # f32[select_candidates] their evaluation scores
    best_chunk: chex.Array  # i32[select_candidates] their chunks, counted from 1


class Trainer(NamedTuple):
    """init(key) -> TrainState; chunk(state) -> (state, metrics); train(key) -> (state, metrics
    of every chunk); plus what evaluation and checkpoints need."""

    config: TrainConfig
    env: PursuitEvasion
    params: EnvParams
    algo: Algorithm
    replay: Replay
    init: Callable[[chex.PRNGKey], TrainState]
    chunk: Callable[[TrainState], tuple[TrainState, dict[str, chex.Array]]]
    train: Callable[[chex.PRNGKey], tuple[TrainState, dict[str, chex.Array]]]
    latest_slot: Callable[[chex.Array], chex.Array]


def team_view(
    env: PursuitEvasion,
    items: Item,
    obs: chex.Array,
    next_obs: chex.Array,
    team: int,
    reward_scale: float,
) -> TeamBatch:
    """The team transitions of `team` (0 red, 1 blue) in sampled items (leading batch axis);
    obs / next_obs f32[B, n, obs_dim] are the items' observations of all agents."""
    rows = slice(0, env.n_red) if team == 0 else slice(env.n_red, env.n_agents)
    gstate = jax.vmap(env.global_state, in_axes=(0, None))
    flat = lambda s: gstate(s, team).reshape(s.pos.shape[0], -1)
    return TeamBatch(
        obs=obs[:, rows],
        state=flat(items.state),
        actions=items.actions[:, rows],
        alive=items.state.alive[:, rows],
        reward=reward_scale * jnp.sum(items.reward[:, rows], axis=-1),
        agent_reward=reward_scale * items.reward[:, rows],
        terminated=items.terminated.astype(jnp.float32),
        next_obs=next_obs[:, rows],
        next_state=flat(items.next_state),
        next_alive=items.next_state.alive[:, rows],
        weights=jnp.ones(items.reward.shape[0]),
    )


def make_train(config: TrainConfig) -> Trainer:
    """Builds the pure functions of a run; shapes come from `config` (static)."""
    n = config.team_size
    env = PursuitEvasion(n, n, config.n_obs, config.n_obs_allies)
    params = env.default_params.replace(
        max_steps=config.max_steps,
        advantage_weight=config.advantage_weight,
        advantage_range=config.advantage_range,
        draw_reward=config.draw_reward,
        caught_penalty=config.caught_penalty,
    )
    # training episodes may start scattered; evaluation (Trainer.params) plays the paper's game
    train_params = params.replace(spawn_scatter=config.exploring_starts)
    venv = VecEnv(env, config.num_envs)
    _, build = ALGORITHMS[config.algo]
    algo_config = config.algo_config
    if config.anneal_lr:
        algo_config = dataclasses.replace(algo_config, lr_decay_updates=config.num_updates)
    algo = build(algo_config, env.obs_dim, env.n_agents * GLOBAL_DIM, n)
    replay = make_replay(
        capacity=config.buffer_size // 2,
        min_size=max(config.batch_size // 2, 1),
        batch_size=config.batch_size // 2,
        prioritised=config.prioritised,
        alpha=config.per_alpha,
    )
    half = config.num_envs // 2
    n_scripted = round(config.scripted_fraction * half) if config.scripted_opponent else 0
    # the first n_scripted envs of each side assignment face the scripted policy
    scripted = (np.arange(config.num_envs) % half) < n_scripted
    scripted_fn = REFERENCE_POLICIES.get(config.scripted_opponent)
    total_steps = config.num_chunks * config.steps_per_chunk

    def sides(x: chex.Array) -> tuple[chex.Array, chex.Array]:
        """Split f32[E, n, ...] into (learner rows, opponent rows), each f32[E, N, ...]: the
        learner is red in the first half of the envs and blue in the second."""
        red, blue = x[:, :n], x[:, n:]
        learner = jnp.concatenate([red[:half], blue[half:]])
        opponent = jnp.concatenate([blue[:half], red[half:]])
        return learner, opponent

    def unsides(learner: chex.Array, opponent: chex.Array) -> chex.Array:
        red = jnp.concatenate([learner[:half], opponent[half:]])
        blue = jnp.concatenate([opponent[:half], learner[half:]])
        return jnp.concatenate([red, blue], axis=1)

    pool = config.opponent_pool
    k = config.select_candidates
    first_ring = 1 if (config.keep_initial_opponent and pool > 1) else 0

    def opponent_actions(snapshots, obs: chex.Array, key: chex.PRNGKey, sigma) -> chex.Array:
        """Actions f32[E, N, 2] of the opposing camps: snapshot g plays group g of each side
        assignment's envs (one batched actor call per snapshot)."""
        group = half // pool
        grouped = obs.reshape((2, pool, group) + obs.shape[1:]).swapaxes(0, 1)
        keys = jax.random.split(key, pool)
        if config.opponent_noise_max > 0:  # f32[group, 1, 1]: one scale per env of a group
            spread = jnp.linspace(0.0, 1.0, group)[:, None, None]
            sigma = sigma + (config.opponent_noise_max - sigma) * spread
        a = jax.vmap(algo.act, in_axes=(0, 0, 0, None))(snapshots, grouped, keys, sigma)
        return a.swapaxes(0, 1).reshape(obs.shape[:2] + a.shape[-1:])

    def latest_slot(swaps: chex.Array) -> chex.Array:
        """Pool index of the most recent snapshot (0 before any replacement)."""
        ring = pool - first_ring
        return jnp.where(swaps == 0, 0, first_ring + (swaps - 1) % ring)

    def init(key: chex.PRNGKey) -> TrainState:
        key_algo, key_env, key_run = jax.random.split(key, 3)
        algo_state = algo.init(key_algo)
        obs, env_state = venv.reset(key_env, train_params)
        example = Item(
            state=jax.tree.map(lambda x: x[0], env_state),
            actions=jnp.zeros((env.n_agents, 2)),
            reward=jnp.zeros(env.n_agents),
            terminated=jnp.array(False),
            next_state=jax.tree.map(lambda x: x[0], env_state),
        )
        zero = jnp.array(0, jnp.int32)
        policy = algo.policy_params(algo_state)
        return TrainState(
            algo=algo_state,
            policy=policy,
            opponent=jax.tree.map(lambda x: jnp.stack([x] * pool), policy),
            buffer=replay.init(example),
            env_state=env_state,
            obs=obs,
            key=key_run,
            env_steps=zero,
            updates=zero,
            last_swap=zero,
            swaps=zero,
            best=jax.tree.map(lambda x: jnp.stack([x] * k), policy),
            best_score=jnp.full((k,), -1.0, jnp.float32),
            best_chunk=jnp.zeros((k,), jnp.int32),
        )

    def sample_batch(buffer, key, beta):
        sample = replay.sample(buffer, key, beta)
        items = sample.items
        observe = jax.vmap(env.observe, in_axes=(0, None))
        obs, next_obs = observe(items.state, params), observe(items.next_state, params)
        views = [team_view(env, items, obs, next_obs, t, config.reward_scale) for t in (0, 1)]
        batch = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), *views)
        weights = jnp.concatenate([sample.weights, sample.weights])
        return batch._replace(weights=weights), sample.indices

    def iteration(ts: TrainState, _):
        key, key_roll, key_learn = jax.random.split(ts.key, 3)
        progress = ts.env_steps / total_steps
        sigma = config.sigma_start + (config.sigma_end - config.sigma_start) * progress
        warm = ts.env_steps < config.warmup_env_steps
        learner_params = algo.policy_params(ts.algo)

        # COLLECT
        def env_step(carry, key):
            obs, env_state = carry
            key_learner, key_opponent, key_random, key_env = jax.random.split(key, 4)
            obs_learner, obs_opponent = sides(obs)
            a_learner = algo.act(learner_params, obs_learner, key_learner, sigma)
            a_random = jax.random.uniform(key_random, a_learner.shape, minval=-1.0, maxval=1.0)
            a_learner = jnp.where(warm, a_random, a_learner)
            a_opponent = opponent_actions(ts.opponent, obs_opponent, key_opponent, sigma)
            if n_scripted:
                a_scripted = jax.vmap(scripted_fn, in_axes=(None, 0, 0))(
                    None, obs_opponent, jax.random.split(key_opponent, config.num_envs)
                )
                a_opponent = jnp.where(scripted[:, None, None], a_scripted, a_opponent)
            actions = unsides(a_learner, a_opponent)
            next_obs, next_state, reward, done, info = venv.step(
                key_env, env_state, actions, train_params
            )
            item = Item(
                state=env_state,
                actions=actions,
                reward=reward,
                terminated=info["terminated"],
                next_state=info["final_state"],
            )
            learner_team = (jnp.arange(config.num_envs) >= half).astype(jnp.int32)
            winner = info["winner"]
            stats = {
                "episodes": jnp.sum(done),
                "wins": jnp.sum(done & (winner == learner_team)),
                "losses": jnp.sum(done & (winner == 1 - learner_team)),
                "learner_reward": jnp.mean(sides(reward[..., None])[0]) * n,
            }
            return (next_obs, next_state), (item, stats)

        (obs, env_state), (items, stats) = jax.lax.scan(
            env_step, (ts.obs, ts.env_state), jax.random.split(key_roll, config.rollout_len)
        )
        flat = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), items)
        buffer = replay.add(ts.buffer, flat)
        env_steps = ts.env_steps + config.steps_per_iteration
        stats = jax.tree.map(jnp.sum, stats)
        stats["learner_reward"] = stats["learner_reward"] / config.rollout_len

        # LEARN
        beta = config.per_beta + (1.0 - config.per_beta) * progress

        def learn(carry, key):
            algo_state, buffer = carry
            key_sample, key_update = jax.random.split(key)
            batch, indices = sample_batch(buffer, key_sample, beta)
            algo_state, metrics, priorities = algo.update(algo_state, batch, key_update)
            per_item = 0.5 * (
                priorities[: config.batch_size // 2] + priorities[config.batch_size // 2 :]
            )
            buffer = replay.update(buffer, indices, per_item + 1e-6)
            return (algo_state, buffer), metrics

        def do_updates(carry):
            keys = jax.random.split(key_learn, config.updates_per_rollout)
            carry, metrics = jax.lax.scan(learn, carry, keys)
            return carry, jax.tree.map(jnp.mean, metrics)

        def skip(carry):
            return carry, jax.tree.map(
                lambda s: jnp.zeros(s.shape, s.dtype),
                jax.eval_shape(lambda c: do_updates(c)[1], carry),
            )

        ready = (~warm) & replay.can_sample(buffer) & (config.updates_per_rollout > 0)
        (algo_state, buffer), metrics = jax.lax.cond(ready, do_updates, skip, (ts.algo, buffer))
        updates = ts.updates + jnp.where(ready, config.updates_per_rollout, 0)

        latest = algo.policy_params(algo_state)
        policy = latest
        if config.policy_average > 0:
            policy = optax.incremental_update(latest, ts.policy, config.policy_average_rate)

        # SELF-PLAY: replace the frozen opponent at a fixed interval
        swap = env_steps - ts.last_swap >= config.selfplay_interval
        slot = latest_slot(ts.swaps + 1)
        opponent = jax.tree.map(
            lambda new, old: old.at[slot].set(jnp.where(swap, new, old[slot])),
            policy if config.average_opponents else latest,
            ts.opponent,
        )
        last_swap = jnp.where(swap, env_steps, ts.last_swap)
        swaps = ts.swaps + swap.astype(jnp.int32)

        ts = ts.replace(
            algo=algo_state,
            policy=policy,
            opponent=opponent,
            buffer=buffer,
            env_state=env_state,
            obs=obs,
            key=key,
            env_steps=env_steps,
            updates=updates,
            last_swap=last_swap,
            swaps=swaps,
        )
        metrics = dict(metrics, **stats, learning=ready.astype(jnp.float32), sigma=sigma)
        return ts, metrics

    def chunk(ts: TrainState) -> tuple[TrainState, dict[str, chex.Array]]:
        ts, metrics = jax.lax.scan(iteration, ts, None, config.iterations_per_chunk)
        totals = {k: jnp.sum(metrics[k]) for k in ("episodes", "wins", "losses")}
        means = {k: jnp.mean(v) for k, v in metrics.items() if k not in totals}
        learning = jnp.maximum(jnp.sum(metrics["learning"]), 1.0)
        for k in ("critic_loss", "actor_loss", "q_mean", "target_mean"):
            if k in metrics:
                means[k] = jnp.sum(metrics[k]) / learning
        return ts, dict(totals, **means, env_steps=ts.env_steps, updates=ts.updates)

    def train(key: chex.PRNGKey):
        ts = init(key)
        return jax.lax.scan(lambda s, _: chunk(s), ts, None, config.num_chunks)

    return Trainer(config, env, params, algo, replay, init, chunk, train, latest_slot)


def config_to_dict(config: TrainConfig) -> dict[str, Any]:
    """A JSON-able dict of a config (what a run directory's config.json holds)."""
    return dataclasses.asdict(config)


def config_from_dict(data: dict[str, Any]) -> TrainConfig:
    """Inverse of `config_to_dict`; ValueError on unknown or invalid fields."""
    data = dict(data)
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"unknown config fields {unknown}")
    tuples = lambda d: {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}  # JSON
    for name, (config_cls, _) in ALGORITHMS.items():
        if name in data:
            data[name] = config_cls(**tuples(dict(data[name])))
    return TrainConfig(**tuples(data))


SELECTION_RIVALS = ("random", "pursuit")
SELECTION_SCORES = ("mean", "min")


def reference_win_rates(ev: dict[str, dict[str, chex.Array]]) -> dict[str, chex.Array]:
    """{reference policy: win rate} of an evaluation (`matches`), for SELECTION_RIVALS."""
    return {name: ev[name]["win_rate"] for name in SELECTION_RIVALS}


def selection_score(
    win_rates: dict[str, chex.Array], how: str = "mean", targets=(0.0, 0.0)
) -> chex.Array:
    """One score from the win rates against the reference policies (`reference_win_rates`):
    each rate's margin over its target (in SELECTION_RIVALS order), then their mean, or with
    how="min" the worst of them (elementwise over any leading axes). In [-1, 1]."""
    margins = [win_rates[name] - t for name, t in zip(SELECTION_RIVALS, targets, strict=True)]
    return {"mean": jnp.mean, "min": jnp.min}[how](jnp.stack(margins), axis=0)


def select_best(
    ts: TrainState,
    ev: dict[str, dict[str, chex.Array]],
    chunk,
    how: str = "mean",
    targets=(0.0, 0.0),
) -> TrainState:
    """`ts` with the run's policy entered among the kept best (`ts.best`, best first) when this
    chunk's evaluation `ev` (from `make_evaluate`) scores at least as well as the last kept one:
    the score is `selection_score` of its win rates (`how`, `targets`: the config's
    `select_score`, `select_targets`). A new score goes before equal ones, so later chunks win
    ties; the last kept one drops out."""
    score = selection_score(reference_win_rates(ev), how, targets)
    slots = jnp.arange(ts.best_score.shape[0])
    place = jnp.sum(ts.best_score > score)  # == the number of slots: not kept

    def insert(new, old):
        mask = lambda m: m.reshape(m.shape + (1,) * (old.ndim - 1))
        shifted = jnp.concatenate([old[:1], old[:-1]])  # slot i <- slot i - 1
        new = jnp.broadcast_to(jnp.asarray(new, old.dtype), old.shape[1:])
        return jnp.where(mask(slots < place), old, jnp.where(mask(slots == place), new, shifted))

    return ts.replace(
        best=jax.tree.map(insert, ts.policy, ts.best),
        best_score=insert(score, ts.best_score),
        best_chunk=insert(chunk, ts.best_chunk),
    )


def best_policy(ts: TrainState) -> Any:
    """The selected policy: the first of the kept best (`select_best`)."""
    return jax.tree.map(lambda x: x[0], ts.best)


def make_reselect(trainer: Trainer, num_episodes: int):
    """reselect(state, key) -> (state, scores f32[select_candidates], win_rates): every kept
    candidate (`TrainState.best`) plays the reference policies on the same `num_episodes`
    episodes each (both sides), and the candidates are reordered by the config's
    `select_score` of the win rates there, best first (ties keep their order; empty slots stay
    last, scored -1), so that `best_policy` is the one that scored best. `best_score` stays
    each candidate's chunk evaluation score; `scores` are the re-selection's and `win_rates`
    ({reference policy: f32[select_candidates]}) the rates they came from, in the new order."""
    from jaxswarm.evaluate import matches

    algo, env, params = trainer.algo, trainer.env, trainer.params
    rivals = {name: (REFERENCE_POLICIES[name], None) for name in SELECTION_RIVALS}
    how, targets = trainer.config.select_score, trainer.config.select_targets

    def reselect(ts: TrainState, key: chex.PRNGKey):
        def rates(policy):
            return reference_win_rates(
                matches(env, params, (algo.policy, policy), rivals, key, num_episodes)
            )

        win_rates = jax.vmap(rates)(ts.best)
        kept = ts.best_chunk > 0  # chunks count from 1; an empty slot has chunk 0
        scores = jnp.where(kept, selection_score(win_rates, how, targets), -1.0)
        order = jnp.argsort(-jnp.where(kept, scores, -jnp.inf), stable=True)
        take = lambda x: x[order]
        reordered = ts.replace(
            best=jax.tree.map(take, ts.best),
            best_score=take(ts.best_score),
            best_chunk=take(ts.best_chunk),
        )
        win_rates = {k: take(jnp.where(kept, v, -1.0)) for k, v in win_rates.items()}
        return reordered, take(scores), win_rates

    return reselect


def make_evaluate(trainer: Trainer, num_episodes: int):
    """evaluate(state, key) -> {opponent: match counts}: the run's greedy policy
    (`TrainState.policy`) against the frozen opponent and the reference policies, each side half
    the episodes. To score another policy of the run (the latest actor, `best_policy`) with
    the same compiled program, pass `state.replace(policy=...)`."""
    from jaxswarm.evaluate import matches

    algo, env, params = trainer.algo, trainer.env, trainer.params

    def evaluate(ts: TrainState, key: chex.PRNGKey) -> dict[str, dict[str, chex.Array]]:
        learner = (algo.policy, ts.policy)
        rivals = {
            "opponent": (
                algo.policy,
                jax.tree.map(lambda x: x[trainer.latest_slot(ts.swaps)], ts.opponent),
            ),
            "pursuit": (REFERENCE_POLICIES["pursuit"], None),
            "random": (REFERENCE_POLICIES["random"], None),
        }
        return matches(env, params, learner, rivals, key, num_episodes)

    return evaluate
