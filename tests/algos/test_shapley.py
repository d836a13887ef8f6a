"""Coalition sampling and Shapley credit (docs/model.md §2.1, eq. 6, 13, 14)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxswarm.algos import shapley


def value_fn(mean, frac):
    """A nonlinear mean-field value v(m, c) (no structure the tests could lean on)."""
    return jnp.sin(2.0 * mean[..., 0]) + mean[..., 1] ** 2 * (1.0 + frac) + 0.5 * frac**2


def coalition_value(actions, n):
    """v of a member mask through the mean-field value (the empty coalition is m = 0, c = 0)."""

    def v(member):
        count = jnp.sum(member)
        mean = jnp.sum(jnp.where(member[:, None], actions, 0.0), 0) / jnp.maximum(count, 1)
        return value_fn(mean, count / n)

    return v


ALIVE = jnp.array([True, False, True, True, True, False, True, True])  # 6 of 8 alive


def test_coalition_sizes_are_uniform_and_membership_is_half():
    masks = shapley.coalition_masks(jax.random.key(0), ALIVE, 20_000)
    sizes = np.asarray(masks.sum(-1))  # [K, N]
    alive = np.flatnonzero(np.asarray(ALIVE))
    for i in alive:
        freq = np.bincount(sizes[:, i], minlength=8) / sizes.shape[0]
        np.testing.assert_allclose(freq[:6], 1 / 6, atol=0.012)
        assert freq[6:].sum() == 0
    member = np.asarray(masks).mean(0)  # P(j in C_i)
    for i in alive:
        for j in alive:
            if i != j:
                assert abs(member[i, j] - 0.5) < 0.015
    dead = np.flatnonzero(~np.asarray(ALIVE))
    assert not np.asarray(masks)[:, :, dead].any()  # dead agents join no coalition
    assert not np.asarray(masks)[:, alive, alive].any()  # never in one's own coalition


def test_hand_computed_means():
    masks = jnp.array([[[False, True, False], [False, False, False], [True, True, False]]])
    actions = jnp.array([[1.0, 0.0], [0.0, 2.0], [3.0, 3.0]])
    m_minus, c_minus = shapley.coalition_means(masks, actions, include_self=False)
    m_plus, c_plus = shapley.coalition_means(masks, actions, include_self=True)
    np.testing.assert_allclose(m_minus[0], [[0, 2], [0, 0], [0.5, 1]])
    np.testing.assert_allclose(c_minus[0], [1, 0, 2])
    np.testing.assert_allclose(m_plus[0], [[0.5, 1], [0, 2], [4 / 3, 5 / 3]], rtol=1e-6)
    np.testing.assert_allclose(c_plus[0], [2, 1, 3])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cumulative_sums_match_the_masks(seed):
    """`coalition_sums` (sorted cumulative sums) gives each mask row's sum and size, dead
    agents' rows (every alive agent) included."""
    key_u, key_a = jax.random.split(jax.random.key(seed))
    actions = jax.random.uniform(key_a, (8, 2), minval=-1, maxval=1)
    u = shapley.coalition_ranks(key_u, ALIVE, 5)
    weights = shapley.masks_from_ranks(u, ALIVE).astype(jnp.float32)
    total, count = shapley.coalition_sums(u, actions, ALIVE)
    np.testing.assert_allclose(total, jnp.einsum("kij,jd->kid", weights, actions), atol=1e-6)
    np.testing.assert_array_equal(count, weights.sum(-1))


def test_exact_shapley_hand_case():
    w = jnp.array([1.0, 2.0])
    v = lambda member: jnp.sum(jnp.where(member, w, 0.0)) ** 2
    # phi_1 = 1/2 (w1^2 - 0) + 1/2 ((w1 + w2)^2 - w2^2) = w1^2 + w1 w2
    np.testing.assert_allclose(shapley.exact_shapley(v, 2), [1 + 2, 4 + 2], rtol=1e-6)
    with pytest.raises(ValueError):
        shapley.exact_shapley(v, 0)


def _forms(key, alive, k):
    """(mask-form credit, prefix-form credit, v(all alive) - v(empty)) for one draw."""
    key_u, key_a = jax.random.split(key)
    n = alive.shape[0]
    actions = jax.random.uniform(key_a, (n, 2), minval=-1, maxval=1)
    u = shapley.coalition_ranks(key_u, alive, k)
    masks = shapley.masks_from_ranks(u, alive)
    credit = shapley.shapley_mean_field_q(value_fn, actions, alive, masks)
    prefix = shapley.prefix_shapley_mean_field_q(value_fn, actions, alive, u)
    n_alive = jnp.sum(alive)
    mean_all = jnp.sum(jnp.where(alive[:, None], actions, 0), 0) / jnp.maximum(n_alive, 1)
    total = jnp.where(n_alive > 0, value_fn(mean_all, n_alive / n), value_fn(jnp.zeros(2), 0.0))
    return credit, prefix, total - value_fn(jnp.zeros(2), 0.0)


_forms_jit = jax.jit(_forms, static_argnums=2)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**16), dead=st.lists(st.booleans(), min_size=9, max_size=9))
def test_mask_form_equals_prefix_form_and_credits_telescope(seed, dead):
    alive = ~jnp.array(dead)
    credit, prefix, total = _forms_jit(jax.random.key(seed), alive, 4)  # one compile
    np.testing.assert_allclose(credit, prefix, atol=1e-5)
    # Each sample's credits sum to v(all alive) - v(empty), so the mean does too.
    np.testing.assert_allclose(jnp.sum(credit), total, atol=1e-5)
    assert np.all(np.asarray(credit)[np.asarray(dead)] == 0)


