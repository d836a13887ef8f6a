"""notebooks/quickstart.ipynb runs (with the tiny config its first cell switches on), and the
committed copy carries its outputs, pictures included."""

import os

import nbformat
import pytest
from nbclient import NotebookClient

PATH = os.path.join(os.path.dirname(__file__), "..", "notebooks", "quickstart.ipynb")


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


@pytest.mark.slow
def test_the_notebook_runs_end_to_end_with_the_tiny_config(tmp_path):
    nb = nbformat.read(PATH, as_version=4)
    nb.cells[0].source = "TINY = True"
    client = NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    data = [out.get("data", {}) for out in outputs(nb)]
    assert any("image/png" in d for d in data) and any("image/gif" in d for d in data)
    text = "".join(out.get("text", "") for out in outputs(nb))
    for name in ("random", "pursuit", "opponent"):
        assert name in text
    assert (tmp_path / "runs" / "notebook-tiny" / "final.json").exists()
