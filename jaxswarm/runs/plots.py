"""Training curves from a run's metrics (matplotlib, no display needed)."""

from __future__ import annotations

from collections import defaultdict

from jaxswarm.algos.base import CRITIC_LOSS


def plot_curves(records: list[dict], out_path: str) -> None:
    """Win rates against the frozen opponent, `pursuit` and `random`, the learner's reward and
    the critic loss over env steps, one line per seed, from metrics.jsonl's records
    (`RunDir.read_metrics`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import EngFormatter

    runs = defaultdict(list)
    for record in records:
        runs[record["seed"]].append(record)
    panels = [
        (
            "win rate (greedy, both sides)",
            ["eval_opponent_win_rate", "eval_pursuit_win_rate", "eval_random_win_rate"],
        ),
        ("learner reward per step (team sum)", ["learner_reward"]),
        ("critic loss", [CRITIC_LOSS]),
    ]
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 3.6))
    for ax, (title, keys) in zip(axes, panels):
        for seed, records in sorted(runs.items()):
            steps = [r["env_steps"] for r in records]
            for key in keys:
                label = key.replace("eval_", "").replace("_win_rate", "")
                ax.plot(steps, [r[key] for r in records], label=f"{label} (seed {seed})")
        ax.set_title(title)
        ax.set_xlabel("env steps")
        ax.xaxis.set_major_formatter(EngFormatter())  # 200k, 1.5M: no overlapping labels
        ax.grid(alpha=0.3)
        if len(keys) > 1:
            ax.set_ylim(-0.02, 1.02)
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    plt.close(fig)
