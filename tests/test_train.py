"""The self-play trainer (SPEC §2.4) on a tiny config: one compile for the module."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.algos import SMFMARLConfig
from jaxswarm.train import TrainConfig, config_from_dict, config_to_dict, make_train

TINY = TrainConfig(
    total_env_steps=4 * 96,
    num_envs=4,
    rollout_len=4,
    updates_per_rollout=1,
    batch_size=8,
    buffer_size=512,
    warmup_env_steps=32,
    selfplay_interval=64,
    chunk_env_steps=96,
    eval_episodes=2,
    team_size=2,
    n_obs=2,
    n_obs_allies=1,
    smfmarl=SMFMARLConfig(actor_hidden=(8,), critic_hidden=(8,), head_width=4, embed_dim=3),
)


@pytest.fixture(scope="module")
def run():
    trainer = make_train(TINY)
    chunk = jax.jit(trainer.chunk)
    state = trainer.init(jax.random.key(0))
    states, metrics = [state], []
    for _ in range(3):
        state, m = chunk(state)
        states.append(state)
        metrics.append(m)
    return trainer, chunk, states, metrics


def test_chunks_count_steps_and_updates_without_retracing(run):
    trainer, chunk, states, metrics = run
    assert chunk._cache_size() == 1
    per_chunk = TINY.steps_per_chunk
    assert [int(m["env_steps"]) for m in metrics] == [per_chunk, 2 * per_chunk, 3 * per_chunk]
    # warm-up (32 env steps = 2 iterations) without updates, then one update per iteration
    iters = TINY.iterations_per_chunk
    assert int(metrics[0]["updates"]) == iters - 2
    assert int(metrics[2]["updates"]) == 3 * iters - 2
    three_chunks = dataclasses.replace(TINY, total_env_steps=3 * per_chunk)
    assert three_chunks.num_updates == int(metrics[2]["updates"])
    assert not np.allclose(
        states[0].algo.actor["mlp"]["layers"][0]["kernel"].value,
        states[3].algo.actor["mlp"]["layers"][0]["kernel"].value,
    )


def test_opponent_is_frozen_between_replacements(run):
    trainer, _, states, _ = run
    # selfplay_interval 64 = 4 iterations: the opponent is some earlier learner snapshot,
    # never the live learner (the last swap happened before the last iterations' updates).
    live = states[3].algo.actor
    frozen = states[3].opponent
    assert int(states[3].last_swap) % 64 == 0 and int(states[3].last_swap) > 0
    leaf = lambda p: np.asarray(p["mlp"]["layers"][0]["kernel"].value)
    assert not np.allclose(leaf(live), leaf(frozen))


def test_without_averaging_the_runs_policy_is_the_latest_actor(run):
    trainer, _, states, _ = run
    for a, b in zip(
        jax.tree.leaves(states[3].policy),
        jax.tree.leaves(trainer.algo.policy_params(states[3].algo)),
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_select_best_keeps_the_best_evaluated_policy_and_later_ties(run):
    from jaxswarm.train import best_policy, select_best

    trainer, _, states, _ = run
    first, later = states[1], states[3]  # different policies
    rates = lambda r, p: {"random": {"win_rate": r}, "pursuit": {"win_rate": p}}
    kernel = lambda params: np.asarray(params["mlp"]["layers"][0]["kernel"].value)
    assert int(states[0].best_chunk[0]) == 0 and float(states[0].best_score[0]) == -1.0
    ts = select_best(first, rates(0.5, 0.7), 1)  # the first evaluation is always kept
    assert int(ts.best_chunk[0]) == 1 and np.isclose(float(ts.best_score[0]), 0.6)
    kept = dict(best=ts.best, best_score=ts.best_score, best_chunk=ts.best_chunk)
    worse = select_best(later.replace(**kept), rates(0.9, 0.2), 2)
    assert int(worse.best_chunk[0]) == 1
    assert np.array_equal(kernel(best_policy(worse)), kernel(first.policy))
    tie = select_best(worse, rates(0.2, 1.0), 3)  # the same mean: the later policy
    assert int(tie.best_chunk[0]) == 3
    assert np.array_equal(kernel(best_policy(tie)), kernel(later.policy))
    assert not np.array_equal(kernel(first.policy), kernel(later.policy))
    assert np.array_equal(kernel(tie.policy), kernel(later.policy))  # the run's policy untouched


def test_select_candidates_keep_the_best_chunks_in_order_and_reselect_on_fresh_episodes():
    from jaxswarm.train import best_policy, make_reselect, select_best

    config = dataclasses.replace(TINY, select_best=True, select_candidates=3, select_episodes=4)
    trainer = make_train(config)
    ts = trainer.init(jax.random.key(5))
    assert ts.best_score.shape == (3,) and np.all(np.asarray(ts.best_score) == -1.0)
    # distinct policies: chunk c's policy is the initial one scaled by c
    scaled = lambda c: jax.tree.map(lambda x: x * c, ts.policy)
    rates = lambda r: {"random": {"win_rate": jnp.float32(r)}, "pursuit": {"win_rate": r}}
    for chunk, rate in enumerate([0.5, 0.25, 0.75, 0.5, 0.125], start=1):
        ts = select_best(ts.replace(policy=scaled(chunk)), rates(rate), chunk)
    # kept: the three best, best first, the later of the two 0.5s first; 0.25, 0.125 dropped
    assert np.asarray(ts.best_chunk).tolist() == [3, 4, 1]
    np.testing.assert_allclose(ts.best_score, [0.75, 0.5, 0.5])
    leaf = lambda p: np.asarray(jax.tree.leaves(p)[0])
    for slot, chunk in enumerate([3, 4, 1]):
        kept = jax.tree.map(lambda x: x[slot], ts.best)
        np.testing.assert_allclose(leaf(kept), leaf(scaled(chunk)))

    reselect = jax.jit(make_reselect(trainer, config.select_episodes))
    after, scores, win_rates = reselect(ts, jax.random.key(6))
    scores = np.asarray(scores)
    assert np.all(np.diff(scores) <= 0) and np.all((scores >= 0) & (scores <= 1))
    mean = (np.asarray(win_rates["random"]) + np.asarray(win_rates["pursuit"])) / 2
    np.testing.assert_allclose(scores, mean, rtol=1e-6)  # the rates come in the new order
    # a permutation of the same candidates, each keeping its chunk score
    by_chunk = dict(zip(np.asarray(ts.best_chunk).tolist(), np.asarray(ts.best_score).tolist()))
    assert sorted(np.asarray(after.best_chunk).tolist()) == [1, 3, 4]
    for chunk, score in zip(np.asarray(after.best_chunk).tolist(), np.asarray(after.best_score)):
        assert np.isclose(score, by_chunk[chunk])
    first = int(after.best_chunk[0])
    np.testing.assert_allclose(leaf(best_policy(after)), leaf(scaled(first)))
    # the re-selection's score of a candidate is its own: candidate 0 alone scores the same
    alone = ts.replace(
        best_score=jnp.array([ts.best_score[0], -1.0, -1.0]),
        best_chunk=jnp.array([ts.best_chunk[0], 0, 0], ts.best_chunk.dtype),
    )
    _, own, own_rates = reselect(alone, jax.random.key(6))
    old_slot = np.asarray(ts.best_chunk).tolist().index(3)
    new_slot = np.asarray(after.best_chunk).tolist().index(3)
    assert np.isclose(float(own[0]), scores[new_slot]) and old_slot == 0
    np.testing.assert_allclose(np.asarray(own)[1:], [-1.0, -1.0])  # empty slots stay last
    np.testing.assert_allclose(np.asarray(own_rates["random"])[1:], [-1.0, -1.0])

    # select_score "min": the worst reference win rate decides, at a chunk and in re-selection
    worst = make_reselect(make_train(dataclasses.replace(config, select_score="min")), 4)
    after_min, min_scores, min_rates = jax.jit(worst)(ts, jax.random.key(6))
    low = np.minimum(np.asarray(min_rates["random"]), np.asarray(min_rates["pursuit"]))
    np.testing.assert_allclose(min_scores, low)
    assert np.all(np.diff(np.asarray(min_scores)) <= 0)
    # the same episodes as the mean re-selection: each candidate's rates are unchanged
    for slot, chunk in enumerate(np.asarray(after_min.best_chunk).tolist()):
        other = np.asarray(after.best_chunk).tolist().index(chunk)
        for name in ("random", "pursuit"):
            assert np.isclose(min_rates[name][slot], win_rates[name][other])


def test_select_score_min_keeps_the_policy_that_beats_every_reference_policy(run):
    from jaxswarm.train import select_best, selection_score

    _, _, states, _ = run
    rates = lambda r, p: {"random": {"win_rate": jnp.float32(r)}, "pursuit": {"win_rate": p}}
    lopsided, even = rates(1.0, 0.5), rates(0.7, 0.7)
    assert np.isclose(float(selection_score({"random": 1.0, "pursuit": 0.5}, "min")), 0.5)
    # chunk 1 wins 1.0 / 0.5, chunk 2 0.7 / 0.7. Mean: 0.75 > 0.7; min: 0.5 < 0.7; min margin
    # over the targets (0.95, 0.6): -0.1 (chunk 1) > -0.25 (chunk 2)
    cases = (("mean", (0.0, 0.0), 1), ("min", (0.0, 0.0), 2), ("min", (0.95, 0.6), 1))
    for how, targets, kept in cases:
        ts = select_best(states[1], lopsided, 1, how, targets)
        kept_so_far = dict(best=ts.best, best_score=ts.best_score, best_chunk=ts.best_chunk)
        ts = select_best(states[3].replace(**kept_so_far), even, 2, how, targets)
        assert int(ts.best_chunk[0]) == kept, (how, targets)
    margins = selection_score({"random": 0.75, "pursuit": 0.9}, "min", (0.95, 0.6))
    assert np.isclose(float(margins), -0.2)
    assert np.isclose(
        float(selection_score({"random": 1.0, "pursuit": 0.5}, "mean", (0.5, 0.5))), 0.25
    )


def test_policy_average_is_a_polyak_average_and_can_feed_the_opponents():
    """One iteration a chunk: after each, policy = (1 - r) previous policy + r latest actor; with
    average_opponents every replacement copies that average."""
    config = dataclasses.replace(
        TINY, chunk_env_steps=16, policy_average=0.5, average_opponents=True
    )
    rate = config.policy_average_rate
    assert rate == pytest.approx(1 / (0.5 * config.num_chunks))  # one iteration a chunk
    trainer = make_train(config)
    chunk = jax.jit(trainer.chunk)
    state = trainer.init(jax.random.key(3))
    leaves = lambda p: [np.asarray(x) for x in jax.tree.leaves(p)]
    swapped = 0
    for _ in range(6):
        new, _ = chunk(state)
        latest = leaves(trainer.algo.policy_params(new.algo))
        for old, now, a in zip(leaves(state.policy), leaves(new.policy), latest):
            np.testing.assert_allclose(now, (1 - rate) * old + rate * a, rtol=1e-5, atol=1e-7)
        if int(new.swaps) > int(state.swaps):
            swapped += 1
            slot = int(trainer.latest_slot(new.swaps))
            opponent = jax.tree.map(lambda x: x[slot], new.opponent)
            for a, b in zip(leaves(opponent), leaves(new.policy)):
                np.testing.assert_array_equal(a, b)
        state = new
    assert swapped >= 1 and int(state.updates) > 0
    assert not all(np.allclose(a, b) for a, b in zip(latest, leaves(state.policy)))


def test_buffer_keeps_the_real_final_state_on_truncation():
    """max_steps 3: the item of the last step has next_state.t == 3 (not the reset state) and
    terminated False, so the learner bootstraps from it."""
    trainer = make_train(dataclasses.replace(TINY, max_steps=3))
    state, _ = jax.jit(trainer.chunk)(trainer.init(jax.random.key(1)))
    buf = state.buffer.experience
    size = int(state.buffer.current_index) if not bool(state.buffer.is_full) else 256
    t_next = np.asarray(buf.next_state.t[0, :size])
    t_now = np.asarray(buf.state.t[0, :size])
    term = np.asarray(buf.terminated[0, :size])
    truncated = (t_next == 3) & ~term
    assert truncated.any()
    np.testing.assert_array_equal(t_now[truncated], 2)
    assert np.all(t_next == t_now + 1)  # next_state is never a reset state


def test_vmap_over_seeds_matches_single_runs():
    trainer = make_train(dataclasses.replace(TINY, total_env_steps=96))
    keys = jax.random.split(jax.random.key(5), 2)
    both = jax.jit(jax.vmap(trainer.train))(keys)[0]
    one = jax.jit(trainer.train)(keys[1])[0]
    leaf = lambda s: np.asarray(s.algo.critic["encoder"]["layers"][0]["kernel"].value)
    np.testing.assert_allclose(leaf(both)[1], leaf(one), rtol=2e-4, atol=2e-5)


def test_prioritised_replay_learns_priorities_under_vmap_as_in_single_runs():
    # prioritised replay changes the buffer inside the learning scan (priorities between
    # updates); the test above covers the uniform buffer, which the updates leave as it is
    trainer = make_train(dataclasses.replace(TINY, total_env_steps=96, prioritised=True))
    keys = jax.random.split(jax.random.key(6), 2)
    both = jax.jit(jax.vmap(trainer.train))(keys)[0]
    one = jax.jit(trainer.train)(keys[1])[0]
    tree = lambda s: np.asarray(s.buffer.sum_tree_state.nodes)
    np.testing.assert_allclose(tree(both)[1], tree(one), rtol=2e-4, atol=2e-5)
    # every item enters at the running maximum priority; the updates gave the sampled ones
    # their TD errors, so the stored priorities are no longer all alike
    leaves = tree(one)[-(2**one.buffer.sum_tree_state.tree_depth) :]
    stored = leaves[leaves > 0]
    assert stored.size > 0 and np.unique(stored).size > 1


def test_config_round_trip_and_validation():
    assert config_from_dict(config_to_dict(TINY)) == TINY
    with pytest.raises(ValueError, match="num_envs"):
        TrainConfig(num_envs=3)
    with pytest.raises(ValueError, match="algo"):
        TrainConfig(algo="dqn")
    with pytest.raises(ValueError, match="advantage_range"):
        TrainConfig(advantage_range=-1.0)
    with pytest.raises(ValueError, match="caught_penalty"):
        TrainConfig(caught_penalty=1.0)
    with pytest.raises(ValueError, match="policy_average"):
        TrainConfig(policy_average=1.5)
    with pytest.raises(ValueError, match="average_opponents"):
        TrainConfig(average_opponents=True)
    with pytest.raises(ValueError, match="exploring_starts"):
        TrainConfig(exploring_starts=1.5)
    with pytest.raises(ValueError, match="select_candidates"):
        TrainConfig(select_candidates=0)
    with pytest.raises(ValueError, match="select_episodes"):
        TrainConfig(select_episodes=3)
    with pytest.raises(ValueError, match="select_score"):
        TrainConfig(select_score="max")
    for bad in ((0.95,), (0.95, 1.5)):
        with pytest.raises(ValueError, match="select_targets"):
            TrainConfig(select_targets=bad)
    with pytest.raises(ValueError, match="unknown config fields"):
        config_from_dict({"learning_rate": 1.0})


def test_opponent_pool_keeps_the_initial_policy_and_cycles_the_rest():
    config = dataclasses.replace(TINY, opponent_pool=2, keep_initial_opponent=True)
    trainer = make_train(config)
    state = trainer.init(jax.random.key(2))
    initial = jax.tree.map(lambda x: x[0], state.opponent)
    state, _ = jax.jit(trainer.chunk)(state)
    assert int(state.swaps) >= 1
    leaf = lambda p: np.asarray(p["mlp"]["layers"][0]["kernel"].value)
    np.testing.assert_array_equal(leaf(state.opponent)[0], leaf(initial))
    assert not np.allclose(leaf(state.opponent)[1], leaf(initial))
    assert int(trainer.latest_slot(state.swaps)) == 1


def test_mfac_trains_on_the_same_trainer_with_the_training_reward_options():
    """Another algorithm plugs in by name; the training-reward options reach the env, and
    exploring starts reach the training envs only (evaluation plays the formation game)."""
    from jaxswarm.algos import MFACConfig

    config = dataclasses.replace(
        TINY,
        algo="mfac",
        total_env_steps=96,
        advantage_weight=0.0,
        draw_reward=-3.0,
        caught_penalty=-10.0,
        exploring_starts=1.0,
        mfac=MFACConfig(actor_hidden=(8,), critic_hidden=(8,)),
    )
    trainer = make_train(config)
    assert float(trainer.params.advantage_weight) == 0.0
    assert float(trainer.params.draw_reward) == -3.0
    assert float(trainer.params.caught_penalty) == -10.0
    assert float(trainer.params.spawn_scatter) == 0.0
    state = trainer.init(jax.random.key(3))
    red_heading = np.asarray(state.env_state.heading[:, :2])
    assert np.abs(red_heading).max() > 0.5  # scattered: not the formation's 0 +- 0.2
    after, metrics = jax.jit(trainer.chunk)(state)
    assert int(metrics["updates"]) > 0 and np.isfinite(float(metrics["critic_loss"]))
    leaf = lambda s: np.asarray(s.algo.actor["mlp"]["layers"][0]["kernel"].value)
    assert not np.allclose(leaf(state), leaf(after))
    assert config_from_dict(config_to_dict(config)) == config


def test_anneal_lr_decays_over_the_runs_updates(monkeypatch):
    """make_train hands the algorithm lr_decay_updates = num_updates with anneal_lr, else 0."""
    import jaxswarm.train as train_module

    seen = []
    config_cls, build = train_module.ALGORITHMS["smfmarl"]

    def spy(algo_config, *shape):
        seen.append(algo_config.lr_decay_updates)
        return build(algo_config, *shape)

    monkeypatch.setitem(train_module.ALGORITHMS, "smfmarl", (config_cls, spy))
    make_train(TINY)
    make_train(dataclasses.replace(TINY, anneal_lr=True))
    assert seen == [0, TINY.num_updates] and TINY.num_updates == 4 * TINY.iterations_per_chunk - 2


def test_opponent_noise_spreads_over_each_groups_envs(monkeypatch):
    """With opponent_noise_max the frozen opponents' noise scale runs from the learner's sigma
    (first env of a group) to the maximum (last env). A spy algorithm whose action is its noise
    scale shows the scales in the buffer."""
    import jaxswarm.train as train_module

    config_cls, build = train_module.ALGORITHMS["smfmarl"]

    def spy(algo_config, *shape):
        algo = build(algo_config, *shape)
        act = lambda p, obs, key, sigma: jnp.broadcast_to(sigma, obs.shape[:-1] + (2,)) + 0.0
        return algo._replace(act=act)

    monkeypatch.setitem(train_module.ALGORITHMS, "smfmarl", (config_cls, spy))
    config = dataclasses.replace(TINY, opponent_noise_max=1.0, warmup_env_steps=0)
    trainer = make_train(config)
    state, _ = jax.jit(trainer.chunk)(trainer.init(jax.random.key(4)))
    size = config.steps_per_chunk
    actions = np.asarray(state.buffer.experience.actions[0, :size])  # [t * num_envs + e, n, 2]
    env = np.arange(size) % config.num_envs
    blue = slice(config.team_size, None)
    # envs 0, 1: learner red, opponent blue in a group of 2 (opponent_pool 1)
    np.testing.assert_array_equal(actions[env == 1][:, blue], 1.0)
    first = actions[env == 0][:, blue]
    assert np.all((first > 0) & (first <= config.sigma_start))
    np.testing.assert_array_equal(actions[env == 0][:, : config.team_size], first)  # learner's
