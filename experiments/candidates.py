"""Every kept candidate of a finished run (`select.candidates`) on many fresh episodes: for
each one its chunk, chunk score and win / loss / draw against each reference policy, both side
assignments, with the score the run's `select.score` gives those rates. So a researcher can
see what the re-selection chose from, on more episodes than it had.

    python experiments/candidates.py runs/train --episodes 1000 --seed 101

Restores the last checkpoint's whole train state (the replay buffer included).
"""

from __future__ import annotations

import dataclasses
import sys

import jax
import numpy as np
import tyro


@dataclasses.dataclass(frozen=True)
class Args:
    run_dir: tyro.conf.Positional[str]
    episodes: int = 1000  # per reference policy, half a side (even)
    seed: int = 101
    seed_index: int = 0  # which of a multi-seed run's seeds


def main(args: Args) -> list[dict]:
    from jaxswarm.evaluation.evaluate import matches
    from jaxswarm.evaluation.policies import REFERENCE_POLICIES
    from jaxswarm.runs.load import load_run_state
    from jaxswarm.runs.rundir import RunDir
    from jaxswarm.training import selection
    from jaxswarm.training.config import SELECTION_RIVALS

    cfg = RunDir(args.run_dir).read_config()
    if args.episodes < 2 or args.episodes % 2:
        raise ValueError(f"--episodes must be even and >= 2, got {args.episodes}")
    if not cfg.select.candidates:
        raise ValueError(f"{args.run_dir} was trained with select.candidates 0: no candidates")
    if not 0 <= args.seed_index < cfg.num_seeds:
        raise ValueError(f"--seed-index must be in [0, {cfg.num_seeds}), got {args.seed_index}")
    trainer, step, state = load_run_state(args.run_dir)
    state = jax.tree.map(lambda x: x[args.seed_index], state)
    rivals = {name: (REFERENCE_POLICIES[name], None) for name in SELECTION_RIVALS}
    policy = trainer.algo.policy
    play = jax.jit(
        lambda p, key: matches(trainer.env, trainer.params, (policy, p), rivals, key, args.episodes)
    )
    key = jax.random.key(args.seed)  # the same episodes for every candidate
    print(f"{args.run_dir}: checkpoint after chunk {step}, {args.episodes} episodes a reference")
    rows = []
    cands = state.candidates
    for slot, chunk in enumerate(np.asarray(cands.chunk).tolist()):
        if chunk == 0:
            continue  # an empty slot
        ev = jax.device_get(play(jax.tree.map(lambda x: x[slot], cands.params), key))
        score = float(selection.score(selection.reference_win_rates(ev), cfg.select.score))
        row = {"slot": slot, "chunk": chunk, "chunk_score": float(cands.score[slot])}
        row.update(
            {name: [int(ev[name][k]) for k in ("wins", "losses", "draws")] for name in rivals}
        )
        row["score"] = round(score, 4)
        rows.append(row)
        counts = ", ".join(
            f"{name} {w} / {lo} / {d} = {w / args.episodes:.3f}"
            for name, (w, lo, d) in ((n, row[n]) for n in rivals)
        )
        print(
            f"slot {slot} (chunk {chunk}, chunk score {row['chunk_score']:.3f}): {counts}; "
            f"{cfg.select.score} {score:.4f}"
        )
    return rows


if __name__ == "__main__":
    try:
        main(tyro.cli(Args))
    except (ValueError, FileNotFoundError) as err:
        print(f"candidates: error: {err}", file=sys.stderr)
        sys.exit(2)
