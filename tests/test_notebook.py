"""The committed notebooks carry their outputs, pictures included. That they run (with the tiny
config their first cell switches on) is tested in tests/test_runner.py, beside the same tiny
run."""

import os

import nbformat

PATH = os.path.join(os.path.dirname(__file__), "..", "notebooks", "quickstart.ipynb")
PAPER = os.path.join(os.path.dirname(__file__), "..", "notebooks", "paper.ipynb")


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
