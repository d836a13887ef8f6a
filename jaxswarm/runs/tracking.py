"""Where a run's metrics go besides metrics.jsonl: TensorBoard event files in the run
directory, always, and Weights & Biases with `track` (`jaxswarm train --track`), both fed the
same records as metrics.jsonl, one per seed and chunk.

Each seed is a TensorBoard run of its own, `DIR/tensorboard/seedS`, so that
`tensorboard --logdir DIR/tensorboard` overlays the seeds. A scalar is named after its
metrics.jsonl field ("eval/random_win_rate" for `eval_random_win_rate`, "train/critic_loss"
for `critic_loss`) and stepped by env steps. A resumed run purges the events after the chunk
it resumes from (written before an interruption, as metrics.jsonl drops those lines).

W&B (the `track` extra: `pip install "jaxswarm[track]"`) logs to one W&B run whose id is the
run's id, so a resumed run continues it. It runs offline, writing to `DIR/wandb/` for
`wandb sync`, unless `WANDB_API_KEY` or `WANDB_MODE` says otherwise; `WANDB_PROJECT` names the
project (default "jaxswarm").
"""

from __future__ import annotations

import importlib.util
import os
import time
from typing import Any

from jaxswarm.training.config import TrainConfig, config_to_dict

NOT_SCALARS = ("chunk", "seed", "time")


def scalars(record: dict[str, Any]) -> dict[str, float]:
    """A metrics.jsonl record's numbers by tracking name: "eval/<name>" for `eval_<name>`,
    "train/<field>" for every other number."""
    out = {}
    for key, value in record.items():
        if key in NOT_SCALARS or isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        name = f"eval/{key[5:]}" if key.startswith("eval_") else f"train/{key}"
        out[name] = float(value)
    return out


class Tracking:
    """The run's trackers; `log(records)` after each chunk's metrics.jsonl lines, `close()`
    at the end. `start`: the chunk the run resumes from (0 for a new run, or a resumed one
    that had no checkpoint yet: its earlier events are all purged)."""

    def __init__(self, run_dir: str, config: TrainConfig, start: int, track: bool, run_id):
        from tensorboardX import SummaryWriter

        self.steps, self.many = config.steps_per_chunk, config.num_seeds > 1
        purge = start * self.steps + 1 if config.resume else None  # steps after the checkpoint
        self.writers = {
            seed: SummaryWriter(
                os.path.join(run_dir, "tensorboard", f"seed{seed}"), purge_step=purge
            )
            for seed in range(config.seed, config.seed + config.num_seeds)
        }
        self.wandb = _wandb_run(run_dir, config, run_id) if track else None

    def log(self, records: list[dict[str, Any]]) -> None:
        now = time.time()
        logged: dict[str, float] = {}
        for record in records:
            step = record["chunk"] * self.steps
            writer = self.writers[record["seed"]]
            for name, value in scalars(record).items():
                writer.add_scalar(name, value, step, walltime=now)
                logged[f"seed{record['seed']}/{name}" if self.many else name] = value
            writer.flush()
        if self.wandb is not None and records:
            self.wandb.log(logged, step=step)

    def close(self) -> None:
        for writer in self.writers.values():
            writer.close()
        if self.wandb is not None:
            self.wandb.finish()


def require_wandb() -> None:
    """ValueError, before a run starts, where `track` is asked for without wandb."""
    if importlib.util.find_spec("wandb") is None:
        raise ValueError('--track needs Weights & Biases: pip install "jaxswarm[track]"')


def _wandb_run(run_dir: str, config: TrainConfig, run_id):
    import wandb

    online = os.environ.get("WANDB_API_KEY") or os.environ.get("WANDB_MODE")
    return wandb.init(
        project=os.environ.get("WANDB_PROJECT", "jaxswarm"),
        name=os.path.basename(os.path.abspath(run_dir)),
        id=run_id,
        resume="allow",
        dir=run_dir,
        mode=None if online else "offline",
        config=config_to_dict(config),
    )
