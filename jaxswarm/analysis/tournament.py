"""`jaxswarm tournament RUN_DIR...`: every trained policy against every other and against the
reference policies, as the paper's 200-episode head-to-head (Fig. 3), with intervals.

    jaxswarm tournament runs/smfmarl-seed0 runs/qmix-seed0 runs/maddpg-seed0 --episodes 200

Each run directory's output policy (`jaxswarm.load_policy`, any algorithm, discrete or
continuous; each seed's, named `run/seedN`, for a run of several vmapped seeds), each policy
file's (`jaxswarm.runs.zoo`: `zoo:NAME` or `FILE.npz`, named NAME or FILE) and each
reference policy is an entrant; every pairing plays `episodes` episodes,
half with each entrant as red, all pairings in one batched rollout. The runs must share the
game (team size, observation slots, episode length). Writes to `out`:

- `tournament.csv`: one row per ordered pairing (first, second, episodes, wins, losses,
  draws, win_rate and its 95% Wilson interval), from the first's side;
- `tournament.md`: the matrix of the row's win rate against the column, W / L / D and the
  interval;
- `tournament.json`: the config and the rows;
- `tournament.png`: that matrix as a heatmap, and the first entrant's wins, draws and losses
  against each other entrant as bars (the paper's Fig. 3).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
from typing import Any

import tyro

from jaxswarm.evaluation.policies import REFERENCE_POLICIES
from jaxswarm.runs import zoo
from jaxswarm.runs.rundir import RunDir

GAME = ("team_size", "n_obs", "n_obs_allies", "max_steps", "arena")  # EnvConfig fields a game is


@dataclasses.dataclass(frozen=True)
class TournamentConfig:
    """Play every trained run's output policy against every other and the reference policies."""

    runs: tyro.conf.Positional[tuple[str, ...]] = ()
    """run directories of `jaxswarm train` or policy files (zoo:NAME, FILE.npz); at least one."""
    episodes: int = 200
    """episodes per pairing (even: half with each side as red)."""
    references: tuple[str, ...] = ("random", "pursuit")
    """reference policies that also enter (random, pursuit, evade; none: --references)."""
    seed: int = 0
    out: str = "runs/tournament"
    """directory for tournament.csv, .md, .json and .png."""

    def __post_init__(self):
        if not self.runs:
            raise ValueError("give at least one run directory")
        if self.episodes < 2 or self.episodes % 2:
            raise ValueError(f"--episodes must be even and >= 2, got {self.episodes}")
        for name in self.references:
            if name not in REFERENCE_POLICIES:
                raise ValueError(
                    f"--references {name!r} is not a policy; choose from "
                    f"{sorted(REFERENCE_POLICIES)}"
                )
        if os.path.exists(self.out) and not os.path.isdir(self.out):
            raise ValueError(f"--out {self.out} is a file: the tournament writes a directory")
        if len(self.runs) + len(self.references) < 2:
            raise ValueError("a tournament needs two entrants: add a run or a reference policy")
        for run in self.runs:
            if zoo.is_policy_file(run):
                try:
                    zoo.path_of(run)
                except FileNotFoundError as err:
                    raise ValueError(str(err)) from None
            elif not RunDir(run).is_run():
                raise ValueError(f"{run} is not a training run (no config.json)")
        names = entrant_names(self.runs) + list(self.references)
        for name in names:
            if names.count(name) > 1:
                raise ValueError(f"two entrants are named {name!r}: rename one of them")


def entrant_names(runs: tuple[str, ...]) -> list[str]:
    """Each run's directory name (a policy file's name without .npz), with its parents' until
    the names are distinct."""
    parts = [os.path.normpath(os.path.abspath(zoo.label(run))).split(os.sep) for run in runs]
    depth = 1
    while True:
        names = ["/".join(p[-depth:]) for p in parts]
        if len(set(names)) == len(names) or depth >= max(len(p) for p in parts):
            return names
        depth += 1


