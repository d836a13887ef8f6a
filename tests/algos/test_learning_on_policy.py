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
    reason="COMA's policy collapses to the best constant action: with the team reward its "
    "critic does not rank an agent's actions by state (the critic's own argmax errs 0.46, "
    "the blind policy's 0.46); with each agent's own reward it does (0.14 to 0.22) and the "
    "policy still collapses",
)
def test_coma_learns_each_agents_credit_from_the_team_reward(credit_task):
    credit.assert_learns("coma", credit_task, 300)