@pytest.mark.parametrize("n,k", [(1, 1), (2, 3), (5, 1)])
def test_forms_agree_for_small_teams(n, k):
    alive = jnp.ones(n, bool)
    credit, prefix, total = _forms(jax.random.key(n), alive, k)
    np.testing.assert_allclose(credit, prefix, atol=1e-5)
    np.testing.assert_allclose(jnp.sum(credit), total, atol=1e-5)


@pytest.mark.parametrize("n", [4, 5, 6])
def test_monte_carlo_credit_converges_to_exact_shapley(n):
    actions = jax.random.uniform(jax.random.key(n), (n, 2), minval=-1, maxval=1)
    exact = shapley.exact_shapley(coalition_value(actions, n), n)
    alive = jnp.ones(n, bool)
    masks = shapley.coalition_masks(jax.random.key(7), alive, 40_000)
    mc = shapley.shapley_mean_field_q(value_fn, actions, alive, masks)
    scale = float(jnp.max(jnp.abs(exact)))
    np.testing.assert_allclose(mc, exact, atol=0.02 * scale + 2e-3)
    assert not np.allclose(mc, 0.0)  # the game is not trivial


def test_dead_agents_get_no_credit_and_enter_no_mean():
    actions = jax.random.uniform(jax.random.key(3), (8, 2), minval=-1, maxval=1)
    masks = shapley.coalition_masks(jax.random.key(4), ALIVE, 64)
    credit = shapley.shapley_mean_field_q(value_fn, actions, ALIVE, masks)
    moved = actions.at[~ALIVE].set(jnp.array([0.9, -0.9]))
    credit_moved = shapley.shapley_mean_field_q(value_fn, moved, ALIVE, masks)
    np.testing.assert_allclose(credit, credit_moved, atol=1e-6)
    assert np.all(np.asarray(credit)[~np.asarray(ALIVE)] == 0)
    assert np.all(np.asarray(credit)[np.asarray(ALIVE)] != 0)


def test_permuting_agents_permutes_credits():
    n = 7
    perm = np.array([3, 0, 6, 1, 5, 2, 4])
    alive = jnp.array([True, True, False, True, True, True, False])
    actions = jax.random.uniform(jax.random.key(5), (n, 2), minval=-1, maxval=1)
    u = shapley.coalition_ranks(jax.random.key(6), alive, 16)
    credit = shapley.shapley_mean_field_q(
        value_fn, actions, alive, shapley.masks_from_ranks(u, alive)
    )
    permuted = shapley.shapley_mean_field_q(
        value_fn, actions[perm], alive[perm], shapley.masks_from_ranks(u[:, perm], alive[perm])
    )
    np.testing.assert_allclose(permuted, credit[perm], atol=1e-6)
    exact = shapley.exact_shapley(coalition_value(actions[:5], 5), 5)
    exact_p = shapley.exact_shapley(coalition_value(actions[:5][perm[perm < 5]], 5), 5)
    np.testing.assert_allclose(exact_p, exact[perm[perm < 5]], atol=1e-5)


def test_grand_coalition_masks():
    alive = jnp.array([True, False, True])
    np.testing.assert_array_equal(
        shapley.grand_coalition_masks(alive)[0],
        [[False, False, True], [True, False, True], [True, False, False]],
    )


def test_shapley_weights_match_the_formula():
    """Sizes uniform over {0..N-1} is the Shapley weighting: P(C = S) = |S|!(N-|S|-1)!/N!."""
    n = 4
    masks = np.asarray(shapley.coalition_masks(jax.random.key(9), jnp.ones(n, bool), 60_000))
    rows = masks[:, 0, :]  # coalitions of agent 0
    for subset in ([], [1], [1, 2], [1, 2, 3]):
        want = np.zeros(n, bool)
        want[subset] = True
        freq = np.mean(np.all(rows == want, axis=1))
        s = len(subset)
        expect = math.factorial(s) * math.factorial(n - s - 1) / math.factorial(n)
        assert abs(freq - expect) < 0.01


def test_sampled_shapley_matches_the_mean_field_credit_and_converges_to_exact():
    n = 6
    alive = jnp.array([True, True, False, True, True, True])
    actions = jax.random.uniform(jax.random.key(11), (n, 2), minval=-1, maxval=1)
    v = coalition_value(actions, n)
    # The same orders as the mean-field estimator's give the same credit.
    key = jax.random.key(12)
    masks = shapley.coalition_masks(key, alive, 8)
    np.testing.assert_allclose(
        shapley.sampled_shapley(v, key, alive, 8),
        shapley.shapley_mean_field_q(value_fn, actions, alive, masks),
        atol=1e-5,
    )
    # Over many orders, the exact Shapley values of the game of the alive agents.
    many = shapley.sampled_shapley(v, jax.random.key(13), alive, 20_000)
    keep = np.flatnonzero(np.asarray(alive))
    exact = shapley.exact_shapley(coalition_value(actions[keep], n), len(keep))
    np.testing.assert_allclose(many[keep], exact, atol=0.02 * float(jnp.max(jnp.abs(exact))))
    assert many[2] == 0
