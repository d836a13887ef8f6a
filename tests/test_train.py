"""The self-play trainer (SPEC §2.4) on a tiny config: one compile for the module."""

import chex
import jax
import numpy as np
import pytest

from jaxswarm import opponents
from jaxswarm.train import make_train, sides, team_view, unsides
from tests.helpers import tiny_config
from tests.tiny import TINY

kernel = lambda actor: np.asarray(actor["mlp"]["layers"][0]["kernel"].value)


@pytest.fixture(scope="module")
def run():
    trainer = make_train(TINY)
    chunk = jax.jit(chex.assert_max_traces(trainer.chunk, n=1))
    state = trainer.init(jax.random.key(0))
    states, metrics = [state], []
    for _ in range(3):
        state, m = chunk(state)
        states.append(state)
        metrics.append(jax.device_get(m))
    return trainer, states, metrics


def test_chunks_count_steps_and_updates_and_compile_once(run):
    trainer, states, metrics = run  # three chunks through one trace (assert_max_traces)
    per_chunk = TINY.steps_per_chunk
    assert [int(m["env_steps"]) for m in metrics] == [per_chunk, 2 * per_chunk, 3 * per_chunk]
    # warm-up (32 env steps = 2 iterations) without updates, then one update per iteration
    iters = TINY.iterations_per_chunk
    assert int(metrics[0]["updates"]) == iters - 2
    assert int(metrics[2]["updates"]) == 3 * iters - 2
    assert tiny_config(total_env_steps=3 * per_chunk).num_updates == int(metrics[2]["updates"])
    assert not np.allclose(kernel(states[0].algo.actor), kernel(states[3].algo.actor))
    assert all(np.isfinite(float(m["critic_loss"])) for m in metrics)


def test_opponent_pool_is_replaced_at_its_interval_and_keeps_the_initial_policy(run):
    trainer, states, _ = run
    # interval 64 env steps = 4 iterations of 16: three chunks of 96 give 288 // 64 = 4 swaps
    final = states[3].opponents
    assert int(final.swaps) == 3 * TINY.steps_per_chunk // 64
    assert int(final.last_swap) == 64 * int(final.swaps)
    snapshots = kernel(final.snapshots)
    np.testing.assert_array_equal(snapshots[0], kernel(states[0].algo.actor))  # initial, kept
    assert not np.allclose(snapshots[1], kernel(states[0].algo.actor))
    # the latest snapshot is a frozen learner, older than the live one
    latest = kernel(opponents.latest(final))
    assert not np.allclose(latest, kernel(states[3].algo.actor))


def test_buffer_keeps_the_real_final_state_on_truncation():
    """max_steps 3: the item of the last step has next_state.t == 3 (not the reset state) and
    terminated False, so the learner bootstraps from it."""
    trainer = make_train(tiny_config(**{"env.max_steps": 3}))
    state, _ = jax.jit(trainer.chunk)(trainer.init(jax.random.key(1)))
    buf = state.buffer.experience
    size = int(state.buffer.current_index)
    t_next = np.asarray(buf.next_state.t[0, :size])
    t_now = np.asarray(buf.state.t[0, :size])
    term = np.asarray(buf.terminated[0, :size])
    truncated = (t_next == 3) & ~term
    assert truncated.any()
    np.testing.assert_array_equal(t_now[truncated], 2)
    assert np.all(t_next == t_now + 1)  # next_state is never a reset state


def test_vmap_over_seeds_matches_single_runs_with_prioritised_replay():
    """A run vmapped over seeds is the single runs; prioritised replay changes the buffer
    inside the learning scan (priorities between updates), the part vmap must carry."""
    trainer = make_train(tiny_config(total_env_steps=96, **{"replay.prioritised": True}))
    keys = jax.random.split(jax.random.key(6), 2)
    both = jax.jit(jax.vmap(trainer.train))(keys)[0]
    one = jax.jit(trainer.train)(keys[1])[0]
    np.testing.assert_allclose(
        kernel(both.algo.actor)[1], kernel(one.algo.actor), rtol=2e-4, atol=2e-5
    )
    tree = lambda s: np.asarray(s.buffer.sum_tree_state.nodes)
    np.testing.assert_allclose(tree(both)[1], tree(one), rtol=2e-4, atol=2e-5)
    # every item enters at the running maximum priority; the updates gave the sampled ones
    # their TD errors, so the stored priorities are no longer all alike
    leaves = tree(one)[-(2**one.buffer.sum_tree_state.tree_depth) :]
    stored = leaves[leaves > 0]
    assert stored.size > 0 and np.unique(stored).size > 1


def test_mfac_on_the_same_trainer_with_exploring_starts_and_reward_options():
    """Another algorithm plugs in by name; the reward options reach the env, and exploring
    starts reach the training envs only (evaluation plays the formation game)."""
    config = tiny_config(
        algo="mfac",
        total_env_steps=96,
        **{"env.advantage_weight": 0.0, "env.advantage_range": 300.0},
        **{"selfplay.exploring_starts": 1.0},
    )
    trainer = make_train(config)
    assert float(trainer.params.advantage_weight) == 0.0
    assert float(trainer.params.advantage_range) == 300.0
    assert float(trainer.params.spawn_scatter) == 0.0
    state = trainer.init(jax.random.key(3))
    red_heading = np.asarray(state.env_state.heading[:, :2])
    assert np.abs(red_heading).max() > 0.5  # scattered: not the formation's 0 +- 0.2
    after, metrics = jax.jit(trainer.chunk)(state)
    assert int(metrics["updates"]) > 0 and np.isfinite(float(metrics["critic_loss"]))
    assert not np.allclose(kernel(state.algo.actor), kernel(after.algo.actor))


def test_sides_split_the_learner_and_opponent_rows_and_unsides_inverts():
    x = np.arange(4 * 6).reshape(4, 6)  # 4 envs, 3 a side
    learner, opponent = sides(x, 3)
    np.testing.assert_array_equal(learner, [x[0, :3], x[1, :3], x[2, 3:], x[3, 3:]])
    np.testing.assert_array_equal(opponent, [x[0, 3:], x[1, 3:], x[2, :3], x[3, :3]])
    np.testing.assert_array_equal(unsides(learner, opponent), x)


def test_team_view_reads_the_global_state_with_the_runs_params(run):
    """Positions in the team-centric state are scaled by the run's arena, not the default."""
    trainer, states, _ = run
    env = trainer.env
    buf = states[1].buffer.experience
    items = jax.tree.map(lambda x: x[0, :5], buf)
    obs = jax.jit(jax.vmap(env.observe, in_axes=(0, None)))(items.state, trainer.params)
    small = trainer.params.replace(arena_half_size=500.0)
    view = jax.jit(lambda p: team_view(env, p, items, obs, obs, 1, 0.1))
    views = [view(p) for p in (trainer.params, small)]
    dim = env.global_dim
    pos = lambda v: np.asarray(v.state).reshape(5, env.n_agents, dim)[..., :2]
    np.testing.assert_allclose(pos(views[1]), 2 * pos(views[0]), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(views[0].reward, 0.1 * np.asarray(items.reward)[:, 2:].sum(-1))
