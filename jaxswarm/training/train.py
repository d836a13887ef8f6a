"""Self-play training: collection and learning as one compiled program (docs/model.md §2.4).

`make_train(config)` returns a `Trainer` of pure functions over one `TrainState` pytree
(algorithm state, opponent pool, replay buffer, env states, key, counters):

    trainer = make_train(TrainConfig())
    state = trainer.init(jax.random.key(0))
    state, metrics = jax.jit(trainer.chunk)(state)   # chunk_env_steps of collect + learn
    final, history = jax.jit(trainer.train)(jax.random.key(0))  # the whole run, one program
    finals = jax.jit(jax.vmap(trainer.train))(jax.random.split(key, 4))  # over seeds

These are the compiled core; `jaxswarm.run` adds evaluation, the selection of the output
policy, checkpoints and metrics around them, as `jaxswarm train` runs them.

One iteration collects `rollout_len` steps of `num_envs` envs (a `lax.scan`), then learns as
the algorithm's data path says: off policy, it adds them to the buffer and runs
`updates_per_rollout` updates (a `lax.scan`) on sampled batches; on policy, it runs one
update on the learner's trajectories just collected (`updates` counts these calls). In half
the envs the learner plays red, in the other half blue; the opposing camp acts with a frozen
snapshot of the learner's policy (`jaxswarm.training.opponents`). Both camps explore as the
algorithm's `act` does.

Replay stores one joint item per env step: the compact env state before and after the step, all
agents' actions and rewards. A sampled item is read from both camps' frames (observations and
team-centric global states recomputed from the states), so each item is the two team
transitions of that step, red's and blue's, in one buffer.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
from flax import struct

from jaxswarm.algos import Algorithm, TeamBatch
from jaxswarm.env import GLOBAL_DIM, EnvParams, EnvState, PursuitEvasion, VecEnv, validate_params
from jaxswarm.training import opponents
from jaxswarm.training.config import PER_ALPHA, PER_BETA, TrainConfig
from jaxswarm.training.replay import Replay, make_replay
from jaxswarm.training.views import Item, learner_trajectories, sides, team_view, unsides


@struct.dataclass
class TrainState:
    algo: Any
    opponents: opponents.Pool
    buffer: Any
    env_state: EnvState  # [num_envs, ...]
    obs: chex.Array  # f32[num_envs, n, obs_dim]
    last_actions: chex.Array  # f32[num_envs, n, 3] the step before's actions and a flag 1
    # where there is one (all zeros at an episode's first step)
    key: chex.PRNGKey
    env_steps: chex.Array  # i32[]
    updates: chex.Array  # i32[]


class Trainer(NamedTuple):
    """init(key) -> TrainState; chunk(state) -> (state, metrics); train(key) -> (state, metrics
    of every chunk); `params` are the env params evaluation plays (the formation start).
    A chunk is `iterations_per_chunk` of iteration(state, None) -> (state, its metrics), then
    chunk_metrics(state, the iterations' metrics stacked) -> its metrics."""

    config: TrainConfig
    env: PursuitEvasion
    params: EnvParams
    algo: Algorithm
    replay: Replay
    init: Callable[[chex.PRNGKey], TrainState]
    chunk: Callable[[TrainState], tuple[TrainState, dict[str, chex.Array]]]
    train: Callable[[chex.PRNGKey], tuple[TrainState, dict[str, chex.Array]]]
    iteration: Callable[[TrainState, None], tuple[TrainState, dict[str, chex.Array]]]
    chunk_metrics: Callable[[TrainState, dict[str, chex.Array]], dict[str, chex.Array]]

    def policy(self, state: TrainState) -> Any:
        """The learner's current policy params."""
        return self.algo.policy_params(state.algo)


def env_params(config: TrainConfig, env: PursuitEvasion) -> EnvParams:
    """The game a run evaluates on: EnvParams' defaults with the config's episode length and
    advantage reward. Training episodes also start scattered at the `exploring_starts` rate."""
    params = env.default_params.replace(
        max_steps=config.env.max_steps,
        advantage_weight=config.env.advantage_weight,
        advantage_range=config.env.advantage_range,
    )
    return validate_params(params)


def make_collect(config: TrainConfig, env: PursuitEvasion, params: EnvParams, algo: Algorithm):
    """collect(ts, key, progress, warm) -> (obs, env_state, last_actions, items, before,
    stats): `config.rollout_len` steps of every env, the learner against the pool; items are
    time-major Item f32[T, E, ...] and `before` f32[T, E, n, 3] each step's last actions (and
    their flags, `TrainState.last_actions`)."""
    venv = VecEnv(env, config.collect.num_envs)
    n = config.env.team_size
    learner_team = (jnp.arange(config.collect.num_envs) >= config.collect.num_envs // 2).astype(
        jnp.int32
    )

    def collect(ts: TrainState, key: chex.PRNGKey, progress: chex.Array, warm: chex.Array):
        learner_params = algo.policy_params(ts.algo)

        def env_step(carry, key):
            obs, env_state, last = carry
            key_learner, key_opponent, key_random, key_env = jax.random.split(key, 4)
            obs_learner, obs_opponent = sides(obs, n)
            a_learner = algo.act(learner_params, obs_learner, key_learner, progress)
            a_random = algo.random_act(key_random, a_learner.shape[:-1])
            a_learner = jnp.where(warm, a_random, a_learner)
            a_opponent = opponents.actions(
                algo.act, ts.opponents, obs_opponent, key_opponent, progress
            )
            actions = unsides(a_learner, a_opponent)
            next_obs, next_state, reward, done, info = venv.step(
                key_env, env_state, actions, params
            )
            item = Item(env_state, actions, reward, info["terminated"], info["final_state"])
            flagged = jnp.concatenate(
                [jnp.clip(actions, -1.0, 1.0), jnp.ones_like(actions[..., :1])], -1
            )
            now = jnp.where(done[:, None, None], 0.0, flagged)
            winner = info["winner"]
            stats = {
                "episodes": jnp.sum(done),
                "wins": jnp.sum(done & (winner == learner_team)),
                "losses": jnp.sum(done & (winner == 1 - learner_team)),
                "learner_reward": jnp.mean(sides(reward[..., None], n)[0]) * n,
            }
            return (next_obs, next_state, now), (item, last, stats)

        keys = jax.random.split(key, config.rollout_len)
        carry = (ts.obs, ts.env_state, ts.last_actions)
        (obs, env_state, last), (items, before, stats) = jax.lax.scan(env_step, carry, keys)
        stats = jax.tree.map(jnp.sum, stats)
        stats["learner_reward"] = stats["learner_reward"] / config.rollout_len
        return obs, env_state, last, items, before, stats

    return venv, collect


def when(ready: chex.Array, fn: Callable, carry: Any) -> tuple[Any, dict[str, chex.Array]]:
    """fn(carry) -> (carry, metrics) where `ready`, else (carry, the same metrics as zeros)."""

    def skip(carry):
        shapes = jax.eval_shape(lambda c: fn(c)[1], carry)
        return carry, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

    return jax.lax.cond(ready, fn, skip, carry)


def make_learn(
    config: TrainConfig,
    env: PursuitEvasion,
    params: EnvParams,
    algo: Algorithm,
    replay: Replay,
    constrain: Callable[[TeamBatch], TeamBatch] = lambda batch: batch,
):
    """learn(algo_state, buffer, key, progress, ready) -> (algo_state, buffer, metrics):
    `updates_per_rollout` updates on batches from both camps' frames when `ready`, else
    nothing (zero metrics). `constrain` places each batch (`jaxswarm.training.sharding`)."""
    half_batch = config.replay.batch_size // 2
    scale, clock = config.env.reward_scale, config.algo_config.clock
    observe = jax.vmap(env.observe, in_axes=(0, None))

    def sample_batch(buffer, key, beta):
        sample = replay.sample(buffer, key, beta)
        items = sample.items
        obs, next_obs = observe(items.state, params), observe(items.next_state, params)
        views = [team_view(env, params, items, obs, next_obs, t, scale, clock) for t in (0, 1)]
        batch = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), *views)
        weights = jnp.concatenate([sample.weights, sample.weights])
        return constrain(batch._replace(weights=weights)), sample.indices

    def learn(algo_state, buffer, key, progress, ready):
        beta = PER_BETA + (1.0 - PER_BETA) * progress

        def one(carry, key):
            algo_state, buffer = carry
            key_sample, key_update = jax.random.split(key)
            batch, indices = sample_batch(buffer, key_sample, beta)
            algo_state, metrics, priorities = algo.update(algo_state, batch, key_update, progress)
            per_item = 0.5 * (priorities[:half_batch] + priorities[half_batch:])
            buffer = replay.update(buffer, indices, per_item + 1e-6)
            return (algo_state, buffer), metrics

        def updates(carry):
            keys = jax.random.split(key, config.replay.updates_per_rollout)
            carry, metrics = jax.lax.scan(one, carry, keys)
            return carry, jax.tree.map(jnp.mean, metrics)

        (algo_state, buffer), metrics = when(ready, updates, (algo_state, buffer))
        return algo_state, buffer, metrics

    return learn


