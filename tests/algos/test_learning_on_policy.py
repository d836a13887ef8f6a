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
    "one agent in play and with an oracle critic (the true action values), whatever its "
    "optimiser or step (docs/benchmarks.md, Baselines)",
)
def test_coma_learns_each_agents_credit_from_the_team_reward(credit_task):
    credit.assert_learns("coma", credit_task, 300)
