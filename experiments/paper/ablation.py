"""The Shapley ablation: does Shapley credit beat mean field alone? SMFMARL as the default runs
it, and one change at a time, all in one tournament (every seed against every other, pooled
over seeds, 95% Wilson intervals):

- smfmarl: the default (agent-view critic, K = 2, member_weight 0);
- members: the members' term of the Shapley marginal in the actor (member_weight 1);
- team-view: the team-view critic of docs/model.md §2.3;
- k0, k1, k5: K = 0 (mean field alone: each agent's one coalition is the whole team), 1, 5;
- per: prioritised replay;
- mfac: mean-field actor-critic (Yang et al. 2018), a critic on the mean action alone;
- sqddpg: Shapley Q with joint actions masked to the coalition (Wang et al. 2020).

    python experiments/paper/ablation.py --profile quick   # --profile paper: 4M steps, 3 seeds

The quick profile trains one seed a variant (the nine runs' env steps are most of its time).

Writes into the results folder's ablation/: `tournament.*` (every seed) and `pooled.csv`,
`.md`, `.png` (runs pooled over seeds), and prints the default against each variant.
"""

from __future__ import annotations

import os

from common import PROFILES, parse, pooled_tournament, train

VARIANTS = {
    "smfmarl": ("smfmarl", {}),
    "members": ("smfmarl", {"smfmarl.member_weight": 1.0}),
    "team-view": ("smfmarl", {"smfmarl.critic_view": "team"}),
    "k0": ("smfmarl", {"smfmarl.num_coalitions": 0}),
    "k1": ("smfmarl", {"smfmarl.num_coalitions": 1}),
    "k5": ("smfmarl", {"smfmarl.num_coalitions": 5}),
    "per": ("smfmarl", {"replay.prioritised": True}),
    "mfac": ("mfac", {}),
    "sqddpg": ("sqddpg", {}),
}


def main() -> None:
    args = parse(__doc__)
    seeds = {"num_seeds": PROFILES[args.profile]["ablation_seeds"]}
    dirs = train(
        args, {name: (algo, {**changes, **seeds}) for name, (algo, changes) in VARIANTS.items()}
    )
    pooled_tournament(args, dirs, os.path.join(args.folder, "ablation"))


if __name__ == "__main__":
    main()