def make_learn_on_policy(config: TrainConfig, env: PursuitEvasion, params: EnvParams, algo):
    """learn(algo_state, items, before, key, progress, ready) -> (algo_state, metrics): one
    on-policy update on the learner's trajectories in `items` (as collected, `before` their
    last actions) when `ready`, else nothing (zero metrics)."""

    def learn(algo_state, items, before, key, progress, ready):
        def update(algo_state):
            batch = learner_trajectories(
                env, params, items, before, config.env.reward_scale, config.algo_config.clock
            )
            algo_state, metrics, _ = algo.update(algo_state, batch, key, progress)
            return algo_state, metrics

        return when(ready, update, algo_state)

    return learn


def make_buffer(config: TrainConfig) -> Replay:
    """The replay buffer of a run: one item per env step holds two team transitions."""
    half_batch = config.replay.batch_size // 2
    return make_replay(
        capacity=config.replay.buffer_size // 2,
        min_size=half_batch,
        batch_size=half_batch,
        prioritised=config.replay.prioritised,
        alpha=PER_ALPHA,
    )


def make_init(config: TrainConfig, env, venv, train_params, algo: Algorithm, replay: Replay):
    """init(key) -> TrainState: the algorithm's initial state, a pool of copies of its
    policy, an empty buffer (none on policy) and fresh envs."""

    def init(key: chex.PRNGKey) -> TrainState:
        key_algo, key_env, key_run, key_clock = jax.random.split(key, 4)
        algo_state = algo.init(key_algo)
        obs, env_state = venv.reset(key_env, train_params)
        # staggered clocks: each env's first episode has a random length, so that the envs
        # never run their episodes in lockstep
        t0 = jax.random.randint(key_clock, env_state.t.shape, 0, config.env.max_steps)
        env_state = env_state.replace(t=t0.astype(env_state.t.dtype))
        one_state = jax.tree.map(lambda x: x[0], env_state)
        example = Item(
            one_state, jnp.zeros((env.n_agents, 2)), jnp.zeros(env.n_agents), False, one_state
        )
        policy = algo.policy_params(algo_state)
        zero = jnp.array(0, jnp.int32)
        return TrainState(
            algo=algo_state,
            opponents=opponents.init(policy, config.selfplay.pool),
            buffer=() if algo.on_policy else replay.init(jax.tree.map(jnp.asarray, example)),
            env_state=env_state,
            obs=obs,
            last_actions=jnp.zeros(obs.shape[:2] + (3,)),
            key=key_run,
            env_steps=zero,
            updates=zero,
        )

    return init


