"""SMFMARL: a deterministic actor with a Shapley mean-field critic (docs/model.md §2.2-2.3).

Two views of a coalition's value, `SMFMARLConfig.critic_view`:

- "agent" (the default): the sum of its members' own values q(o_j, a_j, m_C, c_C), each learnt
  from the member's own reward (`jaxswarm.algos.smfmarl_agent`).
- "team": one value v_φ(s, m, c) of the team-centric state, learnt from the team reward
  (`jaxswarm.algos.smfmarl_team`), as the paper writes it.

Both sample K random orders of the alive team per transition and update (eq. 13, 14;
`jaxswarm.algos.shapley`), fresh in every update; K = 0 is plain mean-field actor-critic, the
one coalition of agent i being every other alive agent. `Algorithm.coalition_value` gives the
learnt v(C) of any coalition, for the credit view (`jaxswarm.analysis.credit`).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from jaxswarm.algos import common
from jaxswarm.algos.base import Algorithm, check_config
from jaxswarm.algos.smfmarl_agent import make_smfmarl_agent
from jaxswarm.algos.smfmarl_team import make_smfmarl_team


@dataclasses.dataclass(frozen=True)
class SMFMARLConfig(common.ActorCriticConfig):
    """SMFMARL: the actor-critic hyper-parameters every deterministic actor here shares, then
    its own.

    Attributes:
        num_coalitions: K, coalition samples per transition and update (0: plain mean field,
            each agent's one coalition is every other alive agent, in either view).
        critic_view: "agent" (default): a coalition's value is the sum of its members' own
            values q(o_j, a_j, m_C, c_C), each learnt from the member's own reward
            (`jaxswarm.algos.smfmarl_agent`). "team": one coalition value v(s, m, c) of the
            team state, learnt from the team reward (docs/model.md §2.3).
        head_width: width of the critic's hidden layer on the coalition's mean field.
        member_weight: agent view: the weight of agent i's effect on the coalition's members
            in its actor objective (1: the Shapley marginal, 0: its own value only).
        critic_members: agent view: which members of each sampled coalition C_{k,i} ∪ {i}
            the critic regresses onto their own returns: "joining" (default: agent i only,
            K·N pairs an update, the values the actor reads) or "all" (every member, K·N²).
        critic_loss: team view: "coalition_td" (default) or "sum_td" (the SQDDPG form).
        embed_dim: team view: width of the learned member features φ(o_j, a_j) a coalition
            averages.
    """

    num_coalitions: int = 2
    critic_view: Literal["team", "agent"] = "agent"
    head_width: int = 32
    member_weight: float = 0.0
    critic_members: Literal["joining", "all"] = "joining"
    critic_loss: Literal["coalition_td", "sum_td"] = "coalition_td"
    embed_dim: int = 16

    def __post_init__(self):
        checks = [
            (self.num_coalitions >= 0, "num_coalitions must be >= 0"),
            (self.head_width >= 1, "head_width must be >= 1"),
            (self.member_weight >= 0, "member_weight must be >= 0"),
            (self.embed_dim >= 1, "embed_dim must be >= 1"),
            *self.shared_checks(),
        ]
        check_config(self, "smfmarl", checks)

    def build(self, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
        return make_smfmarl(self, obs_dim, state_dim, team_size)


def make_smfmarl(config: SMFMARLConfig, obs_dim: int, state_dim: int, team_size: int) -> Algorithm:
    """SMFMARL for camps of `team_size` agents with observations f32[obs_dim] and team-centric
    global states f32[state_dim], in the config's critic view."""
    make = make_smfmarl_agent if config.critic_view == "agent" else make_smfmarl_team
    return make(config, obs_dim, state_dim, team_size)
