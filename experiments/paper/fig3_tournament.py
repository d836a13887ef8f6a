"""Fig. 3: the head-to-head tournament of SMFMARL, QMIX, MADDPG and COMA (and `random`,
`pursuit`): every seed's output policy against every other's, both sides, pooled over seeds,
with 95% Wilson intervals.

    python experiments/paper/fig3_tournament.py --profile quick   # --profile paper: 200 episodes

Writes into the results folder's fig3_tournament/: `tournament.*` (every seed an entrant) and
`pooled.csv`, `pooled.md`, `pooled.png` (the runs pooled over seeds; the bars are SMFMARL's
wins, draws and losses against each opponent, as the paper's Fig. 3).
"""

from __future__ import annotations

import os

from common import ALGORITHMS, parse, pooled_tournament, train


def main() -> None:
    args = parse(__doc__)
    dirs = train(args, ALGORITHMS)
    pooled_tournament(args, dirs, os.path.join(args.folder, "fig3_tournament"))


if __name__ == "__main__":
    main()