def load_game(runs: tuple[str, ...]) -> tuple[Any, Any, list]:
    """(env, env params, configs) of the game the runs play; ValueError naming the first run
    whose game differs from the first run's."""
    from jaxswarm.env import PursuitEvasion
    from jaxswarm.training.train import env_params

    configs = [
        zoo.read_config(run) if zoo.is_policy_file(run) else RunDir(run).read_config()
        for run in runs
    ]
    first = configs[0].env
    for run, config in zip(runs[1:], configs[1:]):
        for field in GAME:
            if getattr(config.env, field) != getattr(first, field):
                raise ValueError(
                    f"{run} plays another game: env.{field} {getattr(config.env, field)}, "
                    f"{runs[0]} has {getattr(first, field)}"
                )
    n = first.team_size
    env = PursuitEvasion(n, n, first.n_obs, first.n_obs_allies, arena=first.arena)
    return env, env_params(configs[0], env), configs


def load_entrants(cfg: TournamentConfig) -> tuple[Any, Any, dict]:
    """(env, env params, {name: (policy_fn, params)}) of the runs and the reference policies;
    ValueError naming the first run whose game differs from the first run's."""
    from jaxswarm.runs.load import load_policy

    env, params, configs = load_game(cfg.runs)
    entrants = {}
    for name, run, config in zip(entrant_names(cfg.runs), cfg.runs, configs):
        if config.num_seeds == 1 or zoo.is_policy_file(run):
            entrants[name] = load_policy(run)
            continue
        for i in range(config.num_seeds):  # a run of vmapped seeds enters once per seed
            entrants[f"{name}/seed{config.seed + i}"] = load_policy(run, i)
    entrants.update({name: (REFERENCE_POLICIES[name], None) for name in cfg.references})
    return env, params, entrants


def results_table(counts: dict, names: list[str], episodes: int) -> list[dict]:
    """One row per ordered pairing (a, b), a != b, from a's side, with the Wilson interval."""
    from jaxswarm.evaluation.evaluate import wilson_interval

    both = {}  # (a, b) -> a's (wins, losses), for both orders of each pairing
    for (a, b), c in counts.items():
        both[(a, b)], both[(b, a)] = (c["wins"], c["losses"]), (c["losses"], c["wins"])
    rows = []
    for a in names:
        for b in names:
            if a == b:
                continue
            wins, losses = (int(n) for n in both[(a, b)])
            low, high = wilson_interval(wins, episodes)
            rows.append({
                "first": a, "second": b, "episodes": episodes, "wins": wins, "losses": losses,
                "draws": episodes - wins - losses, "win_rate": wins / episodes,
                "win_rate_low": low, "win_rate_high": high,
            })  # fmt: skip
    return rows


