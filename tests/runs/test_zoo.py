"""Policy files (`jaxswarm.runs.zoo`): a run's output policy exported to one file loads as the
run directory's does and enters a tournament; a file that does not fit its config is refused;
and every policy shipped in the package still plays as its recorded evaluation says."""

import json

import jax
import numpy as np
import pytest

import jaxswarm
from jaxswarm.analysis.tournament import TournamentConfig, tournament
from jaxswarm.cli import main
from jaxswarm.env import PursuitEvasion
from jaxswarm.evaluation.evaluate import wilson_interval
from jaxswarm.runs import zoo
from jaxswarm.runs.rundir import RunDir
from tests.helpers import make_run


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return make_run(tmp_path_factory.mktemp("runs") / "tiny", "mfac")


def test_a_policy_file_holds_the_runs_output_policy_and_config(run, tmp_path):
    path = str(tmp_path / "tiny.npz")
    assert main(["export", run, "--out", path]) == 0
    (_, from_run), (policy, from_file) = jaxswarm.load_policy(run), jaxswarm.load_policy(path)
    for a, b in zip(jax.tree.leaves(from_run), jax.tree.leaves(from_file), strict=True):
        np.testing.assert_array_equal(a, b)
    meta = zoo.read_meta(path)
    with open(f"{run}/config.json") as f:
        assert meta["config"] == json.load(f)
    assert meta["final"] is None and meta["seed_index"] == 0  # the run has not ended
    obs = np.ones((2, PursuitEvasion(2, 2, 2, 1).obs_dim), np.float32)
    assert policy(from_file, obs, jax.random.key(0)).shape == (2, 2)


def test_a_seed_of_a_run_of_several_exports_under_its_seeds_name(tmp_path):
    run = make_run(tmp_path / "two", "mfac", num_seeds=2)
    out = tmp_path / zoo.default_name(run, 1, RunDir(run).read_config())
    assert out.name == "two-seed1.npz"
    assert main(["export", run, "--seed-index", "1", "--out", str(out)]) == 0
    (_, seed1), (_, from_file) = jaxswarm.load_policy(run, 1), jaxswarm.load_policy(str(out))
    for a, b in zip(jax.tree.leaves(seed1), jax.tree.leaves(from_file), strict=True):
        np.testing.assert_array_equal(a, b)
    assert zoo.read_meta(str(out))["seed_index"] == 1
    with pytest.raises(FileExistsError, match="exists: pass --overwrite"):
        zoo.export_policy(run, str(out), 0)
    zoo.export_policy(run, str(out), 0, overwrite=True)
    assert zoo.read_meta(str(out))["seed_index"] == 0


def test_a_policy_file_enters_a_tournament_beside_its_run(run, tmp_path):
    path = str(tmp_path / "tiny.npz")
    zoo.export_policy(run, path)
    cfg = TournamentConfig(runs=(run, path), episodes=2, references=("random",), out=str(tmp_path))
    names = {r["first"] for r in tournament(cfg)}
    # the file is named as the run directory is (tiny), told apart by its parent folder
    assert names == {f"{run.split('/')[-2]}/tiny", f"{tmp_path.name}/tiny", "random"}


def test_a_policy_file_that_does_not_fit_its_config_is_refused(run, tmp_path):
    path = str(tmp_path / "tiny.npz")
    zoo.export_policy(run, path)
    with np.load(path) as data:
        arrays = dict(data)
    meta = json.loads(str(arrays["meta"]))
    meta["config"]["mfac"]["actor_hidden"] = [16]  # another network than the arrays'
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match="its arrays do not fit the mfac policy of its config"):
        jaxswarm.load_policy(path)
    with pytest.raises(ValueError, match="holds one policy: seed_index must be 0"):
        jaxswarm.load_policy(path, 1)
    with pytest.raises(ValueError, match="a policy file ends in .npz"):
        zoo.export_policy(run, str(tmp_path / "tiny.bin"))
    with pytest.raises(FileNotFoundError, match="no shipped policy 'none'; the package ships"):
        jaxswarm.load_policy("zoo:none")
    with pytest.raises(FileNotFoundError, match="no shipped policy"):
        jaxswarm.load_policy("zoo:../zoo/" + (zoo.shipped() or ["x"])[0])  # names, not paths
    with open(path, "rb") as f:
        data = f.read()
    for broken in (data[: len(data) // 2], b"not a zip", np.zeros(3).tobytes()):
        with open(path, "wb") as f:
            f.write(broken)
        with pytest.raises(ValueError, match="is not a jaxswarm policy file"):
            jaxswarm.load_policy(path)


def test_entrants_that_would_share_a_name_are_refused(run, tmp_path):
    path = zoo.export_policy(run, run + ".npz")  # named as the run itself
    with pytest.raises(ValueError, match="two entrants are named"):
        TournamentConfig(runs=(run, path), out=str(tmp_path))
    with pytest.raises(ValueError, match="two entrants are named 'random'"):
        TournamentConfig(runs=(zoo.export_policy(run, str(tmp_path / "random.npz")),))


@pytest.mark.skipif(not zoo.shipped(), reason="no policy is shipped")
def test_every_shipped_policy_loads():
    for name in zoo.shipped():
        policy, params = jaxswarm.load_policy(f"zoo:{name}")
        meta = zoo.read_meta(f"zoo:{name}")
        assert meta["final"]["env_steps"] >= 4_000_000, name  # a full run's output
        assert jax.tree.leaves(params), name


@pytest.mark.slow
@pytest.mark.skipif(not zoo.shipped(), reason="no policy is shipped")
def test_every_shipped_policy_plays_random_as_its_final_evaluation_says(tmp_path):
    """20 fresh episodes of each shipped policy against `random`, in one batched tournament:
    the recorded win rate (of 200 episodes) lies in the 99.9% interval of the fresh count."""
    names = zoo.shipped()
    cfg = TournamentConfig(
        runs=tuple(f"zoo:{n}" for n in names), episodes=20, references=("random",),
        seed=7, out=str(tmp_path),
    )  # fmt: skip
    rows = {(r["first"], r["second"]): r for r in tournament(cfg)}
    for name in names:
        meta = zoo.read_meta(f"zoo:{name}")
        recorded = meta["final"]["eval"]["random"]["win_rate"][meta["seed_index"]]
        low, high = wilson_interval(rows[(name, "random")]["wins"], 20, z=3.29)
        assert low <= recorded <= high, (name, recorded, rows[(name, "random")]["wins"])
