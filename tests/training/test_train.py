"""The self-play trainer (docs/model.md §2.4) on a tiny config. The module compiles one chunk,
vmapped over seeds as `jaxswarm.run` runs it, of QMIX (a second algorithm on the trainer)."""

import chex
import jax
import numpy as np
import pytest

from jaxswarm.algos import discrete
from jaxswarm.training import opponents
from jaxswarm.training.train import make_train
from jaxswarm.training.views import sides, team_view, unsides
from tests.helpers import tiny_config

# QMIX (the trainer runs any algorithm alike; SMFMARL's run is the runner's tests'),
# prioritised replay (its priorities change inside the learning scan, which vmap must carry),
# 3-step episodes (truncation within every chunk), scattered starts and reward options
CONFIG = tiny_config(
    algo="qmix",
    **{"qmix.hidden": (8,), "qmix.mixer_embed": 4, "qmix.hyper_hidden": 4},
    **{"replay.prioritised": True, "env.max_steps": 3, "selfplay.exploring_starts": 1.0},
    **{"env.advantage_weight": 0.0, "env.advantage_range": 300.0},
)
kernel = lambda policy: np.asarray(policy["mlp"]["layers"][0]["kernel"].value)
actor = lambda state: kernel(state.algo.params["agent"])  # QMIX's policy parameters
tree = lambda state: np.asarray(state.buffer.sum_tree_state.nodes)


first = lambda tree: jax.tree.map(lambda x: x[0], tree)
# jitted: an eager vmapped init dispatches op by op, several times slower than compiling it
init_seeds = lambda trainer, seeds: jax.jit(jax.vmap(trainer.init))(jax.vmap(jax.random.key)(seeds))


@pytest.fixture(scope="module")
def run():
    """Three chunks of seeds 0 and 1 through one trace; the tests read seed 0's run."""
    trainer = make_train(CONFIG)
    chunk = jax.jit(jax.vmap(chex.assert_max_traces(trainer.chunk, n=1)))
    state = init_seeds(trainer, np.array([0, 1]))
    batched, metrics = [state], []
    for _ in range(3):
        state, m = chunk(state)
        batched.append(state)
        metrics.append(first(jax.device_get(m)))
    return trainer, [first(s) for s in batched], metrics, chunk, batched


def test_chunks_count_steps_and_updates_and_compile_once(run):
    trainer, states, metrics, *_ = run  # three chunks through one trace (assert_max_traces)
    per_chunk = CONFIG.steps_per_chunk
    assert [int(m["env_steps"]) for m in metrics] == [per_chunk, 2 * per_chunk, 3 * per_chunk]
    # warm-up (32 env steps = 2 iterations) without updates, then one update per iteration
    iters = CONFIG.iterations_per_chunk
    assert int(metrics[0]["updates"]) == iters - 2
    assert int(metrics[2]["updates"]) == 3 * iters - 2
    assert tiny_config(total_env_steps=3 * per_chunk).num_updates == int(metrics[2]["updates"])
    assert not np.allclose(actor(states[0]), actor(states[3]))
    assert all(np.isfinite(float(m["critic_loss"])) for m in metrics)


def test_opponent_pool_is_replaced_at_its_interval_and_keeps_the_initial_policy(run):
    trainer, states, *_ = run
    # interval 64 env steps = 4 iterations of 16: three chunks of 96 give 288 // 64 = 4 swaps
    final = states[3].opponents
    assert int(final.swaps) == 3 * CONFIG.steps_per_chunk // 64
    assert int(final.last_swap) == 64 * int(final.swaps)
    snapshots = kernel(final.snapshots)
    np.testing.assert_array_equal(snapshots[0], actor(states[0]))  # initial, kept
    assert not np.allclose(snapshots[1], actor(states[0]))
    # the latest snapshot is a frozen learner, older than the live one
    latest = kernel(opponents.latest(final))
    assert not np.allclose(latest, actor(states[3]))


def test_buffer_keeps_the_real_final_state_on_truncation(run):
    """max_steps 3: the item of the last step has next_state.t == 3 (not the reset state) and
    terminated False, so the learner bootstraps from it."""
    _, states, *_ = run
    buf = states[1].buffer.experience
    size = int(states[1].buffer.current_index)
    t_next = np.asarray(buf.next_state.t[0, :size])
    t_now = np.asarray(buf.state.t[0, :size])
    term = np.asarray(buf.terminated[0, :size])
    truncated = (t_next == 3) & ~term
    assert truncated.any()
    np.testing.assert_array_equal(t_now[truncated], 2)
    assert np.all(t_next == t_now + 1)  # next_state is never a reset state


