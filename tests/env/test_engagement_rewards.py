"""Eq. 15-19 and the termination rules, on UAVs placed by hand (1v1 unless stated)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.env import PursuitEvasion
from tests.helpers import ALWAYS, NEVER, make_state, quiet_params

ENV = PursuitEvasion(1, 1)
STEP = jax.jit(ENV.step)
KEY = jax.random.key(0)
NO_ACTION = jnp.zeros((2, 2))


def run(state, env=ENV, step=STEP, **overrides):
    actions = jnp.zeros((env.n_agents, 2))
    overrides = {"advantage_range": 0.0, **overrides}  # eq. 18 as the paper writes it
    return step(KEY, state, actions, quiet_params(**overrides))


def tail_chase(gap):
    """Red at the origin heading +x, blue `gap` m ahead flying the same way."""
    return make_state([[0.0, 0.0], [gap, 0.0]], [0.0, 0.0])


def test_lock_rewards_by_hand():
    _, s, reward, done, info = run(tail_chase(50.0), catch_threshold=NEVER)
    # Both fly 10 m along +x: the gap stays 50 m, blue dead ahead of red (φ = 0), red right
    # behind blue (φ = π). Red: lock 0.2 + safe 0.05 + advantage; blue: idle -0.05, locked -0.2.
    # Advantage (eq. 18), one observed enemy, n_obs = 5:
    #   red:  [(π/6 - 0) + (π - π/6)] / 2π · (100 - 50)/100 / 5 = 0.5 · 0.5 / 5 = 0.05
    #   blue: [(π/6 - π) + (0 - π/6)] / 2π · 0.5 / 5 = -0.05
    np.testing.assert_allclose(reward, [0.2 + 0.05 + 0.05, -0.05 - 0.2 - 0.05], atol=1e-5)
    np.testing.assert_array_equal(info["locks"], [[0, 1], [0, 0]])
    assert not bool(done) and int(info["winner"]) == -2
    assert bool(jnp.all(s.alive))


def test_catch_with_threshold_zero_ends_the_episode():
    _, s, reward, done, info = run(tail_chase(50.0), catch_threshold=ALWAYS)
    # Red: catch 5·1, safe 0.05, win 20, and no advantage: the caught enemy is gone from its
    # observation. Blue: idle -0.05, caught -5, advantage -0.05 (red still seen), loss -20.
    np.testing.assert_allclose(reward, [25.05, -25.1], atol=1e-5)
    np.testing.assert_array_equal(info["locks"], [[0, 2], [0, 0]])
    np.testing.assert_array_equal(info["caught"], [False, True])
    np.testing.assert_array_equal(s.alive, [True, False])
    assert bool(done) and bool(info["terminated"]) and not bool(info["truncated"])
    assert int(info["winner"]) == 0


def test_miss_beyond_catch_range_has_negative_advantage():
    _, _, reward, _, info = run(tail_chase(150.0), catch_threshold=ALWAYS)
    # Observed (150 < radar 400) but not locked: idle -0.05 + safe 0.05 + advantage
    # 0.5 · (100 - 150)/100 / 5 = -0.05 (the paper's factor goes negative beyond D_catch).
    np.testing.assert_allclose(reward[0], -0.05, atol=1e-5)
    assert int(jnp.sum(info["locks"])) == 0
    # advantage_range (400 by default) replaces D_catch in the last factor:
    # 0.5 · (400 - 150)/400 / 5 = 0.0625
    _, _, reward, _, _ = run(tail_chase(150.0), catch_threshold=ALWAYS, advantage_range=400.0)
    np.testing.assert_allclose(reward[0], 0.0625, atol=1e-5)


def test_miss_outside_the_cone():
    # Blue 60 m away at 45° off red's nose: inside catch range, outside the 30° cone.
    s = make_state([[0.0, 0.0], [60.0, 60.0]], [0.0, np.pi / 4])
    _, _, _, _, info = run(s, catch_threshold=ALWAYS)
    assert int(jnp.sum(info["locks"])) == 0


def test_mutual_catch_is_a_draw():
    # Head-on at 50 m: both lock, both caught in the same step, nobody left.
    s = make_state([[0.0, 0.0], [50.0, 0.0]], [0.0, np.pi])
    _, s2, reward, done, info = run(s, catch_threshold=ALWAYS)
    np.testing.assert_array_equal(info["locks"], [[0, 2], [2, 0]])
    assert bool(done) and int(info["winner"]) == -1
    assert not bool(jnp.any(s2.alive))
    # catch +5, caught -5, advantage [(π/6 - 0) + (0 - π/6)]/2π = 0, draw 0.
    np.testing.assert_allclose(reward, [0.0, 0.0], atol=1e-5)


def test_leaving_the_arena_destroys_and_loses():
    s = make_state([[995.0, 0.0], [-500.0, 0.0]], [0.0, np.pi / 2])
    _, s2, reward, done, info = run(s, catch_threshold=NEVER)
    np.testing.assert_array_equal(info["out_of_arena"], [True, False])
    np.testing.assert_array_equal(s2.alive, [False, True])
    assert bool(info["terminated"]) and int(info["winner"]) == 1
    # Red: idle -0.05, destroyed -5, loss -20. Blue: idle -0.05, safe 0.05, win 20.
    np.testing.assert_allclose(reward, [-25.05, 20.0], atol=1e-5)


def test_arena_disabled_keeps_everyone():
    s = make_state([[995.0, 0.0], [-500.0, 0.0]], [0.0, np.pi / 2])
    _, s2, _, done, _ = run(s, catch_threshold=NEVER, arena_half_size=0.0)
    assert bool(jnp.all(s2.alive)) and not bool(done)


def test_truncation_winner_is_the_larger_camp():
    env = PursuitEvasion(2, 1)
    step = jax.jit(env.step)
    far = make_state([[-800.0, 0.0], [-800.0, 100.0], [800.0, 0.0]], [np.pi / 2] * 3, t=9)
    _, s, reward, done, info = run(far, env, step, catch_threshold=NEVER, max_steps=10)
    assert bool(info["truncated"]) and not bool(info["terminated"]) and int(s.t) == 10
    assert int(info["winner"]) == 0
    np.testing.assert_allclose(reward, [20.0, 20.0, -20.0], atol=1e-5)


def test_truncation_with_equal_camps_is_a_draw():
    far = make_state([[-800.0, 0.0], [800.0, 0.0]], [np.pi / 2, np.pi / 2], t=99)
    _, _, reward, done, info = run(far, catch_threshold=NEVER)
    assert bool(done) and bool(info["truncated"]) and int(info["winner"]) == -1
    np.testing.assert_allclose(reward, [0.0, 0.0], atol=1e-6)
    # draw_reward (a training option, 0 in the paper) goes to both camps on a draw only
    _, _, reward, _, _ = run(far, catch_threshold=NEVER, draw_reward=-7.0)
    np.testing.assert_allclose(reward, [-7.0, -7.0], atol=1e-6)
    going = far.replace(t=jnp.asarray(50, jnp.int32))
    _, _, reward, _, _ = run(going, catch_threshold=NEVER, draw_reward=-7.0)
    np.testing.assert_allclose(reward, [0.0, 0.0], atol=1e-6)


def test_not_done_before_max_steps():
    far = make_state([[-800.0, 0.0], [800.0, 0.0]], [np.pi / 2, np.pi / 2], t=98)
    _, _, _, done, info = run(far, catch_threshold=NEVER)
    assert not bool(done) and int(info["winner"]) == -2


def test_dead_uavs_do_not_lock_or_get_locked():
    env = PursuitEvasion(1, 2)
    step = jax.jit(env.step)
    # Red tails blue 0 (dead) at 50 m and blue 1 (alive) far away.
    s = make_state([[0.0, 0.0], [50.0, 0.0], [-800.0, 800.0]], 0.0, alive=[True, False, True])
    obs, s2, reward, _, info = run(s, env, step, catch_threshold=ALWAYS)
    assert int(jnp.sum(info["locks"])) == 0
    assert float(reward[1]) == 0.0
    np.testing.assert_array_equal(obs[1], 0.0)
    # The dead one is not observed: red's enemy slots are empty (blue 1 is out of radar).
    assert float(obs[0, 6 + 6]) == 0.0


@pytest.mark.parametrize("threshold,expected", [(0.8, 0.2), (0.5, 0.5)])
def test_capture_probability(threshold, expected):
    keys = jax.random.split(jax.random.key(1), 4000)
    p = quiet_params(catch_threshold=threshold)
    caught = jax.jit(
        jax.vmap(lambda k: ENV.step(k, tail_chase(50.0), NO_ACTION, p)[4]["caught"][1])
    )(keys)
    rate = float(jnp.mean(caught))
    assert abs(rate - expected) < 4 * np.sqrt(expected * (1 - expected) / 4000)


def test_catches_count_per_enemy():
    env = PursuitEvasion(1, 2)
    s = make_state([[0.0, 0.0], [40.0, 5.0], [60.0, -5.0]], 0.0)
    _, _, reward, _, info = jax.jit(env.step)(
        KEY, s, jnp.zeros((3, 2)), quiet_params(catch_threshold=ALWAYS)
    )
    # Red catches both: 2 × 5, wins +20, safe +0.05; nobody is left to observe.
    np.testing.assert_array_equal(info["locks"][0], [0, 2, 2])
    np.testing.assert_allclose(reward[0], 30.05, atol=1e-5)


def test_lock_reward_counts_only_surviving_observed_enemies():
    env = PursuitEvasion(2, 1)
    # Both red UAVs lock the single blue one; catch_threshold 0 makes both catch it.
    s = make_state([[0.0, 0.0], [0.0, 20.0], [50.0, 10.0]], 0.0)
    _, _, reward, _, info = jax.jit(env.step)(
        KEY, s, jnp.zeros((3, 2)), quiet_params(catch_threshold=ALWAYS)
    )
    np.testing.assert_array_equal(info["locks"][:2, 2], [2, 2])
    np.testing.assert_allclose(reward[:2], [25.05, 25.05], atol=1e-5)
