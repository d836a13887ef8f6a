"""The credit view: each SMFMARL UAV's Shapley credit over one episode (a heatmap UAV x step,
catches and losses marked) from the trained run's critic (`jaxswarm.analysis.credit`), against
`pursuit` and against the trained QMIX.

    python experiments/paper/credit_view.py --profile quick   # reuses fig2's runs

Writes credit_<opponent>.png and credit_<opponent>.csv (one row per step and UAV) into the
results folder.
"""

from __future__ import annotations

import os

from common import ALGORITHMS, done, parse, train, write_csv

from jaxswarm.analysis import credit


def main() -> None:
    args = parse(__doc__)
    dirs = train(args, {name: ALGORITHMS[name] for name in ("smfmarl", "qmix")})
    paths = []
    for name, opponent in (("pursuit", "pursuit"), ("qmix", dirs["qmix"])):
        view = credit.run_credit(dirs["smfmarl"], opponent=opponent, seed=args.seed)
        png = os.path.join(args.folder, f"credit_{name}.png")
        csv_path = os.path.join(args.folder, f"credit_{name}.csv")
        credit.plot_credit(view, png)
        steps, n = view.credit.shape
        rows = [
            {
                "step": t, "uav": i, "alive": bool(view.alive[t, i]),
                "credit": float(view.credit[t, i]), "caught_an_enemy": bool(view.catches[t, i]),
                "removed": bool(view.losses[t, i]),
            }
            for t in range(steps) for i in range(n) if view.alive[t].any()
        ]  # fmt: skip
        write_csv(csv_path, rows)
        paths += [png, csv_path]
    done(paths)


if __name__ == "__main__":
    main()