def test_seeds_in_a_batch_are_independent_runs_with_prioritised_replay(run):
    """A seed's run does not depend on the seeds beside it in the vmapped batch, prioritised
    replay included (its priorities change inside the learning scan, which vmap must carry)."""
    trainer, states, _, chunk, batched = run
    other, _ = chunk(init_seeds(trainer, np.array([0, 2])))  # seed 0 beside seed 2
    parts = lambda s: (s.algo, s.buffer, s.opponents)
    for a, b in zip(jax.tree.leaves(parts(first(other))), jax.tree.leaves(parts(states[1]))):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-7)
    seed_1, seed_2 = (actor(s)[1] for s in (batched[1], other))
    assert not np.allclose(seed_1, actor(states[1]))
    assert not np.allclose(seed_2, seed_1)
    # every item enters at the running maximum priority; the updates gave the sampled ones
    # their TD errors, so the stored priorities are no longer all alike
    one = states[1]
    leaves = tree(one)[-(2**one.buffer.sum_tree_state.tree_depth) :]
    stored = leaves[leaves > 0]
    assert stored.size > 0 and np.unique(stored).size > 1


def test_a_discrete_algorithm_plugs_in_with_exploring_starts_and_reward_options(run):
    """Another algorithm than the default plugs in by name (every algorithm's own contract:
    tests/algos/test_interface.py), QMIX on the action grid: its warm-up and its learning
    play grid actions; the reward options reach the env, and exploring starts reach the
    training envs only (evaluation plays the formation game)."""
    trainer, states, *_ = run
    assert float(trainer.params.advantage_weight) == 0.0
    assert float(trainer.params.advantage_range) == 300.0
    assert float(trainer.params.spawn_scatter) == 0.0
    red_heading = np.asarray(states[0].env_state.heading[:, :2])
    assert np.abs(red_heading).max() > 0.5  # scattered: not the formation's 0 +- 0.2
    size = int(states[3].buffer.current_index)
    actions = np.asarray(states[3].buffer.experience.actions[0, :size])
    np.testing.assert_array_equal(discrete.to_action(discrete.to_index(actions)), actions)


def test_sides_split_the_learner_and_opponent_rows_and_unsides_inverts():
    x = np.arange(4 * 6).reshape(4, 6)  # 4 envs, 3 a side
    learner, opponent = sides(x, 3)
    np.testing.assert_array_equal(learner, [x[0, :3], x[1, :3], x[2, 3:], x[3, 3:]])
    np.testing.assert_array_equal(opponent, [x[0, 3:], x[1, 3:], x[2, :3], x[3, :3]])
    np.testing.assert_array_equal(unsides(learner, opponent), x)


def test_team_view_reads_the_global_state_with_the_runs_params(run):
    """Positions in the team-centric state are scaled by the run's arena, not the default."""
    trainer, states, *_ = run
    env = trainer.env
    buf = states[1].buffer.experience
    items = jax.tree.map(lambda x: x[0, :5], buf)
    obs = jax.jit(jax.vmap(env.observe, in_axes=(0, None)))(items.state, trainer.params)
    small = trainer.params.replace(arena_half_size=500.0)
    view = jax.jit(lambda p: team_view(env, p, items, obs, obs, 1, 0.1, True))
    views = [view(p) for p in (trainer.params, small)]
    dim = env.global_dim
    pos = lambda v: np.asarray(v.state).reshape(5, env.n_agents, dim)[..., :2]
    np.testing.assert_allclose(pos(views[1]), 2 * pos(views[0]), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(views[0].reward, 0.1 * np.asarray(items.reward)[:, 2:].sum(-1))


def test_team_view_reads_the_episode_clock_only_with_clock_on(run):
    trainer, states, *_ = run
    env, params = trainer.env, trainer.params
    items = jax.tree.map(lambda x: x[0, :5], states[1].buffer.experience)
    obs = jax.jit(jax.vmap(env.observe, in_axes=(0, None)))(items.state, params)
    on, off = (team_view(env, params, items, obs, obs, 0, 1.0, c) for c in (True, False))
    t = np.asarray(items.state.t)
    np.testing.assert_allclose(on.clock, (params.max_steps - t) / params.max_steps, rtol=1e-6)
    assert np.all(np.asarray(on.next_clock) < np.asarray(on.clock))
    np.testing.assert_array_equal(off.clock, 0.0)
    np.testing.assert_array_equal(off.next_clock, 0.0)
