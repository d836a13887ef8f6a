"""Fig. 2: win rate during training of SMFMARL, QMIX, MADDPG and COMA, mean and spread over
seeds, against `random` and `pursuit` (each chunk's greedy evaluation, both sides).

    python experiments/paper/fig2_curves.py --profile quick   # --profile paper: 4M steps, 3 seeds

Writes fig2_curves.png and fig2_curves.csv (one row per algorithm, seed, chunk) into the
results folder.
"""

from __future__ import annotations

import os
from collections import defaultdict

import numpy as np
from common import ALGORITHMS, REFERENCES, done, metrics, parse, train, write_csv


def main() -> None:
    args = parse(__doc__)
    dirs = train(args, ALGORITHMS)
    rows = []
    for name, run in dirs.items():
        for r in metrics(run):
            rows.append({
                "algo": name, "seed": r["seed"], "chunk": r["chunk"], "env_steps": r["env_steps"],
                **{f"win_rate_{ref}": r[f"eval_{ref}_win_rate"] for ref in REFERENCES},
            })  # fmt: skip
    csv_path = os.path.join(args.folder, "fig2_curves.csv")
    png_path = os.path.join(args.folder, "fig2_curves.png")
    write_csv(csv_path, rows)
    plot(rows, png_path, args)
    done([png_path, csv_path])


def plot(rows: list[dict], path: str, args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import EngFormatter

    fig, axes = plt.subplots(1, len(REFERENCES), figsize=(6 * len(REFERENCES), 4), sharey=True)
    for ax, ref in zip(axes, REFERENCES):
        for name in dict.fromkeys(r["algo"] for r in rows):
            by_step = defaultdict(list)
            for r in rows:
                if r["algo"] == name:
                    by_step[r["env_steps"]].append(r[f"win_rate_{ref}"])
            steps = np.array(sorted(by_step))
            rates = [np.array(by_step[s]) for s in steps]
            mean = np.array([x.mean() for x in rates])
            line = ax.plot(steps, mean, label=f"{name} ({len(rates[0])} seeds)")[0]
            low, high = [x.min() for x in rates], [x.max() for x in rates]
            ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.2, lw=0)
        ax.set_title(f"win rate against {ref} (mean, band: min to max over seeds)", fontsize=10)
        ax.set_xlabel("env steps")
        ax.xaxis.set_major_formatter(EngFormatter())
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("win rate (greedy policy, both sides)")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Fig. 2, {args.profile} profile", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
