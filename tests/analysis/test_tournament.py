"""`jaxswarm tournament`: runs of a continuous and a discrete algorithm and the reference
policies, every pairing played as `evaluate.match` plays it, its tables and chart."""

import csv
import json

import jax
import jax.numpy as jnp
import pytest

from jaxswarm.analysis.tournament import TournamentConfig, entrant_names, load_entrants
from jaxswarm.cli import main
from jaxswarm.evaluation.evaluate import match
from tests.helpers import make_run

EPISODES = 4


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    return [make_run(root / "a" / "smfmarl", "smfmarl"), make_run(root / "b" / "qmix", "qmix")]


def test_every_pairing_is_played_as_a_match_and_written(runs, tmp_path, capsys):
    out = tmp_path / "tournament"
    args = ["tournament", *runs, "--episodes", str(EPISODES), "--seed", "3", "--out", str(out),
            "--references", "random"]  # fmt: skip
    assert main(args) == 0
    names = ["smfmarl", "qmix", "random"]
    with open(out / "tournament.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["first"], r["second"]) for r in rows] == [
        (a, b) for a in names for b in names if a != b
    ]
    cell = {(r["first"], r["second"]): r for r in rows}
    for (a, b), r in cell.items():
        wins, losses, draws = int(r["wins"]), int(r["losses"]), int(r["draws"])
        assert wins + losses + draws == EPISODES
        assert (wins, losses) == (int(cell[(b, a)]["losses"]), int(cell[(b, a)]["wins"]))
        assert float(r["win_rate_low"]) <= float(r["win_rate"]) <= float(r["win_rate_high"])
    # the last pairing of the round robin (QMIX against random) is `evaluate.match` with the
    # last of the pairings' keys
    env, params, entrants = load_entrants(TournamentConfig(runs=tuple(runs)))
    key = jax.random.split(jax.random.key(3), 3)[2]
    counts = match(env, params, entrants["qmix"], entrants["random"], key, EPISODES)
    assert int(counts["wins"]) == int(cell[("qmix", "random")]["wins"])
    assert int(counts["losses"]) == int(cell[("qmix", "random")]["losses"])
    table = (out / "tournament.md").read_text()
    assert "| smfmarl | — |" in table and all(f"| {n} |" in table for n in names)
    assert json.loads((out / "tournament.json").read_text())["config"]["episodes"] == EPISODES
    assert (out / "tournament.png").stat().st_size > 10_000


def test_runs_of_another_game_are_refused(runs, tmp_path, capsys):
    other = make_run(tmp_path / "big", "smfmarl", **{"env.team_size": 3})
    assert main(["tournament", runs[0], other, "--out", str(tmp_path / "t")]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"jaxswarm tournament: error: {other} plays another game: env.team_size 3, {runs[0]} has 2"
    ]
    assert not (tmp_path / "t").exists()


def test_entrants_are_named_by_their_directories_until_distinct():
    assert entrant_names(("x/a/run", "x/b/qmix")) == ["run", "qmix"]
    assert entrant_names(("x/a/seed0", "x/b/seed0")) == ["a/seed0", "b/seed0"]


def test_a_run_of_several_seeds_enters_once_per_seed(tmp_path):
    run = make_run(tmp_path / "smfmarl", "smfmarl", num_seeds=2, seed=4)
    _, _, entrants = load_entrants(TournamentConfig(runs=(run,), references=("random",)))
    assert list(entrants) == ["smfmarl/seed4", "smfmarl/seed5", "random"]
    first, second = (jax.tree.leaves(entrants[f"smfmarl/seed{s}"][1]) for s in (4, 5))
    assert all(a.shape == b.shape for a, b in zip(first, second))
    assert any(not jnp.array_equal(a, b) for a, b in zip(first, second))
