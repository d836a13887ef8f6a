"""Training curves from a run's metrics (matplotlib, no display needed)."""

from __future__ import annotations

from collections import defaultdict

from jaxswarm.algos.base import CRITIC_LOSS


def plot_curves(records: list[dict], out_path: str, title: str | None = None) -> None:
    """Win rates against the frozen opponent, `pursuit` and `random`, the learner's reward and
    the critic loss over env steps, one line per seed, from metrics.jsonl's records
    (`RunDir.read_metrics`), under `title`. The critic loss is drawn from the first chunk that
    learnt (none is computed during the warm-up)."""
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
            "win rate",
            ["eval_opponent_win_rate", "eval_pursuit_win_rate", "eval_random_win_rate"],
        ),
        ("learner's reward per step (team sum)", "reward per step", ["learner_reward"]),
        ("critic loss", "loss (the algorithm's own)", [CRITIC_LOSS]),
    ]
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 3.9))
    for ax, (name, ylabel, keys) in zip(axes, panels):
        for seed, seed_records in sorted(runs.items()):
            if keys == [CRITIC_LOSS]:
                seed_records = [r for r in seed_records if r.get("learning", 1) > 0]
            steps = [r["env_steps"] for r in seed_records]
            for key in keys:
                label = key.replace("eval_", "").replace("_win_rate", "")
                label = label if len(runs) == 1 else f"{label}, seed {seed}"
                ax.plot(steps, [r[key] for r in seed_records], label=label)
        ax.set_title(name)
        ax.set_xlabel("env steps")
        ax.set_ylabel(ylabel)
        ax.xaxis.set_major_formatter(EngFormatter())  # 200k, 1.5M: no overlapping labels
        ax.grid(alpha=0.3)
        if len(keys) > 1:
            ax.set_ylim(-0.02, 1.02)
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0, -0.2), ncol=3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    plt.close(fig)
