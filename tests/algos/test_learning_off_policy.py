"""Credit test of the off-policy algorithms (`tests/algos/credit.py`): each one's own update
learns per-agent credit from the team reward on real 15v15 states."""

import pytest

from tests.algos import credit

pytestmark = pytest.mark.slow

# updates a run of the test takes: MADDPG needs the most (its greedy error 0.40 after 1,500,
# 0.19 after 4,000); each passes with a margin at these
UPDATES = {"smfmarl": 1500, "mfq": 1500, "mfac": 2500, "qmix": 2500, "maddpg": 4000}


@pytest.mark.parametrize("name", sorted(UPDATES))
def test_the_update_learns_each_agents_credit_from_the_team_reward(credit_task, name):
    credit.assert_learns(name, credit_task, UPDATES[name])


@pytest.mark.xfail(
    strict=True,
    reason="SQDDPG's critic does not learn an agent's own action value from the team reward: "
    "with each agent's own reward and its own slots first it passes (0.13 after 4,000 "
    "updates), with the team reward it fails (0.61), and its shared network's index slots "
    "fail with either (docs/benchmarks.md, Baselines)",
)
def test_sqddpg_learns_each_agents_credit_from_the_team_reward(credit_task):
    credit.assert_learns("sqddpg", credit_task, 1000)
