"""The on-policy building blocks: GAE by hand, minibatch epochs that visit every transition
once per pass, and the squashed Gaussian's density."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.algos import onpolicy
from tests.algos.conftest import make_batch


def gae_by_hand(r, v, v_next, term, done, gamma, lam):
    adv, later = np.zeros_like(v), 0.0
    for t in reversed(range(len(r))):
        delta = r[t] + gamma * (1 - term[t]) * v_next[t] - v[t]
        later = delta + gamma * lam * (1 - done[t]) * later
        adv[t] = later
    return adv


@pytest.mark.parametrize("lam", [0.0, 0.8, 1.0])
def test_gae_matches_a_hand_computation_across_truncation_and_elimination(lam):
    # step 1 ends an episode by truncation (bootstraps from its next state), step 3 by
    # elimination (does not); the trajectory's last step bootstraps
    r = np.array([1.0, 2.0, 0.5, -1.0, 0.3])
    v = np.array([0.5, 0.6, 0.7, 0.2, 0.1])
    v_next = np.array([0.6, 0.9, 0.2, 5.0, 0.4])
    term = np.array([0.0, 0.0, 0.0, 1.0, 0.0])
    done = np.array([0.0, 1.0, 0.0, 1.0, 0.0])
    adv, ret = onpolicy.gae(
        *(jnp.asarray(x)[:, None] for x in (r, v, v_next, term, done)), gamma=0.9, lam=lam
    )
    want = gae_by_hand(r, v, v_next, term, done, 0.9, lam)
    np.testing.assert_allclose(np.asarray(adv[:, 0]), want, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(ret[:, 0]), want + v, rtol=1e-6)


def test_gae_broadcasts_team_rewards_over_agents():
    r, term, done = jnp.ones((3, 2)), jnp.zeros((3, 2)), jnp.zeros((3, 2))
    v = jax.random.normal(jax.random.key(0), (3, 2, 4))  # [T, E, N]
    adv, _ = onpolicy.gae(r, v, v, term, done, 0.9, 0.5)
    for i in range(4):
        one, _ = onpolicy.gae(r, v[..., i], v[..., i], term, done, 0.9, 0.5)
        np.testing.assert_allclose(np.asarray(adv[..., i]), np.asarray(one), rtol=1e-6)


def test_an_agents_own_returns_end_where_it_is_caught():
    """With the agents' own rewards, agent 1 caught at step 1 neither bootstraps from its next
    value nor carries later steps' advantages back; agent 0, alive throughout, has the camp's
    GAE."""
    r = np.array([[1.0, 2.0], [0.5, 3.0], [-1.0, 4.0]])  # [T, N]
    v = np.array([[0.5, 0.6], [0.7, 0.8], [0.2, 0.9]])
    v_next = np.array([[0.7, 0.8], [0.2, 9.0], [0.4, 9.0]])
    next_alive = np.array([[True, True], [True, False], [True, False]])
    batch = make_batch(jax.random.key(0))._replace(
        agent_reward=jnp.asarray(r)[:, None],
        terminated=jnp.zeros((3, 1)),
        next_alive=jnp.asarray(next_alive)[:, None],
    )
    got_r, ends = onpolicy.rewards("agent", batch)
    np.testing.assert_array_equal(np.asarray(got_r[:, 0]), r)
    ends = np.asarray(ends[:, 0])  # [T, N]
    np.testing.assert_array_equal(ends, [[0, 0], [0, 1], [0, 1]])
    adv, _ = onpolicy.gae(
        *(jnp.asarray(x)[:, None] for x in (r, v, v_next, ends, ends)), gamma=0.9, lam=0.8
    )
    for i in range(2):
        want = gae_by_hand(r[:, i], v[:, i], v_next[:, i], ends[:, i], ends[:, i], 0.9, 0.8)
        np.testing.assert_allclose(np.asarray(adv[:, 0, i]), want, rtol=1e-6)
    np.testing.assert_allclose(float(adv[1, 0, 1]), 3.0 - 0.8, rtol=1e-6)  # r − V, no future
    np.testing.assert_allclose(  # step 0 carries step 1's advantage, nothing beyond it
        float(adv[0, 0, 1]), 2.0 + 0.9 * 0.8 - 0.6 + 0.9 * 0.8 * (3.0 - 0.8), rtol=1e-6
    )


def test_minibatch_epochs_visit_every_transition_once_per_pass():
    data = {"index": jnp.arange(12)}

    def step(carry, batch):
        return carry + jnp.bincount(batch["index"], length=12), {"size": batch["index"].size}

    counts, metrics = onpolicy.minibatch_epochs(
        jax.random.key(0), data, 3, 4, step, jnp.zeros(12, jnp.int32)
    )
    assert np.all(np.asarray(counts) == 3) and float(metrics["size"]) == 3
