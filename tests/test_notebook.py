"""The committed notebooks carry their outputs, pictures included, and run with the tiny config
their first cell switches on: the quick start in tests/test_runner.py, beside the same tiny
run; the paper notebook here."""

import os

import nbformat
import pytest
from nbclient import NotebookClient

PATH = os.path.join(os.path.dirname(__file__), "..", "notebooks", "quickstart.ipynb")
PAPER = os.path.join(os.path.dirname(__file__), "..", "notebooks", "paper.ipynb")


def execute_tiny(path, cwd):
    """The notebook at `path` executed in `cwd` with its first cell set to `TINY = True`."""
    nb = nbformat.read(path, as_version=4)
    nb.cells[0].source = "TINY = True"
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(cwd)}}
    ).execute()
    return nb


def outputs(nb, cell_type="code"):
    return [out for cell in nb.cells if cell.cell_type == cell_type for out in cell.outputs]


def test_the_committed_notebook_shows_its_results():
    nb = nbformat.read(PATH, as_version=4)
    assert nb.cells[0].source.strip().endswith("TINY = False")
    data = [out.get("data", {}) for out in outputs(nb)]
    assert sum("image/png" in d for d in data) >= 1  # the curves
    assert sum("image/gif" in d for d in data) >= 1  # the engagement
    text = "".join(out.get("text", "") for out in outputs(nb))
    assert "win rate (95% interval)" in text and "random" in text


def test_the_committed_paper_notebook_shows_its_results():
    nb = nbformat.read(PAPER, as_version=4)
    assert nb.cells[0].source.strip().endswith("TINY = False")
    data = [out.get("data", {}) for out in outputs(nb)]
    assert sum("image/png" in d for d in data) == 4  # curves, tournament, engagement, credit
    text = "".join(out.get("text", "") for out in outputs(nb))
    assert "| smfmarl | — |" in text and "| mfac |" in text  # the tournament's table


@pytest.mark.slow
def test_the_paper_notebook_runs_end_to_end_with_the_tiny_config(tmp_path):
    """Two tiny runs (SMFMARL and MFAC), the tournament, an engagement and the credit view.
    It runs beside tests/test_runner.py, on another core, rather than after it."""
    nb = execute_tiny(PAPER, tmp_path)
    root = tmp_path / "runs" / "paper-notebook-tiny"
    for name in ("smfmarl/final.json", "mfac/final.json", "tournament/tournament.csv",
                 "engagement.png", "credit.png"):  # fmt: skip
        assert (root / name).stat().st_size > 0, name
    data = [out.get("data", {}) for out in outputs(nb)]
    assert sum("image/png" in d for d in data) == 4  # curves, tournament, engagement, credit
    assert "| smfmarl | — |" in "".join(out.get("text", "") for out in outputs(nb))
