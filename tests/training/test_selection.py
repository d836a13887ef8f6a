"""Selection of the output policy: scores, the kept candidates' order, the re-selection."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.training import selection
from jaxswarm.training.train import make_train
from tests.helpers import tiny_config

rates = lambda r, p: {"random": jnp.float32(r), "pursuit": jnp.float32(p)}


def test_scores_are_the_worst_or_the_mean_win_rate():
    assert float(selection.score(rates(1.0, 0.5), "min_win_rate")) == 0.5
    assert float(selection.score(rates(1.0, 0.5), "mean_win_rate")) == 0.75
    both = {"random": jnp.array([0.9, 0.2]), "pursuit": jnp.array([0.4, 0.6])}
    np.testing.assert_allclose(selection.score(both, "min_win_rate"), [0.4, 0.2])


def test_keep_holds_the_best_in_order_later_chunks_winning_ties():
    cands = selection.init({"w": jnp.zeros(2)}, 3)
    for chunk, value in enumerate([0.5, 0.25, 0.75, 0.5, 0.125], start=1):
        policy = {"w": jnp.full(2, float(chunk))}
        cands = selection.keep(cands, policy, jnp.float32(value), jnp.int32(chunk))
    # kept: the three best, best first, the later of the two 0.5s first; 0.25, 0.125 dropped
    assert np.asarray(cands.chunk).tolist() == [3, 4, 1]
    np.testing.assert_allclose(cands.score, [0.75, 0.5, 0.5])
    np.testing.assert_array_equal(cands.params["w"][:, 0], [3.0, 4.0, 1.0])
    np.testing.assert_array_equal(selection.best(cands)["w"], [3.0, 3.0])


def test_reselect_orders_the_candidates_by_their_play_on_the_same_episodes():
    how = "min_win_rate"
    trainer = make_train(tiny_config())
    policy = trainer.algo.policy_params(trainer.algo.init(jax.random.key(5)))
    cands = selection.init(policy, 3)
    # distinct policies: chunk c's is the initial one scaled by c; slot 2 stays empty
    for chunk in (1, 2):
        scaled = jax.tree.map(lambda x: x * chunk, policy)
        cands = selection.keep(cands, scaled, jnp.float32(0.5), jnp.int32(chunk))
    reselect = selection.make_reselect(trainer.env, trainer.params, trainer.algo.policy, how, 8)
    after, scores, win_rates = jax.jit(reselect)(cands, jax.random.key(6))
    scores = np.asarray(scores)
    assert scores[2] == selection.EMPTY and int(after.chunk[2]) == 0  # the empty slot, last
    assert scores[0] >= scores[1] >= 0
    np.testing.assert_allclose(scores[:2], selection.score(win_rates, how)[:2], rtol=1e-6)
    assert sorted(np.asarray(after.chunk[:2]).tolist()) == [1, 2]
    first = int(after.chunk[0])
    leaf = lambda p: np.asarray(jax.tree.leaves(p)[0])
    np.testing.assert_allclose(leaf(selection.best(after)), first * leaf(policy), rtol=1e-6)
    # a candidate's re-selection score is its own: alone in the pool it scores the same
    alone = selection.keep(selection.init(policy, 3), jax.tree.map(lambda x: x * first, policy),
                           jnp.float32(0.5), jnp.int32(first))  # fmt: skip
    _, own, _ = jax.jit(reselect)(alone, jax.random.key(6))
    assert np.isclose(float(own[0]), scores[0])
