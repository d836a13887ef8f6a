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

import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.algos import TeamBatch, discrete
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
    policy's error) on the test states, the algorithm `name` with its default config."""
    env, train, test = task
    algo = getattr(TrainConfig(), name).build(env.obs_dim, env.n_agents * GLOBAL_DIM, TEAM)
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
