"""What the algorithm tests share: the test sizes, random team batches (continuous, on the
grid, or as on-policy trajectories), the checks that a critic fits a fixed batch, and the
inputs of the hand-computed loss tests.

The algorithm test modules import these (`from tests.algos.conftest import ...`); each
module's own fixtures compile its algorithm once.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.algos import TeamBatch, discrete
from jaxswarm.env import GLOBAL_DIM
from tests.algos import credit

N, OBS, B = 4, 6, 8  # agents a side, observation width, batch
STATE = 2 * N * GLOBAL_DIM  # the team-centric global state of both camps
# one critic, no target smoothing, raw observations: targets a test can compute by hand
PLAIN = dict(egocentric=False, num_critics=1, target_noise=0.0)


def make_batch(key, terminated=0.0, reward=1.0) -> TeamBatch:
    """B random team transitions of N agents, the last agent dead before and after."""
    keys = jax.random.split(key, 6)
    alive = jnp.ones((B, N), bool).at[:, -1].set(False)
    return TeamBatch(
        obs=jax.random.normal(keys[0], (B, N, OBS)),
        state=jax.random.normal(keys[1], (B, STATE)),
        actions=jax.random.uniform(keys[2], (B, N, 2), minval=-1, maxval=1),
        alive=alive,
        reward=jnp.full(B, reward),
        agent_reward=jnp.full((B, N), reward / N),
        terminated=jnp.full(B, terminated),
        next_obs=jax.random.normal(keys[3], (B, N, OBS)),
        next_state=jax.random.normal(keys[4], (B, STATE)),
        next_alive=alive,
        clock=jnp.linspace(1.0, 0.3, B),
        next_clock=jnp.linspace(1.0, 0.3, B) - 0.01,
        weights=jnp.ones(B),
    )


def grid_batch(key, **kwargs) -> TeamBatch:
    """A `make_batch` whose actions lie on the grid (as a discrete algorithm's do)."""
    batch = make_batch(key, **kwargs)
    return batch._replace(actions=discrete.to_action(discrete.to_index(batch.actions)))


def as_trajectories(batch: TeamBatch) -> TeamBatch:
    """make_batch's B transitions as on-policy trajectories [2, B/2], with no last actions
    (episodes' first steps)."""
    batch = batch._replace(last_actions=jnp.zeros(batch.actions.shape[:-1] + (3,)))
    return jax.tree.map(lambda x: x.reshape((2, B // 2) + x.shape[1:]), batch)


def jit_update(algo, progress: float = 0.5):
    """algo.update jitted as (state, batch, key) -> ..., at `progress` of the run."""
    return jax.jit(lambda state, batch, key: algo.update(state, batch, key, jnp.float32(progress)))


def assert_critic_fits_a_fixed_batch(algo, state, seed: int) -> None:
    """200 updates on one terminal batch cut the critic loss tenfold (algo built with
    critic_lr 3e-3)."""
    update = jit_update(algo)
    batch = make_batch(jax.random.key(seed), terminated=1.0, reward=3.0)
    first = None
    for step in range(200):
        state, metrics, _ = update(state, batch, jax.random.key(step))
        first = float(metrics["critic_loss"]) if first is None else first
    assert float(metrics["critic_loss"]) < 0.1 * first


def assert_critic_fits_terminal_trajectories(algo, state, batch, steps: int, reward="team"):
    """`steps` updates on terminal trajectories cut the critic loss tenfold, and its targets
    are the rewards themselves (the on-policy algorithms): the team's, or ("agent") each
    agent's own."""
    update = jit_update(algo)
    losses = []
    for step in range(steps):
        state, metrics, _ = update(state, batch, jax.random.key(step))
        losses.append(float(metrics["critic_loss"]))
    assert losses[-1] < 0.1 * losses[0]
    rewards = batch.agent_reward if reward == "agent" else batch.reward
    np.testing.assert_allclose(float(metrics["target_mean"]), float(rewards.mean()), 1e-6)
    return state


# ------------------------------------------------------- hand-computed losses' test inputs
GAMMA, K = 0.9, 3  # a discount, and coalition samples
CRITICS = jnp.array([1.0, 0.5])  # two stand-in critics' "params", stacked


def close(got, want):
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5, atol=1e-5)


def batch_with_variety(key, grid=False) -> TeamBatch:
    """make_batch (or grid_batch) with agent 0 removed in some steps, some terminal steps,
    random rewards and importance weights."""
    batch = (grid_batch if grid else make_batch)(key)
    keys = jax.random.split(jax.random.fold_in(key, 1), 3)
    gone = jnp.arange(B) % 3 == 0
    return batch._replace(
        next_alive=batch.next_alive.at[:, 0].set(~gone),
        terminated=(jnp.arange(B) % 4 == 1).astype(jnp.float32),
        reward=jax.random.normal(keys[0], (B,)),
        agent_reward=jax.random.normal(keys[1], (B, N)),
        weights=jax.random.uniform(keys[2], (B,), minval=0.5, maxval=1.5),
    )


def host(batch: TeamBatch) -> TeamBatch:
    """A batch as NumPy arrays, for hand computations."""
    return jax.tree.map(np.asarray, batch)


def random_actions(seed: int, shape=(B, N, 2)):
    return jax.random.uniform(jax.random.key(seed), shape, minval=-1, maxval=1)


def mean_of(x, rows):
    """The mean of x's rows `rows` (zeros for none)."""
    return x[rows].mean(0) if len(rows) else np.zeros(x.shape[-1])


def softmax_np(x):
    e = np.exp(x - x.max())
    return e / e.sum()


@pytest.fixture(scope="module")
def credit_task():
    """The credit task's states (`tests/algos/credit.py`), built once per learning module."""
    return credit.make_task()
