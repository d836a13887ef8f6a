"""A run killed with SIGKILL (during a chunk, during a checkpoint write, during the final
evaluation) and resumed each time ends exactly as the uninterrupted run: the same final.json,
metrics and train state, and a half-written checkpoint is never the one restored."""

import json
import os
import pathlib
import signal
import subprocess
import sys

import jax
import numpy as np
import pytest

import jaxswarm
from jaxswarm.checkpoint import Checkpointer
from tests.helpers import tiny_config
from tests.tiny import TINY_ARGS

pytestmark = pytest.mark.slow
ROOT = pathlib.Path(__file__).resolve().parents[1]
ARGS = [*TINY_ARGS, "--checkpoint-every", "2"]


def train(out, moment, resume=True):
    """`jaxswarm train` in a new process, killed at `moment` (tests/killed_run.py)."""
    extra = ["--resume"] if resume else []
    return subprocess.run(
        [sys.executable, "-m", "tests.killed_run", moment, *ARGS, "--out", str(out), *extra],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )


def killed(proc):
    return proc.returncode == -signal.SIGKILL


def records(out):
    lines = (out / "metrics.jsonl").read_text().splitlines()
    return [{k: v for k, v in json.loads(line).items() if k != "train_seconds"} for line in lines]


def final(out):
    record = json.loads((out / "final.json").read_text())
    record.pop("seconds_this_session")
    return record


def last_state(out, like):
    ckpt = Checkpointer(str(out))
    try:
        return ckpt.restore(like)
    finally:
        ckpt.close()


def test_a_run_killed_three_times_resumes_to_the_uninterrupted_result(tmp_path):
    whole = tmp_path / "whole"
    reference = jaxswarm.run(tiny_config(out=str(whole), checkpoint_every=2), progress=False)
    out = tmp_path / "killed"

    proc = train(out, "chunk:3", resume=False)  # checkpoint 2 may still be being written
    assert killed(proc), proc.stderr
    assert not (out / "final.json").exists()

    proc = train(out, "checkpoint:4")
    assert killed(proc), proc.stderr
    saved = sorted(os.listdir(out / "checkpoints"))
    assert saved == ["2", "4.orbax-checkpoint-tmp"], saved  # 4 was cut off mid-write

    proc = train(out, "final")
    assert killed(proc), proc.stderr
    assert proc.stdout.splitlines()[0].endswith("resuming after chunk 2")  # not the cut-off 4
    assert sorted(os.listdir(out / "checkpoints")) == ["2", "4"]
    assert not (out / "final.json").exists()

    # the last resume in this process: it reuses the programs the uninterrupted run compiled
    resumed = jaxswarm.run(tiny_config(out=str(out), checkpoint_every=2, resume=True), False)
    assert resumed.final["env_steps"] == reference.final["env_steps"]
    assert final(out) == final(whole)
    assert records(out) == records(whole)
    assert [r["chunk"] for r in records(out)] == [1, 2, 3, 4]
    sessions = [json.loads(line) for line in (out / "sessions.jsonl").read_text().splitlines()]
    assert [s["start_chunk"] for s in sessions[2:]] == [2, 4] and len(sessions) == 4
    assert sessions[0]["argv"][1] == "chunk:3"  # each session's command line
    step, state = last_state(out, reference.state)
    step_whole, state_whole = last_state(whole, reference.state)
    assert step == step_whole == 4
    for a, b in zip(arrays(state), arrays(state_whole), strict=True):
        np.testing.assert_array_equal(a, b)


def arrays(tree):
    """Every array of a train state, keys as their raw data."""
    raw = lambda x: (
        jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x
    )
    return [np.asarray(raw(x)) for x in jax.tree.leaves(tree)]
