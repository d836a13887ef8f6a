"""Credit test of the on-policy algorithms (`tests/algos/credit.py`): each one's own update
learns per-agent credit from the team reward on real 15v15 states, from trajectories of
`credit.T` time steps of `credit.BATCH` envs a batch."""

import pytest

from tests.algos import credit

pytestmark = pytest.mark.slow

UPDATES = {"mappo": 40, "ippo": 40}  # each takes 15 epochs on its batch


@pytest.mark.parametrize("name", sorted(UPDATES))
def test_the_update_learns_each_agents_credit_from_the_team_reward(credit_task, name):
    credit.assert_learns(name, credit_task, UPDATES[name])


@pytest.mark.xfail(
    strict=True,
    reason="COMA's softmax policy gradient settles on the best constant action, also with "
    "one agent in play and given the true action values (the test below), whatever its "
    "optimiser or step (docs/benchmarks.md, Baselines)",
)
def test_coma_learns_each_agents_credit_from_the_team_reward(credit_task):
    credit.assert_learns("coma", credit_task, 300)


def test_comas_actor_update_settles_on_one_action_given_the_true_action_values(credit_task):
    """Where COMA's collapse lies: its actor update alone, fed the credit task's true action
    values in place of its critic's, takes one action in every held-out state (the best
    constant action's error), while the same network and optimiser fitted by cross-entropy to
    each state's best action learn a state-dependent policy that passes the credit test, and
    the same update on a table of logits per agent-state learns each state's best action:
    the collapse is the policy gradient through a network shared by every state."""
    blind = credit.blind_error(credit_task[2], grid=True)
    error, share = credit.fit_grid_actor(credit_task, "coma", 300)
    print(f"coma's actor loss: greedy error {error:.3f}, top action share {share:.3f}")
    assert share == 1.0 and error == pytest.approx(blind, rel=1e-5)
    error, share = credit.fit_grid_actor(credit_task, "cross_entropy", 300)
    print(f"cross-entropy: greedy error {error:.3f}, top action share {share:.3f}")
    assert error < credit.PASS * blind and share < 0.75
    blind_train = credit.blind_error(credit_task[1], grid=True)
    error, share = credit.fit_grid_actor(credit_task, "coma", 300, table=True)
    print(f"coma's actor loss, a table: greedy error {error:.3f}, top action share {share:.3f}")
    assert error < credit.PASS * blind_train and share < 0.75
