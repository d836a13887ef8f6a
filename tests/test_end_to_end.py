"""What a user runs end to end: the committed notebooks carry their outputs, pictures included,
and run with the tiny config their first cell switches on; the prepared GPU benchmark runs its
tiny profile. The paper notebook runs first, beside tests/runs/test_runner.py on the other core;
by the time the quick start and the benchmark run (tests/tiny.py's config, as the runner's
run), their programs are in the session's compilation cache."""

import json
import os
import pathlib
import subprocess
import sys

import nbformat
import pytest
from nbclient import NotebookClient

PATH = os.path.join(os.path.dirname(__file__), "..", "notebooks", "quickstart.ipynb")
PAPER = os.path.join(os.path.dirname(__file__), "..", "notebooks", "paper.ipynb")
ROOT = pathlib.Path(__file__).resolve().parents[1]


def parameters(nb):
    """The notebook's parameters cell: tagged "parameters", right after the title."""
    (cell,) = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
    assert nb.cells.index(cell) == 1 and nb.cells[0].source.startswith("# ")
    return cell


def execute_tiny(path, cwd):
    """The notebook at `path` executed in `cwd` with its parameters cell set to `TINY = True`."""
    nb = nbformat.read(path, as_version=4)
    parameters(nb).source = "TINY = True"
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(cwd)}}
    ).execute()
    return nb


def outputs(nb, cell_type="code"):
    return [out for cell in nb.cells if cell.cell_type == cell_type for out in cell.outputs]


def test_the_committed_notebook_shows_its_results():
    nb = nbformat.read(PATH, as_version=4)
    assert parameters(nb).source.strip().endswith("TINY = False")
    assert not any("https://" in c.source for c in nb.cells if c.cell_type == "code")
    data = [out.get("data", {}) for out in outputs(nb)]
    assert sum("image/png" in d for d in data) >= 1  # the curves
    assert sum("image/gif" in d for d in data) >= 1  # the engagement
    text = "".join(out.get("text", "") for out in outputs(nb))
    assert "win rate (95% interval)" in text and "random" in text
    (line,) = [line for line in text.splitlines() if line.startswith("random ")]
    assert float(line.split()[4]) >= 0.5  # the output policy beats random


def test_the_committed_paper_notebook_shows_its_results():
    nb = nbformat.read(PAPER, as_version=4)
    assert parameters(nb).source.strip().endswith("TINY = False")
    assert not any("https://" in c.source for c in nb.cells if c.cell_type == "code")
    data = [out.get("data", {}) for out in outputs(nb)]
    assert sum("image/png" in d for d in data) == 4  # tournament, engagement, curves, credit
    text = "".join(out.get("text", "") for out in outputs(nb))
    for name in ("smfmarl-seed0", "smfmarl-seed2", "qmix-seed0", "maddpg-seed0", "coma-seed0"):
        assert f"| {name} |" in text, name  # the tournament's table of the shipped policies


@pytest.mark.slow
def test_the_paper_notebook_runs_end_to_end_with_the_tiny_config(tmp_path):
    """A tournament of two shipped policies, a shipped engagement, a tiny SMFMARL run and its
    credit view."""
    nb = execute_tiny(PAPER, tmp_path)
    root = tmp_path / "runs" / "paper-notebook-tiny"
    for name in ("smfmarl/final.json", "smfmarl/curves.png", "tournament/tournament.csv",
                 "engagement.png", "credit.png"):  # fmt: skip
        assert (root / name).stat().st_size > 0, name
    data = [out.get("data", {}) for out in outputs(nb)]
    assert sum("image/png" in d for d in data) == 4  # tournament, engagement, curves, credit
    assert "| smfmarl-seed0 | — |" in "".join(out.get("text", "") for out in outputs(nb))


@pytest.mark.slow
def test_the_notebook_runs_end_to_end_with_the_tiny_config(tmp_path):
    """The quick start's tiny run is tests/runs/test_runner.py's."""
    nb = execute_tiny(PATH, tmp_path)
    data = [out.get("data", {}) for out in outputs(nb)]
    assert any("image/png" in d for d in data) and any("image/gif" in d for d in data)
    text = "".join(out.get("text", "") for out in outputs(nb))
    for name in ("random", "pursuit", "opponent"):
        assert name in text
    assert (tmp_path / "runs" / "notebook-tiny" / "final.json").exists()


@pytest.mark.slow
def test_the_gpu_benchmark_runs_its_tiny_profile_and_writes_its_table(tmp_path):
    """experiments/bench_gpu.py, prepared for one GPU, runs unchanged here with its tiny
    profile (tests/tiny.py's config) and writes every part of its table."""
    out = tmp_path / "bench_gpu.json"
    proc = subprocess.run(
        [sys.executable, "experiments/bench_gpu.py", "--profile", "tiny", "--repeats", "1",
         "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    table = json.loads(out.read_text())
    assert table["profile"] == "tiny" and table["backend"] == "cpu" and table["device"]
    parts = [(r["part"], r["setting"]) for r in table["rows"]]
    assert parts == [
        ("env", "2v2, 8 envs"), ("train", "smfmarl, 4 envs"),
        ("run", "smfmarl, 384 env steps"),
    ]  # fmt: skip
    assert all(r["rate"] > 0 for r in table["rows"])
    assert set(table["rows"][-1]["final_win_rates"]) == {"random", "pursuit", "opponent"}
    assert proc.stdout.startswith(f"device: {table['device']} (cpu)")
