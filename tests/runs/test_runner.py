"""`jaxswarm.run` end to end on the tiny config: files, selection, resume, a run killed with
SIGKILL three times, the same run over two processes of two devices, refusals, and the same
result through Python and through `jaxswarm train`."""

import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxswarm
from jaxswarm.cli import main
from jaxswarm.runs import runner
from jaxswarm.runs.checkpoint import Checkpointer
from jaxswarm.runs.programs import compiled, program_key
from jaxswarm.runs.rundir import RunDir
from tests.helpers import tiny_config
from tests.tiny import TINY_ARGS

pytestmark = pytest.mark.slow
TIMING = ("seconds_this_session",)
ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "python"
    config = tiny_config(out=str(out), checkpoint_every=3)
    return out, config, jaxswarm.run(config, progress=False)


def records_of(out):
    return [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]


def without_timing(final):
    return {k: v for k, v in final.items() if k not in TIMING}


def raw(x):
    """An array's values: a typed PRNG key's raw data."""
    return jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x


def untimed_records(out):
    """metrics.jsonl without the chunks' wall times: what the same run must reproduce."""
    return [
        {k: v for k, v in r.items() if k not in ("time", "train_seconds")} for r in records_of(out)
    ]


def test_a_run_writes_its_files_as_it_goes(result):
    out, config, res = result
    assert sorted(os.listdir(out / "checkpoints")) == ["3", "4"]  # every 3rd chunk, and the last
    for name in ("config.json", "sessions.jsonl", "metrics.jsonl", "curves.png", "final.json"):
        assert (out / name).stat().st_size > 0, name
    (session,) = [json.loads(line) for line in (out / "sessions.jsonl").read_text().splitlines()]
    assert session["start_chunk"] == 0 and session["backend"] == jax.default_backend()
    assert session["packages"]["jax"] == jax.__version__
    assert session["devices"] == [str(d) for d in jax.devices()]
    assert json.loads((out / "final.json").read_text()) == res.final
    records = records_of(out)
    assert [r["chunk"] for r in records] == [1, 2, 3, 4]
    assert [r["env_steps"] for r in records] == [96, 192, 288, 384]
    assert {"eval_pursuit_win_rate", "eval_random_win_rate", "eval_opponent_win_rate",
            "critic_loss", "best_chunk"} <= set(records[0])  # fmt: skip
    assert res.final["env_steps"] == 384 and res.final["eval_episodes"] == 4


def test_selection_keeps_the_best_chunks_and_reselects_on_fresh_episodes(result):
    out, config, res = result
    records = records_of(out)
    scores = [min(r["eval_random_win_rate"], r["eval_pursuit_win_rate"]) for r in records]
    # the running best after each chunk, later chunks winning ties
    for c, record in enumerate(records[:-1]):
        best = max(range(c + 1), key=lambda i: (scores[i], i))
        assert record["best_chunk"] == best + 1
    top = sorted(range(4), key=lambda i: (scores[i], i), reverse=True)[:2]
    cands = res.final["candidates"]
    assert sorted(cands["chunks"][0]) == sorted(i + 1 for i in top)
    rates = cands["reselect_win_rates"]
    worst = np.minimum(rates["random"][0], rates["pursuit"][0])
    np.testing.assert_allclose(worst, cands["reselect_scores"][0], atol=1e-6)
    assert cands["reselect_scores"][0][0] >= cands["reselect_scores"][0][1]
    assert res.final["output_chunk"] == [cands["chunks"][0][0]] == [records[-1]["best_chunk"]]
    assert set(res.final["eval_last_policy"]) == set(res.final["eval"]) == {
        "opponent", "pursuit", "random"}  # fmt: skip


def test_the_output_policy_is_what_load_policy_reads(result):
    out, config, res = result
    policy, params = jaxswarm.load_policy(str(out))
    fn, own = res.policy()
    for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(own)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    obs = jax.random.normal(jax.random.key(0), (2, res.state.train.obs.shape[-1]))
    actions = policy(params, obs, jax.random.key(1))
    assert actions.shape == (2, 2) and np.all(np.abs(np.asarray(actions)) <= 1)


def test_the_cli_gives_the_same_run(result, tmp_path):
    out, config, res = result
    cli_out = tmp_path / "cli"
    assert main(["train", *TINY_ARGS, "--checkpoint-every", "3", "--out", str(cli_out)]) == 0
    final = json.loads((cli_out / "final.json").read_text())
    assert without_timing(final) == without_timing(res.final)
    # the same config and seed on the same machine: bit-identical metrics
    assert untimed_records(cli_out) == untimed_records(out)
    saved = json.loads((cli_out / "config.json").read_text())
    assert saved == {**json.loads((out / "config.json").read_text()), "out": str(cli_out)}


