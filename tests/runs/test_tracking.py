"""What a run shows and records as it goes, on the tiny config: progress from inside a chunk,
TensorBoard event files, Weights & Biases (a stand-in module), wall-clock times in
metrics.jsonl, a run extended on resume and a new run from a saved config.json."""

import dataclasses
import importlib.machinery
import json
import shutil
import struct
import sys
import time
import types

import pytest
from tensorboardX.proto.event_pb2 import Event

import jaxswarm
from jaxswarm.cli import main
from jaxswarm.runs import tracking
from jaxswarm.runs.rundir import RunDir
from jaxswarm.training.progress import listening
from tests.helpers import tiny_config

pytestmark = pytest.mark.slow
TIMING = ("seconds_this_session",)


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "base"
    config = tiny_config(out=str(out), checkpoint_every=2)
    reports = []
    with listening(reports.append):
        res = jaxswarm.run(config, progress=False)
    return out, config, res, reports


def records_of(out):
    return [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]


def untimed(records):
    return [{k: v for k, v in r.items() if k not in ("time", "train_seconds")} for r in records]


def events(folder):
    """Every Event of the TensorBoard event files in `folder`, in file order."""
    out = []
    for file in sorted(folder.iterdir()):
        data, at = file.read_bytes(), 0
        while at < len(data):
            (length,) = struct.unpack("<Q", data[at : at + 8])
            out.append(Event.FromString(data[at + 12 : at + 12 + length]))
            at += 12 + length + 4  # length, its crc, the record, its crc
    return out


def scalars(folder):
    """{tag: [(step, value), ...]} of the event files in `folder`."""
    found = {}
    for event in events(folder):
        for value in event.summary.value:
            found.setdefault(value.tag, []).append((event.step, value.simple_value))
    return found


def test_a_chunk_reports_its_progress_at_every_iteration(result):
    out, config, res, reports = result
    per_iteration = config.collect.num_envs * config.collect.rollout_len
    assert reports == list(range(per_iteration, config.total_env_steps + 1, per_iteration))
    assert len(reports) == config.num_chunks * config.iterations_per_chunk > config.num_chunks


def test_metrics_lines_carry_the_wall_clock_time(result):
    out, *_ = result
    stamps = [time.strptime(r["time"], "%Y-%m-%dT%H:%M:%S%z") for r in records_of(out)]
    assert len(stamps) == 4 and stamps == sorted(stamps)


def test_tensorboard_gets_every_metric_of_every_chunk(result):
    out, config, res, _ = result
    found = scalars(out / "tensorboard" / f"seed{config.seed}")
    records = records_of(out)
    steps = [r["chunk"] * config.steps_per_chunk for r in records]
    assert found["eval/random_win_rate"] == [
        (s, pytest.approx(r["eval_random_win_rate"])) for s, r in zip(steps, records)
    ]
    assert found["train/critic_loss"] == [
        (s, pytest.approx(r["critic_loss"], rel=1e-6)) for s, r in zip(steps, records)
    ]
    assert set(found) == set(tracking.scalars(records[0]))


def test_a_run_extended_on_resume_continues_and_tensorboard_drops_the_replayed_steps(
    result, tmp_path
):
    out, config, res, _ = result
    copy = tmp_path / "extended"
    shutil.copytree(out, copy)
    shutil.rmtree(copy / "checkpoints" / "4")  # killed before its last checkpoint: resumes at 2
    longer = dataclasses.replace(config, out=str(copy), resume=True, total_env_steps=576)
    extended = jaxswarm.run(longer, progress=False)
    records = records_of(copy)
    assert [r["chunk"] for r in records] == [1, 2, 3, 4, 5, 6]
    assert untimed(records[:2]) == untimed(records_of(out))[:2]
    assert extended.final["env_steps"] == 576
    assert RunDir(str(copy)).read_config().total_env_steps == 576
    second = events(copy / "tensorboard" / f"seed{config.seed}")
    purged = [e.step for e in second if e.HasField("session_log")]
    assert purged == [2 * config.steps_per_chunk + 1]  # the steps after chunk 2 are discarded
    shorter = dataclasses.replace(longer, total_env_steps=192)
    with pytest.raises(ValueError, match="total_env_steps: run 576, given 192"):
        jaxswarm.run(shorter, progress=False)


def test_a_run_resumed_before_its_first_checkpoint_purges_every_earlier_event(result, tmp_path):
    out, config, *_ = result
    copy = tmp_path / "restarted"
    shutil.copytree(out, copy)
    shutil.rmtree(copy / "checkpoints")  # killed before its first checkpoint: it starts over
    (copy / "final.json").unlink()
    jaxswarm.run(dataclasses.replace(config, out=str(copy), resume=True), progress=False)
    found = events(copy / "tensorboard" / f"seed{config.seed}")
    assert [e.step for e in found if e.HasField("session_log")] == [1]  # steps >= 1 discarded
    assert [r["chunk"] for r in records_of(copy)] == [1, 2, 3, 4]


def test_a_new_run_from_a_saved_config_takes_the_flags_over_it(result, tmp_path):
    out, config, *_ = result
    again = tmp_path / "again"
    args = ["--config", str(out / "config.json"), "--out", str(again), "--seed", "3"]
    assert main(["train", *args]) == 0
    saved = json.loads((again / "config.json").read_text())
    assert saved == {**json.loads((out / "config.json").read_text()), "out": str(again), "seed": 3}
    assert main(["train", "--config", str(out), "--preset", "paper"]) == 2


def test_track_logs_the_same_metrics_to_weights_and_biases(result, tmp_path, monkeypatch):
    out, config, *_ = result
    calls = []
    fake = types.ModuleType("wandb")
    fake.__spec__ = importlib.machinery.ModuleSpec("wandb", None)
    fake.init = lambda **kw: calls.append(("init", kw)) or fake
    fake.log = lambda data, step: calls.append(("log", step, data))
    fake.finish = lambda: calls.append(("finish",))
    monkeypatch.setitem(sys.modules, "wandb", fake)
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.delenv("WANDB_MODE", raising=False)
    run_dir = tmp_path / "tracked"
    jaxswarm.run(dataclasses.replace(config, out=str(run_dir)), progress=False, track=True)
    (_, init), *logs, finish = calls
    assert init["id"] == RunDir(str(run_dir)).run_id() and init["mode"] == "offline"
    assert init["dir"] == str(run_dir) and init["config"]["algo"] == config.algo
    records = records_of(run_dir)
    assert [(step, data) for _, step, data in logs] == [
        (r["chunk"] * config.steps_per_chunk, tracking.scalars(r)) for r in records
    ]
    assert finish == ("finish",)


def test_track_without_wandb_is_refused_before_anything_is_written(tmp_path, monkeypatch):
    monkeypatch.setattr(tracking.importlib.util, "find_spec", lambda name: None)
    run_dir = tmp_path / "untracked"
    with pytest.raises(ValueError, match=r"--track needs Weights & Biases: pip install"):
        jaxswarm.run(tiny_config(out=str(run_dir)), progress=False, track=True)
    assert not run_dir.exists()
