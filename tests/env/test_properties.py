"""Invariants over random and extreme states (hypothesis), jit/vmap agreement, no retracing."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxswarm.env import AutoReset, EnvParams, PursuitEvasion, validate_params
from tests.helpers import ALWAYS, NEVER, jitted, make_state, mirror, quiet_params, swap_camps

N = 3
ENV = PursuitEvasion(N, N)
STEP = jax.jit(ENV.step)
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

angle = st.floats(-3.14159, 3.14159, allow_nan=False)


@st.composite
def states(draw, n=2 * N, clustered=False):
    span = 60.0 if clustered else 1200.0
    c = st.floats(-span, span, allow_nan=False)
    pos = [[draw(c), draw(c)] for _ in range(n)]
    if clustered and draw(st.booleans()):
        pos[1] = list(pos[0])  # coincident UAVs
    heading = [draw(angle) for _ in range(n)]
    speed = [draw(st.floats(15, 25)) for _ in range(n)]
    roll = [draw(st.floats(-0.5235, 0.5235)) for _ in range(n)]
    alive = [draw(st.booleans()) for _ in range(n)]
    return make_state(pos, heading, speed=speed, roll=roll, alive=alive, t=draw(st.integers(0, 99)))


actions = st.lists(
    st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=2, max_size=2),
    min_size=2 * N,
    max_size=2 * N,
)


@SETTINGS
@given(s=st.one_of(states(), states(clustered=True)), a=actions, seed=st.integers(0, 2**31))
def test_step_outputs_finite_and_bounded(s, a, seed):
    p = EnvParams()
    obs, s2, reward, done, info = STEP(jax.random.key(seed), s, jnp.asarray(a), p)
    for x in (obs, s2.pos, s2.heading, reward):
        assert bool(jnp.all(jnp.isfinite(x)))
    live = s.alive
    assert bool(jnp.all((s2.speed >= p.speed_min - 1e-4) & (s2.speed <= p.speed_max + 1e-4)))
    assert bool(jnp.all(jnp.abs(s2.roll) <= p.roll_max + 1e-6))
    assert bool(jnp.all((s2.heading > -np.pi - 1e-6) & (s2.heading <= np.pi + 1e-6)))
    # The dead stay dead, do not move and earn nothing; nobody is revived.
    assert not bool(jnp.any(s2.alive & ~live))
    np.testing.assert_array_equal(
        np.asarray(s2.pos)[~np.asarray(live)], np.asarray(s.pos)[~np.asarray(live)]
    )
    assert bool(jnp.all(jnp.where(live, True, reward == 0)))
    assert bool(jnp.all(jnp.where(s2.alive[:, None], True, obs == 0)))
    assert int(s2.t) == int(s.t) + 1
    locks = info["locks"]
    assert bool(jnp.all(locks[:N, :N] == 0)) and bool(jnp.all(locks[N:, N:] == 0))
    assert bool(jnp.all(jnp.where(live[:, None] & live[None, :], True, locks == 0)))


@SETTINGS
@given(s=st.one_of(states(), states(clustered=True)), threshold=st.sampled_from([ALWAYS, NEVER]))
def test_mirror_swaps_rewards_and_observations(s, threshold):
    p = quiet_params(catch_threshold=threshold)
    a = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, (2 * N, 2)), jnp.float32)
    obs, s2, reward, done, info = STEP(jax.random.key(0), s, a, p)
    obs_m, s2_m, reward_m, done_m, info_m = STEP(
        jax.random.key(0), mirror(s, N), swap_camps(a, N), p
    )
    np.testing.assert_allclose(reward_m, swap_camps(reward, N), atol=2e-3)
    np.testing.assert_allclose(obs_m, swap_camps(obs, N), atol=2e-3)
    assert bool(done) == bool(done_m)
    w, w_m = int(info["winner"]), int(info_m["winner"])
    assert w_m == ({0: 1, 1: 0}.get(w, w))


def test_extreme_states_stay_finite():
    p = EnvParams()
    s = make_state([[0.0, 0.0]] * (2 * N), 0.0, speed=15.0, roll=np.pi / 6)
    obs, s2, reward, _, _ = STEP(jax.random.key(0), s, jnp.full((2 * N, 2), 1e30), p)
    assert bool(jnp.all(jnp.isfinite(obs))) and bool(jnp.all(jnp.isfinite(reward)))


def test_jit_matches_eager():
    env = PursuitEvasion(1, 1)
    p = EnvParams()
    obs, s = env.reset(jax.random.key(0), p)
    s = s.replace(pos=jnp.array([[0.0, 0.0], [60.0, 10.0]]))
    a = jnp.array([[0.3, -0.7], [1.0, 0.2]])
    eager = env.step(jax.random.key(2), s, a, p)
    compiled = jax.jit(env.step)(jax.random.key(2), s, a, p)
    chex.assert_trees_all_close(eager, compiled, atol=1e-5)


def test_vmap_matches_loop():
    p = EnvParams()
    keys = jax.random.split(jax.random.key(0), 4)
    obs, s = jax.jit(jax.vmap(ENV.reset, in_axes=(0, None)))(keys, p)
    a = jax.random.uniform(jax.random.key(1), (4, 2 * N, 2), minval=-1, maxval=1)
    batched = jax.jit(jax.vmap(ENV.step, in_axes=(0, 0, 0, None)))(keys, s, a, p)
    for i in range(4):
        single = STEP(keys[i], jax.tree.map(lambda x: x[i], s), a[i], p)
        chex.assert_trees_all_close(jax.tree.map(lambda x: x[i], batched), single, atol=1e-5)


def test_vmap_over_params():
    p = EnvParams()
    batch = jax.tree.map(lambda x: jnp.stack([x, x]), p)
    batch = batch.replace(catch_range=jnp.array([100.0, 10.0]))
    s = make_state(
        [[0.0, 0.0], [900, 900], [-900, 900], [50.0, 0.0], [900, -900], [-900, -900]], 0.0
    )
    out = jax.vmap(STEP, in_axes=(None, None, None, 0))(
        jax.random.key(0), s, jnp.zeros((2 * N, 2)), batch
    )
    locks = out[4]["locks"]
    assert int(locks[0, 0, N]) >= 1 and int(locks[1, 0, N]) == 0


def test_no_retrace_when_param_values_change():
    calls = []

    @jax.jit
    def step(key, state, actions, params):
        calls.append(1)
        return ENV.step(key, state, actions, params)

    obs, s = ENV.reset(jax.random.key(0), EnvParams())
    for p in (
        EnvParams(),
        EnvParams(catch_range=50.0, max_steps=20, dt=0.25),
        EnvParams(noise_pos_std=0.0, arena_half_size=0.0),
    ):
        step(jax.random.key(1), s, jnp.zeros((2 * N, 2)), p)
    assert len(calls) == 1


def test_autoreset_starts_a_new_episode_and_keeps_the_final_step():
    env = AutoReset(ENV)
    p = quiet_params(catch_threshold=NEVER, max_steps=1)
    obs, s = jitted(ENV, "reset")(jax.random.key(0), p)
    key = jax.random.key(5)
    obs2, s2, reward, done, info = jax.jit(env.step)(key, s, jnp.zeros((2 * N, 2)), p)
    assert bool(done) and int(s2.t) == 0 and int(info["final_state"].t) == 1
    np.testing.assert_allclose(obs2, jitted(ENV, "observe")(s2, p), atol=1e-6)
    final = STEP(jax.random.split(key)[0], s, jnp.zeros((2 * N, 2)), p)
    np.testing.assert_allclose(info["final_obs"], final[0], atol=1e-6)
    assert not np.allclose(info["final_obs"], obs2)


def test_autoreset_passes_through_when_not_done():
    env = AutoReset(ENV)
    p = quiet_params(catch_threshold=NEVER)
    obs, s = jitted(ENV, "reset")(jax.random.key(0), p)
    obs2, s2, _, done, info = jax.jit(env.step)(jax.random.key(1), s, jnp.zeros((2 * N, 2)), p)
    assert not bool(done) and int(s2.t) == 1
    np.testing.assert_allclose(obs2, info["final_obs"], atol=1e-6)


@pytest.mark.parametrize(
    "n_red,n_blue,n_obs,n_allies", [(1, 1, 5, 4), (1, 3, 8, 0), (40, 60, 5, 4), (2, 2, 0, 0)]
)
def test_any_team_sizes(n_red, n_blue, n_obs, n_allies):
    env = PursuitEvasion(n_red, n_blue, n_obs, n_allies)
    obs, s = jitted(env, "reset")(jax.random.key(0), env.default_params)
    assert obs.shape == (n_red + n_blue, env.obs_dim)
    a = jnp.zeros((env.n_agents, 2))
    obs, s, reward, done, info = jitted(env, "step")(jax.random.key(1), s, a, env.default_params)
    assert reward.shape == (n_red + n_blue,) and info["locks"].shape == (env.n_agents,) * 2
    assert bool(jnp.all(jnp.isfinite(obs)))


def test_reset_formation_faces_off():
    p = EnvParams()
    env = PursuitEvasion()
    obs, s = jitted(env, "reset")(jax.random.key(0), p)
    red, blue = np.asarray(s.pos[:15]), np.asarray(s.pos[15:])
    gap = blue.mean(0) - red.mean(0)
    np.testing.assert_allclose(gap, [700, 0], atol=30)
    assert np.all(np.abs(s.heading[:15]) < 0.21)
    assert np.all(np.abs(np.abs(s.heading[15:]) - np.pi) < 0.21)
    assert bool(jnp.all(s.alive)) and int(s.t) == 0
    assert np.all(np.abs(np.asarray(s.pos)) < p.arena_half_size)


def test_scattered_reset_fills_the_arena_and_leaves_the_formation_stream_alone():
    p = EnvParams()
    env = PursuitEvasion()
    keys = jax.random.split(jax.random.key(1), 400)
    reset = jax.jit(jax.vmap(env.reset_state, in_axes=(0, None)))
    formation, mixed = reset(keys, p), reset(keys, p.replace(spawn_scatter=0.5))
    moved = np.any(np.asarray(formation.pos != mixed.pos), axis=(1, 2))
    # binomial(400, 0.5): 160..240 holds with probability > 1 - 1e-4
    assert 160 <= moved.sum() <= 240
    # the episodes that start in formation are exactly the formation starts
    np.testing.assert_array_equal(mixed.pos[~moved], formation.pos[~moved])
    np.testing.assert_array_equal(mixed.heading[~moved], formation.heading[~moved])
    pos, heading = np.asarray(mixed.pos[moved]), np.asarray(mixed.heading[moved])
    assert np.abs(pos).max() <= 0.9 * p.arena_half_size
    assert np.abs(pos).max() > 0.8 * p.arena_half_size  # the whole square, not a formation
    counts = np.histogram(heading[:, :15], bins=4, range=(-np.pi, np.pi))[0]
    assert counts.min() > 0.2 * counts.sum()  # red faces every way, not just +x
    assert bool(jnp.all(mixed.alive)) and int(jnp.max(mixed.t)) == 0


@pytest.mark.parametrize(
    "bad,match",
    [
        (dict(catch_range=500.0), "catch_range < radar_range"),
        (dict(dt=0.0), "dt must be > 0"),
        (dict(speed_init=30.0), "speed_min <= speed_init"),
        (dict(noise_pos_std=-1.0), "noise_pos_std must be >= 0"),
        (dict(substeps=0), "substeps"),
        (dict(spawn_scatter=1.5), "spawn_scatter <= 1"),
        (dict(spawn_scatter=-0.1), "spawn_scatter must be >= 0"),
    ],
)
def test_validate_params_rejects_bad_values(bad, match):
    with pytest.raises(ValueError, match=match):
        validate_params(EnvParams(**bad))
    validate_params(EnvParams())


@pytest.mark.parametrize("kwargs", [dict(n_red=0), dict(n_obs=-1), dict(n_blue=2.5)])
def test_env_rejects_bad_sizes(kwargs):
    with pytest.raises(ValueError, match="PursuitEvasion"):
        PursuitEvasion(**kwargs)


SIZES = {"1v1": PursuitEvasion(1, 1), "1v30": PursuitEvasion(1, 30), "3v3": ENV}


@st.composite
def extreme_params(draw):
    """Valid but extreme params: no speed range, tiny or huge time steps and ranges, a full
    half-plane catch cone, roll near its limit, no noise or much, a small arena."""
    speed = draw(st.sampled_from([(20.0, 20.0, 20.0), (1e-3, 1e-3, 1e-3), (1.0, 1.0, 300.0)]))
    catch = draw(st.sampled_from([1e-3, 100.0, 399.0]))
    p = EnvParams(
        speed_min=speed[0], speed_init=speed[1], speed_max=speed[2],
        dt=draw(st.sampled_from([1e-3, 0.5, 10.0])),
        radar_range=catch * draw(st.sampled_from([1.0001, 4.0])),
        catch_range=catch,
        catch_angle=draw(st.sampled_from([1e-3, np.pi / 6, np.pi])),
        roll_max=draw(st.sampled_from([1e-3, np.pi / 6, 1.5])),
        noise_pos_std=draw(st.sampled_from([0.0, 50.0])),
        noise_heading_std=draw(st.sampled_from([0.0, 1.0])),
        arena_half_size=draw(st.sampled_from([10.0, 1000.0])),
        spawn_scatter=draw(st.sampled_from([0.0, 1.0])),
        catch_threshold=draw(st.sampled_from([ALWAYS, 0.8, NEVER])),
    )  # fmt: skip
    return validate_params(p)


@SETTINGS
@given(size=st.sampled_from(sorted(SIZES)), p=extreme_params(), seed=st.integers(0, 2**31))
def test_extreme_params_and_team_sizes_stay_finite(size, p, seed):
    """1v1, 1v30 and 3v3 under extreme valid params: ten steps of random actions from a reset
    give finite observations, rewards and states, speeds within their (possibly empty) range."""
    env = SIZES[size]
    key = jax.random.key(seed)
    obs, s = jitted(env, "reset")(key, p)
    step = jitted(env, "step")
    for t in range(10):
        a = jax.random.uniform(jax.random.fold_in(key, t), (env.n_agents, 2), minval=-1, maxval=1)
        obs, s, reward, done, info = step(jax.random.fold_in(key, 100 + t), s, a, p)
        for x in (obs, s.pos, s.heading, s.speed, s.roll, reward):
            assert bool(jnp.all(jnp.isfinite(x))), (t, x)
        tol = 1e-3 * max(1.0, p.speed_max)
        assert bool(jnp.all((s.speed >= p.speed_min - tol) & (s.speed <= p.speed_max + tol)))
        if bool(done):
            break
