"""The credit task the learning tests share: every algorithm's own update learns per-agent
credit from the team reward.

The states are real 15v15 states (red plays `pursuit` against a `random` blue). Each red
agent is rewarded for matching the action `pursuit` would take from its own observation,
r_i = −|clip(a_i) − pursuit(o_i)|², the team reward is their sum, and every transition
terminates. An algorithm passes when its greedy policy, after a fixed number of its own
updates on batches its exploring policy sampled, sits well under the error of the best
state-blind policy (the best constant action of its action space): it has learnt from the
team reward what each agent's own action did. The team reward sums fifteen agents' errors,
so a critic that cannot separate an agent's own action from its teammates' learns the blind
policy and fails. On-policy algorithms learn from trajectories of `T` such time steps a
batch, as their phases are in a run.
"""

import dataclasses
import types

import distrax
import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxswarm.algos import TeamBatch, coma, discrete, networks
from jaxswarm.env import GLOBAL_DIM, PursuitEvasion
from jaxswarm.evaluation.policies import REFERENCE_POLICIES
from jaxswarm.evaluation.rollout import play_episode
from jaxswarm.training.config import TrainConfig
from tests.helpers import OPTIMISED

TEAM, BATCH, T = 15, 64, 4
GRID = {"coma", "mfq", "qmix"}  # the algorithms that act on the discrete grid
PASS = 0.7  # the greedy error must end under this fraction of the best blind policy's


