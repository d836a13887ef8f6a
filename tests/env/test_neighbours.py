"""The grid neighbour search: its candidates hold every pair within radar range, and the env
with it steps exactly as with the dense table (floats to rounding), overflowing windows
included; the capture uniforms of the pairs; the fallback under vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.env import EnvParams, PursuitEvasion, density_scaled, neighbours
from jaxswarm.env.pursuit_evasion import GRID_FROM_AGENTS

N = 20  # a side


def _scattered(n, half, seed, clusters=0):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-half, half, (2 * n, 2))
    if clusters:  # some UAVs bunched within a cell: windows overflow
        pos[:clusters] = rng.normal(0, 30, (clusters, 2))
    alive = rng.uniform(size=2 * n) > 0.2
    return jnp.asarray(pos, jnp.float32), jnp.asarray(alive)


@pytest.mark.parametrize("seed", range(4))
def test_candidates_hold_every_live_pair_within_radar_range(seed):
    pos, alive = _scattered(N, 1500, seed)
    radar = 400.0
    cand = jax.jit(neighbours.candidates, static_argnums=(3, 4))(pos, alive, radar, 7, 12)
    assert not bool(cand.overflow)
    idx = np.asarray(cand.of(jnp.arange(2 * N, dtype=jnp.float32)[None])[0]).astype(int)
    found = np.zeros((2 * N, 2 * N), bool)  # [observer, candidate]
    cols = np.broadcast_to(np.arange(2 * N), idx.shape)
    found[cols[np.asarray(cand.valid)], idx[np.asarray(cand.valid)]] = True
    p, a = np.asarray(pos), np.asarray(alive)
    dist = np.linalg.norm(p[None] - p[:, None], axis=-1)
    within = (dist < radar) & a[None] & a[:, None] & ~np.eye(2 * N, dtype=bool)
    assert within.sum() > 0 and not np.any(within & ~found[:, :])
    assert not np.any(found & ~a[None, :])  # the dead are no one's candidates
    per_row = np.asarray(cand.valid).sum(0)
    assert per_row.max() <= 3 * 12 and np.all(found.sum(1) == per_row)  # each once


def test_a_crowded_window_is_flagged():
    pos, alive = _scattered(N, 1500, 0, clusters=15)
    alive = jnp.ones_like(alive)
    assert bool(neighbours.candidates(pos, alive, 400.0, 7, 12).overflow)


def _steps(env, params, state, steps, seed):
    """The outputs of `steps` steps of random actions from `state`."""
    rng = np.random.default_rng(seed)
    actions = jnp.asarray(rng.uniform(-1, 1, (steps, env.n_agents, 2)), jnp.float32)

    def body(s, x):
        key, a = x
        obs, s2, reward, done, info = env.step(key, s, a, params)
        return s2, (obs, reward, done, s2.alive, info)

    keys = jax.random.split(jax.random.key(seed), steps)
    return jax.jit(lambda s: jax.lax.scan(body, s, (keys, actions))[1])(state)


def test_the_grid_env_steps_as_the_dense_env():
    """Both starts, in the density-scaled arena: scattered (the grid's windows hold every
    neighbour) and in formation with a small capacity (the windows overflow and those steps
    use the dense table); every output over an episode, the locks table included."""
    dense = PursuitEvasion(N, N, search="dense")
    params = density_scaled(EnvParams(), N)
    for scatter, capacity in ((1.0, 12), (0.0, 16)):
        grid = PursuitEvasion(N, N, search="grid", capacity=capacity)
        p = params.replace(spawn_scatter=scatter)
        obs_d, state = jax.jit(dense.reset)(jax.random.key(3), p)
        obs_g, _ = jax.jit(grid.reset)(jax.random.key(3), p)
        np.testing.assert_allclose(obs_g, obs_d, rtol=1e-5, atol=2e-4)
        out_d, out_g = _steps(dense, p, state, 60, 1), _steps(grid, p, state, 60, 1)
        fell_back = np.asarray(out_g[4].pop("dense_pairs"))
        assert np.asarray(out_d[4].pop("dense_pairs")).all()
        for got, want in zip(jax.tree.leaves(out_g), jax.tree.leaves(out_d), strict=True):
            got, want = np.asarray(got), np.asarray(want)
            if got.dtype.kind == "f":
                # arccos near cos = ±1 turns one ulp of a cosine into 1e-4 of an angle
                np.testing.assert_allclose(got, want, rtol=1e-5, atol=2e-4)
            else:
                np.testing.assert_array_equal(got, want)
        alive = np.asarray(out_d[3])
        assert alive[-1].sum() < alive[0].sum()  # the episode had captures
        if scatter:
            assert not fell_back.any()  # every step searched the grid
        else:
            assert fell_back.any() and not fell_back.all(), fell_back


def test_auto_searches_a_grid_for_large_swarms_in_the_density_scaled_arena_only():
    """Where docs/benchmarks.md measured the grid faster: from 500 a side in the scaled arena
    (1.94x); in the fixed 2 km arena the grid falls back every step and only adds its cost."""
    half = GRID_FROM_AGENTS // 2
    assert PursuitEvasion(15, 15).search == "dense"
    assert PursuitEvasion(half, half).search == "dense"  # fixed arena: 0.66x at 500 a side
    scaled = PursuitEvasion(half, half, arena="density_scaled")
    assert scaled.search == "grid"
    assert PursuitEvasion(half - 1, half - 1, arena="density_scaled").search == "dense"
    assert scaled.default_params.arena_half_size == pytest.approx(
        density_scaled(EnvParams(), half).arena_half_size
    )
    assert PursuitEvasion(half, half).default_params == EnvParams()
    with pytest.raises(ValueError, match="search must be auto, dense or grid"):
        PursuitEvasion(search="kd")
    with pytest.raises(ValueError, match="arena must be one of"):
        PursuitEvasion(arena="big")


def test_pair_uniforms_are_uniform_distinct_and_keyed():
    n = 400
    seed = jnp.array([12345, 678], jnp.uint32)
    rows, cols = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    u = np.asarray(neighbours.pair_uniforms(seed, rows, cols, n))
    assert u.min() >= 0 and u.max() < 1
    assert abs(u.mean() - 0.5) < 0.005 and abs((u >= 0.8).mean() - 0.2) < 0.005
    assert not np.allclose(u, u.T)  # (j, i) and (i, j) are different draws
    other = np.asarray(neighbours.pair_uniforms(seed + 1, rows, cols, n))
    assert abs(np.corrcoef(u.ravel(), other.ravel())[0, 1]) < 0.01


def test_unless_computes_only_where_it_must_under_vmap():
    runs = []

    def run(flag, value):
        def compute(x):
            jax.debug.callback(lambda: runs.append(1))  # counts the runs of the body
            return x + 100.0

        return neighbours.unless(flag, compute, value, value)

    step = jax.jit(jax.vmap(run))
    out = jax.block_until_ready(step(jnp.array([False, True, False]), jnp.arange(3.0)))
    np.testing.assert_array_equal(out, [0.0, 101.0, 2.0])
    assert runs
    runs.clear()
    out = jax.block_until_ready(step(jnp.array([False, False, False]), jnp.arange(3.0)))
    np.testing.assert_array_equal(out, [0.0, 1.0, 2.0])
    assert not runs  # no env needed it: the dense fallback never ran
