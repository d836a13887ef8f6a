"""Batched evaluation: `play_episodes` replays `play_episode` exactly, and `matches` counts
each rival's wins from both side assignments."""

import jax
import numpy as np
import pytest

from jaxswarm.env import PursuitEvasion
from jaxswarm.evaluation.evaluate import match, matches
from jaxswarm.evaluation.policies import get_policy
from jaxswarm.evaluation.rollout import play_episode, play_episodes

ENV = PursuitEvasion(3, 3, 2, 1)
# short, close engagements so that episodes end in every way within the horizon
PARAMS = ENV.default_params.replace(max_steps=40, spawn_separation=250.0, catch_threshold=0.5)
FIRST = (get_policy("pursuit"), None)
RIVALS = {name: (get_policy(name), None) for name in ("random", "evade")}
KEY, N = jax.random.key(3), 8


@pytest.fixture(scope="module")
def reference():
    """Pairs, per-episode keys and play_episode's (winner, length) of every episode that
    `matches(ENV, PARAMS, FIRST, RIVALS, KEY, N)` plays: rival r with split(KEY)[r], first as
    red with the first half of that key's split, then as blue."""
    pairs, keys, results = [], [], []
    for rival, k in zip(RIVALS.values(), jax.random.split(KEY, len(RIVALS))):
        for (red, blue), side_key in zip([(FIRST, rival), (rival, FIRST)], jax.random.split(k)):
            episode_keys = jax.random.split(side_key, N // 2)
            play = jax.jit(
                jax.vmap(lambda k, red=red, blue=blue: play_episode(ENV, PARAMS, red, blue, k))
            )
            ref = play(episode_keys)
            pairs.append((red, blue))
            keys.append(episode_keys)
            results.append((np.asarray(ref.winner), np.asarray(ref.length)))
    return pairs, jax.numpy.stack(keys), results


def test_play_episodes_replays_play_episode_exactly(reference):
    pairs, keys, results = reference
    winner, length = jax.jit(lambda k: play_episodes(ENV, PARAMS, pairs, k))(keys)
    for p, (ref_winner, ref_length) in enumerate(results):
        np.testing.assert_array_equal(winner[p], ref_winner)
        np.testing.assert_array_equal(length[p], ref_length)
    assert len({int(w) for w, _ in results for w in w}) >= 2  # not all one outcome


def test_matches_count_both_side_assignments(reference):
    _, _, results = reference
    got = jax.jit(lambda k: matches(ENV, PARAMS, FIRST, RIVALS, k, N))(KEY)
    for r, name in enumerate(RIVALS):
        as_red, as_blue = results[2 * r][0], results[2 * r + 1][0]
        wins = int(np.sum(as_red == 0) + np.sum(as_blue == 1))
        losses = int(np.sum(as_red == 1) + np.sum(as_blue == 0))
        counts = {k: int(v) for k, v in got[name].items() if k != "win_rate"}
        assert counts == {"wins": wins, "losses": losses, "draws": N - wins - losses}
        assert float(got[name]["win_rate"]) == pytest.approx(wins / N)
    with pytest.raises(ValueError, match="even"):
        match(ENV, PARAMS, FIRST, RIVALS["random"], KEY, 3)
