"""The trainer's on-policy data path on a tiny config: MAPPO learns from the learner's own
trajectories of each collection phase (no replay buffer), its state checkpoints, and its
policy plays a discrete one."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.algos import discrete
from jaxswarm.env import GLOBAL_DIM, PursuitEvasion
from jaxswarm.evaluation.rollout import play_episode
from jaxswarm.runs.load import load_policy
from jaxswarm.runs.rundir import RunDir
from jaxswarm.training.train import make_collect, make_train
from jaxswarm.training.views import Item, learner_trajectories
from tests.helpers import tiny_config

CONFIG = tiny_config(
    algo="mappo",
    **{"mappo.actor_hidden": (8,), "mappo.critic_hidden": (8,), "mappo.num_minibatches": 2},
    **{"env.max_steps": 3, "mappo.rollout_len": 4},  # a phase of at least one episode
)
policy_kernel = lambda state: np.asarray(state.algo.actor["mean"]["layers"][0]["kernel"].value)


@pytest.fixture(scope="module")
def run():
    """Two chunks through one compiled chunk."""
    trainer = make_train(CONFIG)
    chunk = jax.jit(trainer.chunk)
    states, metrics = [jax.jit(trainer.init)(jax.random.key(0))], []
    for _ in range(2):
        state, m = chunk(states[-1])
        states.append(state)
        metrics.append(jax.device_get(m))
    return trainer, states, metrics


def test_on_policy_runs_learn_every_iteration_after_the_warm_up_without_a_buffer(run):
    trainer, states, metrics = run
    assert trainer.algo.on_policy and jax.tree.leaves(states[0].buffer) == []
    iters = CONFIG.iterations_per_chunk  # warm-up: 32 env steps = 2 iterations of 16
    assert [int(m["updates"]) for m in metrics] == [iters - 2, 2 * iters - 2]
    assert int(metrics[1]["env_steps"]) == 2 * CONFIG.steps_per_chunk
    for key in ("critic_loss", "actor_loss", "entropy", "clip_fraction"):
        assert all(np.isfinite(float(m[key])) for m in metrics), key
    assert float(metrics[1]["critic_loss"]) > 0
    assert not np.allclose(policy_kernel(states[0]), policy_kernel(states[2]))


def test_an_on_policy_run_checkpoints_and_its_policy_plays_a_discrete_one(run, tmp_path):
    """The state restores exactly; `load_policy` reads the continuous MAPPO policy back, and
    it plays a discrete (QMIX, grid) policy through the same rollout."""
    trainer, states, _ = run
    RunDir(str(tmp_path)).write_config(CONFIG)
    ckpt = RunDir(str(tmp_path)).checkpointer()
    policy = jax.tree.map(lambda x: x[None], trainer.policy(states[2]))  # one seed
    ckpt.save(2, states[2], policy)
    ckpt.wait()
    _, restored = ckpt.restore(states[0])
    ckpt.close()
    for a, b in zip(jax.tree.leaves(restored.algo), jax.tree.leaves(states[2].algo)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    mappo = load_policy(str(tmp_path))
    for a, b in zip(jax.tree.leaves(mappo[1]), jax.tree.leaves(trainer.policy(states[2]))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    qmix = tiny_config(algo="qmix").qmix.build(trainer.env.obs_dim, 4 * GLOBAL_DIM, 2)
    grid = (qmix.policy, qmix.policy_params(qmix.init(jax.random.key(1))))
    play = jax.jit(lambda key: play_episode(trainer.env, trainer.params, mappo, grid, key))
    episode = play(jax.random.key(2))
    assert int(episode.length) >= 1 and int(episode.winner) in (-2, -1, 0, 1)
    obs = trainer.env.observe(jax.tree.map(lambda x: x[0], episode.states), trainer.params)
    a_grid = np.asarray(grid[0](grid[1], obs[2:], None))
    np.testing.assert_array_equal(discrete.to_action(discrete.to_index(a_grid)), a_grid)
    assert np.all(np.abs(np.asarray(mappo[0](mappo[1], obs[:2], None))) < 1)


def test_learner_trajectories_read_red_in_the_first_half_and_blue_in_the_second():
    env = PursuitEvasion(2, 2, 2, 1)
    params = env.default_params.replace(max_steps=3)
    steps, envs = 2, 4
    state = jax.vmap(jax.vmap(env.reset, in_axes=(0, None)), in_axes=(0, None))(
        jax.random.split(jax.random.key(0), (steps, envs)), params
    )[1]
    t = jnp.array([[1, 2, 1, 2], [2, 3, 2, 3]])  # the next states' step counters
    next_state = state.replace(t=t)
    reward = jnp.arange(steps * envs * 4, dtype=jnp.float32).reshape(steps, envs, 4)
    terminated = jnp.array([[False, False, True, False], [False, False, False, False]])
    actions = jnp.zeros((steps, envs, 4, 2))
    items = Item(state, actions, reward, terminated, next_state)
    before = jnp.arange(steps * envs * 4 * 3, dtype=jnp.float32).reshape(steps, envs, 4, 3)
    learn = lambda items, before: learner_trajectories(env, params, items, before, 0.5, True)
    batch = jax.jit(learn)(items, before)
    assert batch.obs.shape == (steps, envs, 2, env.obs_dim)
    red, blue = reward[..., :2].sum(-1), reward[..., 2:].sum(-1)
    want = jnp.concatenate([red[:, :2], blue[:, 2:]], axis=1)
    np.testing.assert_allclose(np.asarray(batch.reward), 0.5 * np.asarray(want))
    last = jnp.concatenate([before[:, :2, :2], before[:, 2:, 2:]], axis=1)
    np.testing.assert_array_equal(np.asarray(batch.last_actions), np.asarray(last))
    # the return ends where a camp is eliminated (env 2, step 0) or at the time limit (the
    # next state's t reaches max_steps 3), where the game pays its outcome
    np.testing.assert_array_equal(np.asarray(batch.terminated), [[0, 0, 1, 0], [0, 1, 0, 1]])
    np.testing.assert_allclose(np.asarray(batch.clock), 1.0)  # every state at t = 0
    np.testing.assert_allclose(np.asarray(batch.next_clock), (3 - np.asarray(t)) / 3)


def test_an_on_policy_update_learns_from_a_whole_episode_of_staggered_envs():
    """The batch of an on-policy update (its defaults: a phase of one episode length) holds
    every step of the episode, and at each time step the envs are at different steps of
    theirs: the update sees every phase of the game at once, never one slice of envs that run
    in lockstep."""
    max_steps, num_envs = 12, 8
    config = tiny_config(
        algo="mappo",
        **{"mappo.actor_hidden": (8,), "mappo.critic_hidden": (8,)},
        **{"env.max_steps": max_steps, "collect.num_envs": num_envs, "total_env_steps": 768},
    )
    trainer = make_train(config)
    _, collect = make_collect(config, trainer.env, trainer.params, trainer.algo)

    @jax.jit
    def first_phase(key):
        key_init, key_collect = jax.random.split(key)
        state = trainer.init(key_init)
        *_, items, before, _ = collect(state, key_collect, jnp.float32(0.5), jnp.bool_(False))
        return learner_trajectories(trainer.env, trainer.params, items, before, 1.0, True).clock

    clock = np.asarray(first_phase(jax.random.key(0)))
    t = np.rint(max_steps * (1.0 - clock)).astype(int)  # [T, E] step counters
    assert t.shape == (max_steps, num_envs)
    assert set(t.ravel()) == set(range(max_steps))
    assert all(len(set(row)) > 1 for row in t), t