def test_resume_replays_from_the_last_checkpoint_exactly(result, tmp_path):
    out, config, res = result
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    shutil.rmtree(copy / "checkpoints" / "4")  # as if killed while writing the last one
    (copy / "final.json").unlink()
    resumed = jaxswarm.run(tiny_config(out=str(copy), checkpoint_every=3, resume=True), False)
    assert without_timing(resumed.final) == without_timing(res.final)
    assert [r["chunk"] for r in records_of(copy)] == [1, 2, 3, 4]
    for a, b in zip(jax.tree.leaves(res.policy_params), jax.tree.leaves(resumed.policy_params)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


def test_resume_after_the_last_checkpoint_records_the_reselection(result, tmp_path):
    """Killed after the last checkpoint, before final.json: nothing left to train, and the
    record is the uninterrupted run's, the re-selection's scores included."""
    out, config, res = result
    copy = tmp_path / "late"
    shutil.copytree(out, copy)
    (copy / "final.json").unlink()
    resumed = jaxswarm.run(tiny_config(out=str(copy), checkpoint_every=3, resume=True), False)
    assert without_timing(resumed.final) == without_timing(res.final)


def test_a_chunk_updates_the_state_in_place_and_never_under_a_checkpoint_write(result, tmp_path):
    """The compiled chunk donates its input state (one train state in memory, not two); a
    chunk that starts while an asynchronous save still writes the state leaves what is saved
    intact: the checkpoint restores to the state as it was."""
    _, config, res = result
    _, programs = compiled(program_key(config))
    state = programs.init(jax.vmap(jax.random.key)(np.arange(config.num_seeds)))
    train, _ = programs.chunk(state.train)
    old = train
    train, _ = programs.chunk(train)
    assert all(x.is_deleted() for x in jax.tree.leaves(old))
    state = state.replace(train=train)
    saved = [np.array(raw(x)) for x in jax.tree.leaves(state)]  # host copies
    ckpt = Checkpointer(str(tmp_path), keep=2)
    ckpt.save(2, state, programs.output(state))
    for _ in range(2):  # chunks while the save may still be writing
        train, _ = programs.chunk(train)
    ckpt.wait()
    _, restored = ckpt.restore(res.state)
    ckpt.close()
    for a, b in zip(jax.tree.leaves(restored), saved, strict=True):
        np.testing.assert_array_equal(np.asarray(raw(a)), b)


def killed_train(out, moment, resume=True):
    """`jaxswarm train` of the fixture's run in a new process, killed with SIGKILL at
    `moment` (tests/killed_run.py); True when it was."""
    args = [*TINY_ARGS, "--checkpoint-every", "3", "--out", str(out)]
    proc = subprocess.run(
        [sys.executable, "-m", "tests.runs.killed_run", moment, *args, *(["--resume"] * resume)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    return proc.stdout


def test_a_run_killed_three_times_resumes_to_the_uninterrupted_result(result, tmp_path):
    """Killed during a chunk, while a checkpoint is written and during the final evaluation,
    resumed each time: the uninterrupted run's final.json, metrics and train state, and a
    half-written checkpoint is never the one restored. The new processes load the fixture's
    programs from the session's compilation cache."""
    whole, config, res = result
    out = tmp_path / "killed"
    killed_train(out, "chunk:4", resume=False)  # checkpoint 3 may still be being written
    assert not (out / "final.json").exists()
    killed_train(out, "checkpoint:4")
    saved = sorted(os.listdir(out / "checkpoints"))
    assert saved == ["3", "4.orbax-checkpoint-tmp"], saved  # 4 was cut off mid-write
    stdout = killed_train(out, "final")
    (resuming,) = [line for line in stdout.splitlines() if "resuming" in line]
    assert resuming.endswith("resuming after chunk 3")  # not the cut-off 4
    assert sorted(os.listdir(out / "checkpoints")) == ["3", "4"]
    assert not (out / "final.json").exists()

    # the last resume in this process, with the fixture's compiled programs
    jaxswarm.run(tiny_config(out=str(out), checkpoint_every=3, resume=True), progress=False)
    final = lambda run: without_timing(json.loads((run / "final.json").read_text()))
    assert final(out) == final(whole)
    assert untimed_records(out) == untimed_records(whole)
    sessions = [json.loads(line) for line in (out / "sessions.jsonl").read_text().splitlines()]
    assert len(sessions) == 4 and [s["start_chunk"] for s in sessions[2:]] == [3, 4]
    assert sessions[0]["argv"][1] == "chunk:4"  # each session's command line
    states = []
    for run in (out, whole):
        ckpt = RunDir(str(run)).checkpointer()
        states.append(ckpt.restore(res.state))
        ckpt.close()
    (step, state), (step_whole, state_whole) = states
    assert step == step_whole == 4
    for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(state_whole), strict=True):
        np.testing.assert_array_equal(np.asarray(raw(a)), np.asarray(raw(b)))


def test_a_run_over_two_processes_of_two_devices_is_the_one_device_run(result, tmp_path):
    """`jaxswarm train` as two processes of two fake CPU devices each (tests/sharded_run.py,
    joined by `jax.distributed`): envs, replay items and each batch split over the four
    devices, gradients averaged across them, and the metrics, final.json and checkpoints of
    the fixture's one-device run; so does the run resumed by both processes from a
    checkpoint; its checkpoint restores on one device; four seeds on the four devices train
    as on one; a batch the devices cannot split is refused."""
    whole, config, res = result
    proc = subprocess.run(
        [sys.executable, "-m", "tests.runs.sharded_run", str(tmp_path)],
        cwd=ROOT, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    placed = json.loads((tmp_path / "placement.json").read_text())
    assert placed["processes"] == [0, 0]  # both processes exited 0
    envs = placed["envs"]  # as process 0 holds it: two of the four devices
    assert envs["devices"] == 4 and envs["all_reduce"]
    assert envs["obs"] == [[1, 1, 4, res.state.train.obs.shape[-1]]] * 2  # [seed, env, agent, obs]
    assert [shape[2] for shape in envs["buffer_items"]] == [64] * 2  # 256 items a device
    assert len({tuple(s) for s in envs["params"]}) == 1 and len(envs["params"]) == 2

    close = lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    for run in ("processes", "resumed"):
        records, expected = untimed_records(tmp_path / run), untimed_records(whole)
        assert [sorted(r) for r in records] == [sorted(r) for r in expected]
        for got, want in zip(records, expected):
            close([got[k] for k in sorted(got)], [want[k] for k in sorted(want)])
        final = lambda r: without_timing(json.loads((r / "final.json").read_text()))
        assert final(tmp_path / run)["eval"] == final(whole)["eval"], run
    sessions = (tmp_path / "resumed" / "sessions.jsonl").read_text().splitlines()
    assert [json.loads(s)["start_chunk"] for s in sessions] == [0, 3]
    ckpt = RunDir(str(tmp_path / "processes")).checkpointer()  # from 4 devices, onto one
    step, state = ckpt.restore(res.state)
    ckpt.close()
    devices = lambda s: s.train.obs.sharding.device_set
    assert step == 4 and devices(state) == devices(res.state)
    leaves = lambda s: jax.tree.leaves(s.train.algo)
    for a, b in zip(leaves(state), leaves(res.state), strict=True):
        close(np.asarray(a), np.asarray(b))

    seeds = placed["seeds"]
    assert seeds["devices"] == 4 and not seeds["all_reduce"]  # a seed a device, nothing shared
    assert seeds["params"][0][0] == 1 and len(seeds["params"]) == 2
    first = records_of(whole)[0]
    for name, values in seeds["chunk_metrics"].items():
        close(values[0], first[name])  # seed 0 of four trains as the fixture's seed 0
    assert placed["refused"] == (
        "devices: 4 devices divide neither num_seeds = 1 nor replay.batch_size = 6"
    )


def test_a_diverged_run_stops_with_one_line_and_resumes_from_its_last_good_checkpoint(
    result, tmp_path, monkeypatch, capsys
):
    """A chunk's parameters turn to NaN: `jaxswarm train` stops with one line and exit status
    1, writes that chunk's metrics but no checkpoint of it, and a resume from the checkpoint
    before gives the uninterrupted run's result."""
    out, config, res = result
    _, programs = compiled(program_key(config))  # the CLI run's programs
    chunk = programs.chunk

    def train(run_dir, poisoned_chunk):
        calls = []

        def poisoned(state):
            state, metrics = chunk(state)
            calls.append(1)
            if len(calls) == poisoned_chunk:
                nan = lambda x: x * jnp.nan if jnp.issubdtype(x.dtype, jnp.floating) else x
                state = state.replace(algo=jax.tree.map(nan, state.algo))
            return state, metrics

        monkeypatch.setattr(programs, "chunk", poisoned)
        code = main(["train", *TINY_ARGS, "--checkpoint-every", "1", "--out", str(run_dir)])
        monkeypatch.undo()
        err = capsys.readouterr().err  # the progress bar, then the one line
        assert code == 1 and "Traceback" not in err
        return err.splitlines()[-1]

    first = tmp_path / "first"
    assert train(first, 1) == (
        "jaxswarm train: error: chunk 1: the parameters are not all finite for seed 0; the run "
        "stopped and has no checkpoint"
    )
    assert os.listdir(first / "checkpoints") == []
    run_dir = tmp_path / "third"
    assert train(run_dir, 3) == (
        "jaxswarm train: error: chunk 3: the parameters are not all finite for seed 0; the run "
        f"stopped and keeps chunk 2's checkpoint in {run_dir / 'checkpoints'}"
    )
    assert sorted(os.listdir(run_dir / "checkpoints")) == ["1", "2"]
    assert [r["chunk"] for r in records_of(run_dir)] == [1, 2, 3]
    assert not (run_dir / "final.json").exists()
    resumed = jaxswarm.run(tiny_config(out=str(run_dir), checkpoint_every=1, resume=True), False)
    assert without_timing(resumed.final) == without_timing(res.final)
    assert [r["chunk"] for r in records_of(run_dir)] == [1, 2, 3, 4]


def test_a_non_finite_metric_is_named_with_its_seed():
    config = tiny_config(seed=5, num_seeds=2)
    finite = np.array([True, True])
    metrics = {"episodes": np.array([3, 4]), "critic_loss": np.array([0.5, np.inf])}
    assert runner._non_finite(config, metrics, finite) == "critic_loss is inf for seed 6"
    metrics["critic_loss"] = np.array([0.5, 0.25])
    assert runner._non_finite(config, metrics, finite) is None
    assert runner._non_finite(config, metrics, np.array([False, True])) == (
        "the parameters are not all finite for seed 5"
    )


def test_a_run_directory_is_never_overwritten_and_resumes_only_with_its_config(result, tmp_path):
    out, config, res = result
    with pytest.raises(FileExistsError, match="already holds a run"):
        jaxswarm.run(config, progress=False)
    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    other = tiny_config(out=str(moved), resume=True, **{"replay.batch_size": 16})
    with pytest.raises(ValueError) as err:
        jaxswarm.run(other, progress=False)
    # each differing field, nested ones dotted, and not the directory (a moved run resumes)
    assert str(err.value).endswith(
        ": checkpoint_every: run 3, given 5; replay.batch_size: run 8, given 16"
    )
    assert (moved / "metrics.jsonl").read_text() == (out / "metrics.jsonl").read_text()


# Faults met during a run: (the case as docs/reliability.md lists it, the line on stderr, the
# exit status); RUN is the run directory
FAULTS = [
    (
        "Ctrl-C (SIGINT) during chunk 3",
        "jaxswarm train: interrupted after chunk 2 of 4 (the run keeps chunk 2's checkpoint); "
        "resume with: jaxswarm train --resume --out RUN",
        130,
    ),
    (
        "the disk fills while a metrics line is appended",
        "jaxswarm train: error: RUN/metrics.jsonl: No space left on device",
        1,
    ),
    (
        "`--resume` of a run whose metrics.jsonl ends in a line cut short",
        "jaxswarm: RUN/metrics.jsonl: line 3 is cut short (an interrupted write); it is ignored",
        0,
    ),
    (
        "`--resume` where the newest checkpoint's data changed",
        "jaxswarm: checkpoint 4 in RUN/checkpoints is damaged (state/DATA differs from its "
        "recorded SHA-256); using checkpoint 3",
        0,
    ),
    (
        "`--resume` where checkpoints/ was copied from another run of the same config and seed",
        "jaxswarm train: error: checkpoint 4 in RUN/checkpoints belongs to another run: run_id "
        "OTHER... there, THIS... here",
        2,
    ),
]
FAULT = {case: (line, code) for case, line, code in FAULTS}


def cli_train(run_dir, capsys, *args):
    """(exit status, last stderr line with the run directory as RUN) of `jaxswarm train`."""
    code = main(["train", *args])
    err = capsys.readouterr().err.replace(str(run_dir), "RUN").splitlines()
    return code, err


def test_ctrl_c_names_the_resume_command_which_continues_from_the_runs_own_config(
    result, tmp_path, monkeypatch, capsys
):
    out, config, res = result
    _, programs = compiled(program_key(config))
    chunk, calls = programs.chunk, []

    def interrupted(state):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return chunk(state)

    monkeypatch.setattr(programs, "chunk", interrupted)
    run_dir = tmp_path / "stopped"
    args = [*TINY_ARGS, "--checkpoint-every", "1", "--out", str(run_dir)]
    code, err = cli_train(run_dir, capsys, *args)
    assert (err[-1], code) == FAULT["Ctrl-C (SIGINT) during chunk 3"]
    monkeypatch.undo()
    # the command the line gives, as it is: the run's own config.json
    assert main(["train", "--resume", "--out", str(run_dir)]) == 0
    assert without_timing(json.loads((run_dir / "final.json").read_text())) == without_timing(
        res.final
    )
    assert [r["chunk"] for r in records_of(run_dir)] == [1, 2, 3, 4]


def test_a_full_disk_is_one_line_and_the_torn_metrics_line_is_dropped_on_resume(
    result, tmp_path, monkeypatch, capsys
):
    out, config, res = result
    append, calls = RunDir.append_metrics, []

    def full(self, records):
        calls.append(1)
        if len(calls) < 3:
            return append(self, records)
        with open(self.file("metrics.jsonl"), "a") as f:
            f.write(json.dumps(records[0])[:40])  # what fitted before the disk was full
        raise OSError(28, "No space left on device", self.file("metrics.jsonl"))

    monkeypatch.setattr(RunDir, "append_metrics", full)
    run_dir = tmp_path / "full"
    code, err = cli_train(run_dir, capsys, *TINY_ARGS, "--out", str(run_dir))
    assert (err[-1], code) == FAULT["the disk fills while a metrics line is appended"]
    monkeypatch.undo()
    code, err = cli_train(run_dir, capsys, "--resume", "--out", str(run_dir))
    torn = FAULT["`--resume` of a run whose metrics.jsonl ends in a line cut short"]
    assert code == torn[1] and torn[0] in err
    assert [r["chunk"] for r in records_of(run_dir)] == [1, 2, 3, 4]  # every line whole
    assert without_timing(json.loads((run_dir / "final.json").read_text())) == without_timing(
        res.final
    )


def state_data(run_dir, step):
    """The largest data file of checkpoint `step`'s run state."""
    files = [p for p in (run_dir / "checkpoints" / str(step) / "state").rglob("*") if p.is_file()]
    return max((p for p in files if p.parent.name == "d"), key=lambda p: p.stat().st_size)


def test_resume_passes_over_a_damaged_checkpoint_to_the_newest_intact_one(result, tmp_path, capsys):
    out, config, res = result
    copy = tmp_path / "damaged"
    shutil.copytree(out, copy)
    (copy / "final.json").unlink()
    data = state_data(copy, 4)
    flipped = bytearray(data.read_bytes())
    flipped[len(flipped) // 2] ^= 0x01
    data.write_bytes(bytes(flipped))
    resumed = jaxswarm.run(tiny_config(out=str(copy), checkpoint_every=3, resume=True), False)
    err = capsys.readouterr().err.replace(str(copy), "RUN")
    line = FAULT["`--resume` where the newest checkpoint's data changed"][0]
    assert line.replace("state/DATA", os.path.relpath(data, copy / "checkpoints" / "4")) in err
    assert without_timing(resumed.final) == without_timing(res.final)
    assert sorted(os.listdir(copy / "checkpoints")) == ["3", "4"]


def test_resume_refuses_the_checkpoints_of_another_run_of_the_same_config(result, tmp_path, capsys):
    out, config, res = result
    other = tmp_path / "other"
    runner.open_run_dir(RunDir(str(other)), tiny_config(out=str(other), checkpoint_every=3))
    shutil.copytree(out / "checkpoints", other / "checkpoints")
    code, err = cli_train(other, capsys, "--resume", "--out", str(other))
    ids = RunDir(str(out)).run_id()[:8], RunDir(str(other)).run_id()[:8]
    line, status = FAULT[
        "`--resume` where checkpoints/ was copied from another run of the same config and seed"
    ]
    assert (err[-1], code) == (line.replace("OTHER", ids[0]).replace("THIS", ids[1]), status)
    assert sorted(os.listdir(other / "checkpoints")) == ["3", "4"]  # nothing deleted


def test_docs_reliability_lists_every_fault():
    doc = (ROOT / "docs" / "reliability.md").read_text()
    missing = [f"| {c} | `{line}` | {code} |" for c, line, code in FAULTS]
    missing = [row for row in missing if row not in doc]
    assert not missing, "\n".join(missing)