def make_task():
    """(env, train states, test states), each states (red observations, team-centric global
    state, alive mask, pursuit's actions, clock) of the states of 20 episodes every 5 steps
    where at least a third of red still flies."""
    env = PursuitEvasion(TEAM, TEAM)
    params = env.default_params
    pursuit, rnd = REFERENCE_POLICIES["pursuit"], REFERENCE_POLICIES["random"]

    @jax.jit
    def states(key):
        keys = jax.random.split(key, 20)
        play = lambda k: play_episode(env, params, (pursuit, None), (rnd, None), k).states
        s = jax.tree.map(lambda x: x[:, : params.max_steps : 5], jax.vmap(play)(keys))
        s = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), s)
        obs = jax.vmap(env.observe, in_axes=(0, None))(s, params)[:, :TEAM]
        state = jax.vmap(env.global_state, in_axes=(0, None, None))(s, 0, params)
        target = jax.vmap(lambda o: pursuit(None, o, None))(obs)
        clock = (params.max_steps - s.t).astype(jnp.float32) / params.max_steps
        return obs, state.reshape(state.shape[0], -1), s.alive[:, :TEAM], target, clock

    def keep(data):  # states where at least a third of red still flies
        rows = np.asarray(data[2].sum(-1) >= TEAM // 3)
        return tuple(x[rows] for x in data)

    return env, keep(states(jax.random.key(0))), keep(states(jax.random.key(1)))


def team_batch(algo, actor, data, key, progress, shape) -> TeamBatch:
    key_rows, key_act = jax.random.split(key)
    rows = jax.random.randint(key_rows, shape, 0, data[0].shape[0])
    obs, state, alive, target, clock = (x[rows] for x in data)
    actions = algo.act(actor, obs, key_act, progress)
    reward = -jnp.sum((jnp.clip(actions, -1, 1) - target) ** 2, -1) * alive
    last = jnp.zeros(actions.shape[:-1] + (3,)) if algo.on_policy else None
    return TeamBatch(
        obs=obs,
        state=state,
        actions=actions,
        alive=alive,
        reward=reward.sum(-1),
        agent_reward=reward,
        terminated=jnp.ones(shape),
        next_obs=obs,
        next_state=state,
        next_alive=alive,
        clock=clock,
        next_clock=clock - 0.01,
        weights=jnp.ones(shape),
        last_actions=last,
    )


def greedy_error(algo, actor, data) -> float:
    obs, _, alive, target, _ = data
    error = jnp.sum((algo.policy(actor, obs, None) - target) ** 2, -1)
    return float(jnp.sum(error * alive) / jnp.sum(alive))


def blind_error(data, grid: bool) -> float:
    """The error of the best constant action: the mean target, or the best grid action."""
    _, _, alive, target, _ = data
    weights = alive / alive.sum()
    if grid:
        grid_actions = discrete.to_action(jnp.arange(discrete.NUM_ACTIONS))
        errors = jnp.sum((target[..., None, :] - grid_actions) ** 2, -1)  # [S, N, 9]
        return float(jnp.min(jnp.sum(errors * weights[..., None], (0, 1))))
    mean = jnp.sum(target * weights[..., None], (0, 1))
    return float(jnp.sum(jnp.sum((target - mean) ** 2, -1) * weights))


def learn(name: str, task, updates: int) -> tuple[float, float, float]:
    """(greedy error before, after `updates` of the algorithm's own updates, the best blind
    policy's error) on the test states, the algorithm `name` with its default config, but
    MAPPO and IPPO learning from the team reward (their default is each agent's own)."""
    env, train, test = task
    config = getattr(TrainConfig(), name)
    if name in ("mappo", "ippo"):
        config = dataclasses.replace(config, reward="team")
    algo = config.build(env.obs_dim, env.n_agents * GLOBAL_DIM, TEAM)
    shape = (T, BATCH) if algo.on_policy else (BATCH,)

    def step(state, xs):
        key, i = xs
        progress = i.astype(jnp.float32) / updates  # the run's schedules over the test
        key_batch, key_update = jax.random.split(key)
        batch = team_batch(algo, algo.policy_params(state), train, key_batch, progress, shape)
        return algo.update(state, batch, key_update, progress)[0], None

    state = algo.init(jax.random.key(0))
    before = greedy_error(algo, algo.policy_params(state), test)
    run = jax.jit(lambda s, xs: jax.lax.scan(step, s, xs), compiler_options=OPTIMISED)
    state, _ = run(state, (jax.random.split(jax.random.key(2), updates), jnp.arange(updates)))
    after = greedy_error(algo, algo.policy_params(state), test)
    return before, after, blind_error(test, grid=name in GRID)


def assert_learns(name: str, task, updates: int) -> None:
    """`learn`, then the pass rule: the greedy error under PASS times the blind policy's."""
    before, after, blind = learn(name, task, updates)
    print(f"{name}: greedy error {before:.3f} -> {after:.3f}, blind {blind:.3f}")
    assert after < PASS * blind, f"{name}: {before:.3f} -> {after:.3f}, blind {blind:.3f}"


def fit_grid_actor(task, loss: str, updates: int, table: bool = False) -> tuple[float, float]:
    """(greedy error, the share of the held-out agent-states, or with `table` the train ones,
    that take the most common greedy action) after `updates` steps of COMA's actor network
    and optimiser, with its default config, on batches of the train states, of `loss`:

    - "coma": COMA's actor loss (`coma.actor_loss`, the counterfactual advantage, its ε
      schedule over the test) fed the true action values in place of its critic's. Agent i's
      value of grid action a is −|a − pursuit(o_i)|², the team reward with agent i acting a,
      less its teammates' terms (which the counterfactual advantage cancels);
    - "cross_entropy": the cross-entropy of the softmax policy to each agent's best grid
      action.

    With `table`, the policy is a table of logits, one row per train agent-state, from zero,
    in place of the network shared by every state, and the optimiser's step is 100 times
    COMA's (under RMSprop a logit of the table moves about one step an update, where the
    network's move by many weights' steps); a table cannot generalise, so it is scored on the
    train states.
    """
    env, train, test = task
    config = TrainConfig().coma
    if table:
        params = jnp.zeros(train[2].shape + (discrete.NUM_ACTIONS,))
        logits = lambda p, rows: p[rows]
        test = train
    else:
        actor_def, params = networks.split(coma.make_actor(config, env.obs_dim, networks.Rngs(0)))
        logits = lambda p, rows: networks.merge(actor_def, p)(train[0][rows])
    tx = coma.rmsprop(config.actor_lr * (100 if table else 1), config.grad_clip)
    grid = discrete.to_action(jnp.arange(discrete.NUM_ACTIONS))

    def objective(p, key, progress):
        key_rows, key_act = jax.random.split(key)
        rows = jax.random.randint(key_rows, (T * BATCH,), 0, train[0].shape[0])
        obs, _, alive, target, _ = (x[rows] for x in train)
        values = -jnp.sum((grid - target[..., None, :]) ** 2, -1)  # [B, N, 9]
        if loss == "cross_entropy":
            log_p = jax.nn.log_softmax(logits(p, rows), -1)
            best = discrete.taken(log_p, jnp.argmax(values, -1))
            return -jnp.sum(best * alive) / jnp.sum(alive)
        epsilon = config.epsilon(progress)
        pi = lambda a, _: distrax.Categorical(
            probs=(1 - epsilon) * jax.nn.softmax(logits(a, rows), -1)
            + epsilon / discrete.NUM_ACTIONS
        )
        actions = discrete.to_action(pi(p, obs).sample(seed=key_act))
        batch = types.SimpleNamespace(obs=obs, actions=actions, alive=alive)
        return coma.actor_loss(pi, p, batch, values, config.entropy_coef)[0]

    def step(carry, xs):
        p, opt = carry
        grads = jax.grad(objective)(p, *xs)
        updates_, opt = tx.update(grads, opt, p)
        return (optax.apply_updates(p, updates_), opt), None

    xs = (jax.random.split(jax.random.key(3), updates), jnp.arange(updates) / updates)
    (params, _), _ = jax.jit(lambda c: jax.lax.scan(step, c, xs))((params, tx.init(params)))
    _, _, alive, target, _ = test
    if table:
        greedy = jnp.argmax(params, -1)
    else:
        greedy = jnp.argmax(networks.merge(actor_def, params)(test[0]), -1)
    error = jnp.sum((discrete.to_action(greedy) - target) ** 2, -1)
    counts = np.bincount(np.asarray(greedy)[np.asarray(alive)], minlength=discrete.NUM_ACTIONS)
    return float(jnp.sum(error * alive) / jnp.sum(alive)), float(counts.max() / counts.sum())
