"""The command line: `jaxswarm render` end to end, and clean errors for bad input."""

import json
import os
import subprocess
import sys

import pytest

from jaxswarm.cli import main
from tests.tiny import TINY_ARGS


def cli(*args):
    return subprocess.run([sys.executable, "-m", "jaxswarm", *args], capture_output=True, text=True)


def test_render_writes_gif_snapshots_and_summary(tmp_path):
    out = tmp_path / "render"
    rc = main(["render", "--n-red", "3", "--n-blue", "3", "--steps", "12", "--out", str(out)])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["red"] == summary["blue"] == "pursuit"
    red, blue = summary["red_alive"], summary["blue_alive"]
    if summary["steps"] < 12:  # ended early: a camp was wiped out
        assert min(red, blue) == 0 and summary["winner"] in ("red", "blue", "draw")
    else:  # truncated: the camp with more UAVs alive wins
        expected = "red" if red > blue else "blue" if blue > red else "draw"
        assert summary["steps"] == 12 and summary["winner"] == expected
    assert (out / "engagement.gif").stat().st_size > 1000
    assert (out / "snapshots.png").stat().st_size > 1000


def test_bad_policy_is_a_clean_error(tmp_path):
    proc = cli("render", "--red", "kamikaze", "--out", str(tmp_path / "x"))
    assert proc.returncode == 2
    assert "kamikaze" in proc.stderr and "Traceback" not in proc.stderr
    assert not os.path.exists(tmp_path / "x")


def test_unknown_command():
    assert main(["fly"]) == 2


def test_a_bad_value_is_one_line_in_a_shell(tmp_path):
    """As a user's shell sees it (tests/test_bad_input.py has every case, in process)."""
    out = tmp_path / "run"
    proc = cli("train", *TINY_ARGS, "--out", str(out), "--select.score", "best")
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [
        "jaxswarm train: error: --select.score: 'best' is not one of ['min_win_rate', "
        "'mean_win_rate']"
    ]
    assert not out.exists()


def test_load_policy_of_a_missing_run_is_a_clear_error(tmp_path):
    import pytest

    import jaxswarm

    with pytest.raises(FileNotFoundError, match="not a training run"):
        jaxswarm.load_policy(str(tmp_path / "nothing"))


def test_render_plays_a_shipped_policy_in_its_own_game(tmp_path):
    out = tmp_path / "zoo"
    args = ["--red", "zoo:smfmarl-seed2", "--blue", "random", "--steps", "8", "--format", "gif"]
    assert main(["render", *args, "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["n_red"], summary["n_blue"], summary["red"]) == (15, 15, "zoo:smfmarl-seed2")
    assert summary["steps"] <= 8 and (out / "engagement.gif").stat().st_size > 1000


def test_render_writes_mp4_where_ffmpeg_is_found(tmp_path, monkeypatch):
    import matplotlib
    from matplotlib.animation import FFMpegWriter

    try:  # ffmpeg on PATH, or the binary of the imageio-ffmpeg package
        import imageio_ffmpeg

        monkeypatch.setitem(
            matplotlib.rcParams, "animation.ffmpeg_path", imageio_ffmpeg.get_ffmpeg_exe()
        )
    except ImportError:
        pass
    if not FFMpegWriter.isAvailable():
        pytest.skip("no ffmpeg here")
    out = tmp_path / "mp4"
    assert main(["render", "--n-red", "2", "--steps", "6", "--out", str(out)]) == 0
    data = (out / "engagement.mp4").read_bytes()
    assert data[4:8] == b"ftyp" and len(data) > 1000  # an MP4 container
    assert not (out / "engagement.gif").exists()


def test_mp4_without_ffmpeg_is_one_line_and_auto_falls_back_to_gif(tmp_path, monkeypatch, capsys):
    from matplotlib.animation import FFMpegWriter

    monkeypatch.setattr(FFMpegWriter, "isAvailable", classmethod(lambda cls: False))
    out = tmp_path / "none"
    assert main(["render", "--format", "mp4", "--out", str(out)]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "jaxswarm render: error: --format mp4 needs ffmpeg (on PATH, or matplotlib's "
        "animation.ffmpeg_path); --format gif needs nothing"
    ]
    assert not out.exists()
    assert main(["render", "--n-red", "2", "--steps", "4", "--out", str(out)]) == 0
    assert (out / "engagement.gif").exists()