def summarise(metrics: dict[str, chex.Array]) -> dict[str, chex.Array]:
    """A chunk's metrics from its iterations' (leading axis): episodes, wins and losses
    summed; the learner's reward and the learning fraction averaged over every iteration; the
    algorithm's own metrics averaged over the iterations that learnt."""
    totals = {k: jnp.sum(metrics[k]) for k in ("episodes", "wins", "losses")}
    collected = ("learner_reward", "learning")
    means = {k: jnp.mean(metrics[k]) for k in collected}
    learning = jnp.maximum(jnp.sum(metrics["learning"]), 1.0)
    for k in sorted(set(metrics) - set(totals) - set(collected)):
        means[k] = jnp.sum(metrics[k]) / learning
    return dict(totals, **means)


def make_train(
    config: TrainConfig, constrain: Callable[[TeamBatch], TeamBatch] = lambda batch: batch
) -> Trainer:
    """Builds the pure functions of a run; shapes come from `config` (static). `constrain`
    places each sampled batch: `sharding.batch_constraint` splits it over devices."""
    n = config.env.team_size
    env = PursuitEvasion(n, n, config.env.n_obs, config.env.n_obs_allies, arena=config.env.arena)
    params = env_params(config, env)
    train_params = params.replace(spawn_scatter=config.selfplay.exploring_starts)
    algo = config.algo_config.build(env.obs_dim, env.n_agents * GLOBAL_DIM, n)
    replay = make_buffer(config)
    venv, collect = make_collect(config, env, train_params, algo)
    if algo.on_policy:
        learn_on_policy = make_learn_on_policy(config, env, params, algo)
    else:
        learn = make_learn(config, env, params, algo, replay, constrain)
    total_steps = config.num_chunks * config.steps_per_chunk
    init = make_init(config, env, venv, train_params, algo, replay)

    def iteration(ts: TrainState, _):
        key, key_roll, key_learn = jax.random.split(ts.key, 3)
        progress = ts.env_steps / total_steps
        warm = ts.env_steps < config.collect.warmup_env_steps

        # COLLECT
        obs, env_state, last, items, before, stats = collect(ts, key_roll, progress, warm)
        env_steps = ts.env_steps + config.steps_per_iteration

        # LEARN: from the replay buffer, or on policy from what was just collected
        if algo.on_policy:
            buffer, ready = ts.buffer, ~warm
            args = (ts.algo, items, before, key_learn, progress, ready)
            algo_state, metrics = learn_on_policy(*args)
            updates = ts.updates + ready.astype(jnp.int32)
        else:
            flat = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), items)
            buffer = replay.add(ts.buffer, flat)
            ready = (~warm) & replay.can_sample(buffer) & (config.replay.updates_per_rollout > 0)
            algo_state, buffer, metrics = learn(ts.algo, buffer, key_learn, progress, ready)
            updates = ts.updates + jnp.where(ready, config.replay.updates_per_rollout, 0)

        # SELF-PLAY: replace a frozen opponent at a fixed interval
        pool = opponents.update(
            ts.opponents, algo.policy_params(algo_state), env_steps, config.selfplay.interval
        )
        ts = ts.replace(
            algo=algo_state,
            opponents=pool,
            buffer=buffer,
            env_state=env_state,
            obs=obs,
            last_actions=last,
            key=key,
            env_steps=env_steps,
            updates=updates,
        )
        return ts, dict(metrics, **stats, learning=ready.astype(jnp.float32))

    def chunk_metrics(ts: TrainState, metrics: dict[str, chex.Array]) -> dict[str, chex.Array]:
        return dict(summarise(metrics), env_steps=ts.env_steps, updates=ts.updates)

    def chunk(ts: TrainState) -> tuple[TrainState, dict[str, chex.Array]]:
        ts, metrics = jax.lax.scan(iteration, ts, None, config.iterations_per_chunk)
        return ts, chunk_metrics(ts, metrics)

    def train(key: chex.PRNGKey):
        return jax.lax.scan(lambda s, _: chunk(s), init(key), None, config.num_chunks)

    return Trainer(config, env, params, algo, replay, init, chunk, train, iteration, chunk_metrics)
