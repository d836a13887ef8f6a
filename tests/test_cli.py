"""`jaxswarm render` end to end, and its handling of bad input."""

import json
import os
import subprocess
import sys

from jaxswarm.cli import main


def test_render_writes_gif_snapshots_and_summary(tmp_path):
    out = tmp_path / "render"
    rc = main(["render", "--n-red", "3", "--n-blue", "3", "--steps", "12", "--out", str(out)])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] <= 12 and summary["winner"] in ("red", "blue", "draw", "not over")
    assert (out / "engagement.gif").stat().st_size > 1000
    assert (out / "snapshots.png").stat().st_size > 1000


def test_bad_policy_is_a_clean_error(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "jaxswarm",
            "render",
            "--red",
            "kamikaze",
            "--out",
            str(tmp_path / "x"),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "kamikaze" in proc.stderr and "Traceback" not in proc.stderr
    assert not os.path.exists(tmp_path / "x")


def test_unknown_command():
    assert main(["fly"]) == 2
