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


# A tiny run on the default preset ("tuned").
TRAIN_ARGS = [
    "--total-env-steps", "192", "--num-envs", "4", "--rollout-len", "4",
    "--updates-per-rollout", "1", "--batch-size", "8", "--buffer-size", "512",
    "--warmup-env-steps", "32", "--chunk-env-steps", "96", "--eval-episodes", "2",
    "--final-eval-episodes", "4",
    "--team-size", "2", "--n-obs", "2", "--n-obs-allies", "1",
    "--smfmarl.actor-hidden", "8", "--smfmarl.critic-hidden", "8",
    "--smfmarl.head-width", "4", "--smfmarl.embed-dim", "3", "--opponent-pool", "2",
    "--policy-average", "0.1", "--select-best", "--select-candidates", "2",
    "--select-episodes", "4",
]  # fmt: skip


def test_presets_set_the_starting_config_and_flags_override_it():
    from jaxswarm.cli import parse_train_args
    from jaxswarm.presets import tuned
    from jaxswarm.train import TrainConfig

    assert parse_train_args(["--preset", "paper"]) == TrainConfig()
    assert parse_train_args([]) == tuned() != TrainConfig()
    args = ["--batch-size", "32", "--preset=paper", "--smfmarl.num-coalitions", "3"]
    cfg = parse_train_args(args)
    assert (cfg.batch_size, cfg.smfmarl.num_coalitions, cfg.smfmarl.critic_view) == (32, 3, "team")
    for bad in (["--preset", "best"], ["--preset"]):
        proc = subprocess.run(
            [sys.executable, "-m", "jaxswarm", "train", *bad], capture_output=True, text=True
        )
        assert proc.returncode == 2 and "--preset" in proc.stderr and "Traceback" not in proc.stderr


def test_train_writes_a_run_that_resumes_exactly_and_loads_as_a_policy(tmp_path):
    import jax
    import numpy as np

    import jaxswarm

    out = tmp_path / "run"
    run = [*TRAIN_ARGS, "--total-env-steps", "288", "--checkpoint-every", "2", "--out", str(out)]
    assert main(["train", *run]) == 0
    assert sorted(os.listdir(out / "checkpoints")) == ["2", "3"]  # every 2nd chunk, and the last
    for name in ("config.json", "metrics.jsonl", "curves.png", "final.json"):
        assert (out / name).stat().st_size > 0, name
    records = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["chunk"] for r in records] == [1, 2, 3]
    assert {"eval_pursuit_win_rate", "eval_random_win_rate", "eval_opponent_win_rate",
            "critic_loss", "env_steps"} <= set(records[0])  # fmt: skip
    final = json.loads((out / "final.json").read_text())
    assert final["env_steps"] == 288 and final["eval_episodes"] == 4
    assert set(final["eval_latest_actor"]) == set(final["eval"])  # averaged vs latest actor
    # select_best: the output policy is the last chunk with the best score, the preset's: the
    # smallest margin of the reference win rates over (0.95, 0.6)
    margin = lambda rnd, pur: min(rnd - 0.95, pur - 0.6)
    scores = [margin(r["eval_random_win_rate"], r["eval_pursuit_win_rate"]) for r in records]
    running = [max(i for i in range(c + 1) if scores[i] == max(scores[: c + 1])) + 1
               for c in range(3)]  # fmt: skip
    assert [r["best_chunk"] for r in records[:2]] == running[:2]
    # the two best chunks (later ones win ties) are re-selected on fresh episodes at the end
    top = sorted(range(3), key=lambda i: (scores[i], i), reverse=True)[:2]
    candidates = final["candidates"]
    assert sorted(candidates["chunks"][0]) == sorted(i + 1 for i in top)
    assert candidates["select_episodes"] == 4 and len(candidates["select_scores"][0]) == 2
    assert candidates["select_scores"][0][0] >= candidates["select_scores"][0][1]
    rates = candidates["select_win_rates"]  # what the re-selection scores came from
    assert (candidates["select_score"], candidates["select_targets"]) == ("min", [0.95, 0.6])
    margins = [margin(r, p) for r, p in zip(rates["random"][0], rates["pursuit"][0])]
    np.testing.assert_allclose(margins, candidates["select_scores"][0], atol=1e-6)
    assert final["best_chunk"] == [candidates["chunks"][0][0]] == [records[-1]["best_chunk"]]
    assert np.isclose(final["best_score"][0], scores[final["best_chunk"][0] - 1])
    assert set(final["eval_last_policy"]) == set(final["eval"])

    policy, params = jaxswarm.load_policy(str(out))
    from jaxswarm.env import PursuitEvasion

    obs = jax.random.normal(jax.random.key(0), (2, PursuitEvasion(2, 2, 2, 1).obs_dim))
    actions = policy(params, obs, jax.random.key(1))
    assert actions.shape == (2, 2) and np.all(np.abs(np.asarray(actions)) <= 1)

    # experiments/candidates.py plays every kept candidate, in the re-selection's order, and
    # scores each as the run does
    import importlib.util

    path = os.path.join(os.path.dirname(__file__), "..", "experiments", "candidates.py")
    spec = importlib.util.spec_from_file_location("candidates", path)
    script = sys.modules["candidates"] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    rows = script.main(script.Args(str(out), episodes=4, seed=0))
    assert [r["chunk"] for r in rows] == candidates["chunks"][0]
    for r in rows:
        assert sum(r["random"]) == sum(r["pursuit"]) == 4
        assert np.isclose(r["score"], margin(r["random"][0] / 4, r["pursuit"][0] / 4), atol=1e-4)

    # Resume exactly: drop the last checkpoint (as if interrupted while writing it), resume:
    # chunk 3 is replayed from chunk 2's, its stale metrics replaced, and the policy is the same.
    import shutil

    shutil.rmtree(out / "checkpoints" / "3")
    assert main(["train", *run, "--resume"]) == 0
    _, resumed = jaxswarm.load_policy(str(out))
    for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(resumed)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    lines = (out / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(line)["chunk"] for line in lines] == [1, 2, 3]

    # A run directory is never overwritten, and resumes only with its own config; the error
    # names each differing field, nested ones dotted, and not the directory (a moved run resumes).
    assert main(["train", *run]) == 2
    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    changed = [*run, "--out", str(moved), "--resume", "--batch-size", "16",
               "--smfmarl.head-width", "5"]  # fmt: skip
    proc = subprocess.run(
        [sys.executable, "-m", "jaxswarm", "train", *changed], capture_output=True, text=True
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    message = proc.stderr.strip().splitlines()[-1]
    assert message.endswith(": batch_size: run 8, given 16; smfmarl.head_width: run 4, given 5")
    assert (moved / "metrics.jsonl").read_text().splitlines() == lines


def test_train_refuses_bad_input_cleanly(tmp_path):
    out = tmp_path / "run"
    cases = [
        (["--num-envs", "3"], "num_envs"),
        (["--resume"], "no run"),
    ]
    for extra, message in cases:
        proc = subprocess.run(
            [sys.executable, "-m", "jaxswarm", "train", *TRAIN_ARGS, "--out", str(out), *extra],
            capture_output=True,
            text=True,
        )
        assert proc.returncode == 2, proc.stderr
        assert message in proc.stderr and "Traceback" not in proc.stderr
    assert not (out / "config.json").exists()


def test_load_policy_of_a_missing_run_is_a_clear_error(tmp_path):
    import pytest

    import jaxswarm

    with pytest.raises(FileNotFoundError, match="not a training run"):
        jaxswarm.load_policy(str(tmp_path / "nothing"))