def markdown(rows: list[dict], names: list[str]) -> str:
    cell = {(r["first"], r["second"]): r for r in rows}
    lines = [
        "Win rate of the row's entrant against the column's: W / L / D of "
        f"{rows[0]['episodes']} episodes (half as red), 95% Wilson interval.",
        "",
        "| | " + " | ".join(names) + " |",
        "|---" * (len(names) + 1) + "|",
    ]
    for a in names:
        cells = []
        for b in names:
            if a == b:
                cells.append("—")
                continue
            r = cell[(a, b)]
            cells.append(
                f"{r['win_rate']:.3f} ({r['wins']} / {r['losses']} / {r['draws']}; "
                f"{r['win_rate_low']:.2f}–{r['win_rate_high']:.2f})"
            )
        lines.append(f"| {a} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def labels_of(cfg: TournamentConfig) -> dict[str, str]:
    """What the plot calls each entrant: "SMFMARL seed 0 (zoo)", "QMIX seed 2 (runs/q2)",
    "random (reference)"; the entrant's own name where two labels would be the same."""
    _, _, configs = load_game(cfg.runs)
    labels = {}
    for name, run, config in zip(entrant_names(cfg.runs), cfg.runs, configs):
        where = "zoo" if run.startswith(zoo.PREFIX) else name
        seeds = range(config.seed, config.seed + config.num_seeds)
        if config.num_seeds == 1 or zoo.is_policy_file(run):
            labels[name] = f"{config.algo.upper()} seed {config.seed} ({where})"
        else:
            for seed in seeds:
                labels[f"{name}/seed{seed}"] = f"{config.algo.upper()} seed {seed} ({where})"
    labels.update({name: f"{name} (reference)" for name in cfg.references})
    if len(set(labels.values())) < len(labels):
        return {name: name for name in labels}
    return labels


def plot(rows: list[dict], names: list[str], path: str, labels: dict | None = None) -> None:
    """The win-rate matrix and the first entrant's wins, draws and losses against each
    opponent, entrants named by `labels` (default: their names)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    n = len(names)
    rate = np.full((n, n), np.nan)
    for r in rows:
        rate[names.index(r["first"]), names.index(r["second"])] = r["win_rate"]
    fig, (left, right) = plt.subplots(1, 2, figsize=(5 + 1.1 * n, 0.6 * n + 3))
    image = left.imshow(rate, vmin=0, vmax=1, cmap="RdBu")
    for i in range(n):
        for j in range(n):
            if i != j:
                shade = "white" if abs(rate[i, j] - 0.5) > 0.3 else "black"
                left.text(j, i, f"{rate[i, j]:.2f}", ha="center", va="center", color=shade)
    shown = [(labels or {}).get(name, name) for name in names]
    left.set_xticks(range(n), shown, rotation=45, ha="right")
    left.set_yticks(range(n), shown)
    left.set_xlabel("opponent")
    left.set_ylabel("entrant")
    left.set_title("win rate of the row against the column")
    fig.colorbar(image, ax=left, fraction=0.046, label="win rate")
    first = [r for r in rows if r["first"] == names[0]]
    y = np.arange(len(first))
    episodes = np.array([r["episodes"] for r in first])
    won = np.array([r["wins"] for r in first]) / episodes
    drawn = np.array([r["draws"] for r in first]) / episodes
    lost = np.array([r["losses"] for r in first]) / episodes
    right.barh(y, won, color="tab:blue", label="won")
    right.barh(y, drawn, left=won, color="tab:gray", label="drawn")
    right.barh(y, lost, left=won + drawn, color="tab:red", label="lost")
    low = won - np.array([r["win_rate_low"] for r in first])
    high = np.array([r["win_rate_high"] for r in first]) - won
    right.errorbar(won, y, xerr=[low, high], fmt="none", ecolor="black", capsize=3)
    right.set_yticks(y, [(labels or {}).get(r["second"], r["second"]) for r in first])
    right.set_xlim(0, 1)
    counts = "/".join(str(e) for e in sorted(set(episodes.tolist())))
    right.set_xlabel(f"share of the pairing's {counts} episodes (whiskers: 95% interval)")
    right.set_title(f"{shown[0]} against each opponent")
    right.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)  # beside the bars
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def tournament(cfg: TournamentConfig) -> list[dict]:
    """Plays the tournament of `cfg`, writes its files and returns its rows."""
    import jax

    from jaxswarm.evaluation.evaluate import round_robin
    from jaxswarm.runs.rundir import write_json, write_text

    env, params, entrants = load_entrants(cfg)
    os.makedirs(cfg.out, exist_ok=True)  # before the play: a directory that cannot be made
    names = list(entrants)
    pairings = len(names) * (len(names) - 1) // 2
    print(f"{len(names)} entrants, {pairings} pairings of {cfg.episodes} episodes: {names}")
    fns = {name: fn for name, (fn, _) in entrants.items()}

    @jax.jit
    def play(trees, key):  # the policies' params are arguments, not constants of the program
        pairs = {name: (fns[name], trees[name]) for name in names}
        return round_robin(env, params, pairs, key, cfg.episodes)

    trees = {name: tree for name, (_, tree) in entrants.items()}
    counts = jax.device_get(play(trees, jax.random.key(cfg.seed)))
    rows = results_table(counts, names, cfg.episodes)
    table = io.StringIO()
    writer = csv.DictWriter(table, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    write_text(os.path.join(cfg.out, "tournament.csv"), table.getvalue())
    summary = markdown(rows, names)
    write_text(os.path.join(cfg.out, "tournament.md"), summary)
    write_json(
        os.path.join(cfg.out, "tournament.json"), {"config": dataclasses.asdict(cfg), "rows": rows}
    )
    plot(rows, names, os.path.join(cfg.out, "tournament.png"), labels_of(cfg))
    print(summary)
    print(f"-> {cfg.out}/tournament.csv, tournament.md, tournament.json, tournament.png")
    return rows
