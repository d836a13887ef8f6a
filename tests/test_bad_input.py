"""Every bad input of docs/reliability.md: what the user types, the one line they see, the exit
status; and the same text from Python. Nothing here compiles: bad input is refused first."""

import json
import pathlib

import jax.numpy as jnp
import pytest

import jaxswarm
from jaxswarm.cli import main
from jaxswarm.env import EnvParams, PursuitEvasion, validate_params
from jaxswarm.runs import runner
from jaxswarm.runs.rundir import RunDir
from jaxswarm.training.config import CollectConfig, TrainConfig, config_from_dict, override
from tests.helpers import tiny_config

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "reliability.md"
E = "jaxswarm train: error: "

# (the command after `jaxswarm`, the line on stderr, the exit status); RUN is a directory that
# holds a run of the default config, EMPTY one that holds nothing
CLI = [
    (
        "train --collect.num-envs 3",
        E + "collect.num_envs must be even and >= 2, got 3",
        2,
    ),
    (
        "train --algo dqn",
        E + "algo must be one of ['coma', 'ippo', 'maddpg', 'mappo', 'mfac', 'mfq', 'qmix', "
        "'smfmarl', 'sqddpg'], got 'dqn'",
        2,
    ),
    ("train --total-env-steps 0", E + "total_env_steps must be >= 1, got 0", 2),
    ("train --num-seeds 0", E + "num_seeds must be >= 1, got 0", 2),
    ("train --devices -1", E + "devices must be >= 0 (0: every device), got -1", 2),
    ("train --devices 64", E + "devices: 64 asked for, 1 cpu device(s) here", 2),
    (
        "train --coordinator localhost:1234 --process-id 1",
        E + "distributed: give both the process count and this process's id",
        2,
    ),
    (
        "train --coordinator localhost:1234 --num-processes 2 --process-id 2",
        E + "distributed: process id 2 not in [0, num_processes = 2)",
        2,
    ),
    (
        "train --num-processes two",
        E + "argument --num-processes: invalid int value: 'two'",
        2,
    ),
    ("train --env.team-size 0", E + "env.team_size must be >= 1, got 0", 2),
    ("train --env.n-obs 20", E + "env.n_obs must be in [1, team_size = 15], got 20", 2),
    (
        "train --env.n-obs-allies 15",
        E + "env.n_obs_allies must be in [0, team_size - 1 = 14], got 15",
        2,
    ),
    ("train --env.reward-scale 0", E + "env.reward_scale must be > 0, got 0.0", 2),
    ("train --replay.batch-size 7", E + "replay.batch_size must be even, >= 2, got 7", 2),
    (
        "train --replay.buffer-size 32",
        E + "replay.batch_size must be <= buffer_size, got 64",
        2,
    ),
    (
        "train --replay.buffer-size 100",
        E + "replay.buffer_size must hold one collection phase, 2 * collect.num_envs * "
        "collect.rollout_len = 1024 team transitions, got 100",
        2,
    ),
    (
        "train --selfplay.pool 3",
        E + "selfplay.pool must divide collect.num_envs / 2 = 32, got 3",
        2,
    ),
    (
        "train --selfplay.exploring-starts 1.5",
        E + "selfplay.exploring_starts must be in [0, 1], got 1.5",
        2,
    ),
    (
        "train --select.final-eval-episodes 3",
        E + "select.final_eval_episodes must be even and >= 2, got 3",
        2,
    ),
    (
        "train --select.score best",
        E + "invalid choice 'best' for argument '--select.score'. Expected one of "
        "('min_win_rate', 'mean_win_rate').",
        2,
    ),
    ("train --smfmarl.gamma 1.0", E + "smfmarl.gamma must be in [0, 1), got 1.0", 2),
    (
        "train --smfmarl.num-coalitions -1",
        E + "smfmarl.num_coalitions must be >= 0, got -1",
        2,
    ),
    (
        "train --smfmarl.actor-hidden 0",
        E + "smfmarl.actor_hidden must be positive widths, got (0,)",
        2,
    ),
    (
        "train --algo mappo --mappo.num-minibatches 10000",
        E + "mappo.num_minibatches must be <= the env steps of one collection phase, "
        "collect.num_envs * rollout_len = 6400, got 10000",
        2,
    ),
    ("train --coma.epsilon-end 1.0", E + "coma.epsilon_end must be in [0, 1), got 1.0", 2),
    (
        "train --qmix.epsilon-start 0.01",
        E + "qmix.epsilon_start must be in [epsilon_end, 1], got 0.01",
        2,
    ),
    ("train --mfq.temperature 0", E + "mfq.temperature must be > 0, got 0.0", 2),
    (
        "train --seed 1.5",
        E + "--seed: invalid literal for int() with base 10: '1.5'",
        2,
    ),
    (
        "train --replay.batchsize 64",
        E + "Unrecognized options: --replay.batchsize, 64; did you mean --replay.batch-size?",
        2,
    ),
    (
        "train --env.team-size",
        E + "Missing value for argument '--env.team-size'. Expected 1 values.",
        2,
    ),
    (
        "train --preset best",
        E + "--preset 'best' is not a preset; choose from ['default', 'paper']",
        2,
    ),
    ("train --preset", E + "--preset needs a name: one of ['default', 'paper']", 2),
    (
        "train --resume --overwrite",
        E + "overwrite and resume exclude each other: one replaces the run, one continues it",
        2,
    ),
    (
        "train --resume --out EMPTY",
        E + "--resume: no run in EMPTY (config.json missing)",
        2,
    ),
    (
        "train --out RUN",
        E + "RUN already holds a run: pass --resume to continue it, --overwrite to replace it, "
        "or another --out",
        2,
    ),
    (
        "train --resume --out RUN --env.team-size 5 --algo mfac",
        E + "--resume: config differs from the run in RUN: algo: run 'smfmarl', given 'mfac'; "
        "env.team_size: run 15, given 5",
        2,
    ),
    (
        "render --red kamikaze",
        "jaxswarm render: error: --red 'kamikaze' is not a policy; choose from ['evade', "
        "'pursuit', 'random']",
        2,
    ),
    ("render --n-red 0", "jaxswarm render: error: --n-red must be >= 1, got 0", 2),
    (
        "tournament",
        "jaxswarm tournament: error: give at least one run directory",
        2,
    ),
    (
        "tournament EMPTY",
        "jaxswarm tournament: error: EMPTY is not a training run (no config.json)",
        2,
    ),
    (
        "tournament RUN --episodes 5",
        "jaxswarm tournament: error: --episodes must be even and >= 2, got 5",
        2,
    ),
    (
        "tournament EMPTY/run.npz",
        "jaxswarm tournament: error: no policy file EMPTY/run.npz",
        2,
    ),
    (
        "export EMPTY",
        "jaxswarm export: error: EMPTY is not a training run (no config.json)",
        2,
    ),
    (
        "export RUN --out RUN.zip",
        "jaxswarm export: error: a policy file ends in .npz, got RUN.zip",
        2,
    ),
    (
        "fly",
        "jaxswarm: error: unknown command 'fly'; choose from ['export', 'render', 'tournament', "
        "'train']",
        2,
    ),
]


@pytest.fixture
def dirs(tmp_path):
    """RUN holds a run's config.json (of the default config), EMPTY nothing."""
    run, empty = tmp_path / "run", tmp_path / "empty"
    run.mkdir()
    empty.mkdir()
    runner.open_run_dir(RunDir(str(run)), TrainConfig(out=str(run)))
    return {"RUN": str(run), "EMPTY": str(empty)}


def with_dirs(text, dirs):
    for name, path in dirs.items():
        text = text.replace(name, path)
    return text


@pytest.mark.parametrize("command, line, code", CLI, ids=[c for c, _, _ in CLI])
def test_the_cli_answers_bad_input_with_one_line(command, line, code, dirs, capsys):
    assert main(with_dirs(command, dirs).split()) == code
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [with_dirs(line, dirs)]
    assert not (pathlib.Path(dirs["EMPTY"]) / "config.json").exists()


def test_a_run_directory_is_replaced_only_with_overwrite(dirs):
    run = pathlib.Path(dirs["RUN"])
    (run / "metrics.jsonl").write_text('{"chunk": 1}\n')
    (run / "notes.txt").write_text("mine")
    runner.open_run_dir(RunDir(str(run)), TrainConfig(out=str(run), algo="mfac"), overwrite=True)
    assert sorted(p.name for p in run.iterdir()) == ["config.json", "notes.txt"]
    assert json.loads((run / "config.json").read_text())["algo"] == "mfac"


def foreign_checkpoint(run: pathlib.Path) -> None:
    """A run directory of the tiny config whose checkpoint holds another config's policy."""
    runner.open_run_dir(RunDir(str(run)), tiny_config(out=str(run)))
    ckpt = RunDir(str(run)).checkpointer()
    ckpt.save(1, {"w": jnp.zeros(3)}, {"actor": {"kernel": jnp.zeros((5, 2))}})
    ckpt.wait()
    ckpt.close()


def truncated_checkpoint(run: pathlib.Path) -> None:
    foreign_checkpoint(run)
    for path in (run / "checkpoints" / "1" / "policy").rglob("*"):
        if path.is_file() and path.parent.name == "d":  # the array data
            path.write_bytes(path.read_bytes()[:10])


# (the call, as the docs show it, a function making it in a directory RUN, the exception, the
# start of its message)
PYTHON = [
    (
        "TrainConfig(collect=CollectConfig(num_envs=3))",
        lambda run: TrainConfig(collect=CollectConfig(num_envs=3)),
        ValueError,
        "collect.num_envs must be even and >= 2, got 3",
    ),
    (
        'override(TrainConfig(), {"replay.batch": 64})',
        lambda run: override(TrainConfig(), {"replay.batch": 64}),
        ValueError,
        "unknown config field 'replay.batch'",
    ),
    (
        'config_from_dict({"seeds": 3})',
        lambda run: config_from_dict({"seeds": 3}),
        ValueError,
        "unknown config fields ['seeds']",
    ),
    (
        "validate_params(EnvParams(catch_range=500.0))",
        lambda run: validate_params(EnvParams(catch_range=500.0)),
        ValueError,
        "EnvParams violates catch_range < radar_range: got catch_range 500.0, radar_range 400.0",
    ),
    (
        "validate_params(EnvParams(dt=0.0))",
        lambda run: validate_params(EnvParams(dt=0.0)),
        ValueError,
        "EnvParams.dt must be > 0, got 0.0",
    ),
    (
        "PursuitEvasion(n_red=0)",
        lambda run: PursuitEvasion(n_red=0),
        ValueError,
        "PursuitEvasion: n_red must be an int >= 1, got 0",
    ),
    (
        'jaxswarm.load_policy("EMPTY")',
        lambda run: jaxswarm.load_policy(str(run.parent / "empty")),
        FileNotFoundError,
        "EMPTY is not a training run (no config.json)",
    ),
    (
        'jaxswarm.load_policy("RUN", seed_index=1)  # a run of one seed',
        lambda run: (foreign_checkpoint(run), jaxswarm.load_policy(str(run), seed_index=1)),
        ValueError,
        "seed_index must be in [0, 1), got 1",
    ),
    (
        'jaxswarm.load_policy("RUN")  # its checkpoint is of another team size',
        lambda run: (foreign_checkpoint(run), jaxswarm.load_policy(str(run))),
        ValueError,
        "checkpoint 1 in RUN/checkpoints does not match this config: policy.actor.kernel is "
        "float32[5, 2] there, absent here (and 4 more arrays differ)",
    ),
    (
        'jaxswarm.load_policy("RUN")  # its checkpoint\'s files are truncated',
        lambda run: (truncated_checkpoint(run), jaxswarm.load_policy(str(run))),
        ValueError,
        "checkpoint 1 in RUN/checkpoints is unreadable: ",
    ),
]


@pytest.mark.parametrize("call, make, error, message", PYTHON, ids=[p[0] for p in PYTHON])
def test_python_raises_one_clear_error(call, make, error, message, dirs, tmp_path):
    run = tmp_path / "python"
    run.mkdir()
    with pytest.raises(error) as raised:
        make(run)
    text = str(raised.value).replace(str(run), "RUN").replace(dirs["EMPTY"], "EMPTY")
    assert text.startswith(message) and "\n" not in text, text


def test_the_cli_and_python_give_the_same_text(capsys):
    assert main(["train", "--collect.num-envs", "3"]) == 2
    with pytest.raises(ValueError) as raised:
        TrainConfig(collect=CollectConfig(num_envs=3))
    assert capsys.readouterr().err == f"{E}{raised.value}\n"


def rows():
    cli = [f"| `jaxswarm {c}` | `{line}` | {code} |" for c, line, code in CLI]
    python = [f"| `{call}` | {error.__name__}: `{m}` |" for call, _, error, m in PYTHON]
    return cli, python


def test_docs_reliability_lists_every_case():
    doc = DOC.read_text()
    cli, python = rows()
    missing = [row for row in cli + python if row not in doc]
    assert not missing, "\n".join(missing)
    assert len(cli) + len(python) >= 25


BAD = {"pickle", "cloudpickle", "dill", "shelve", "marshal", "eval", "exec", "allow_pickle"}


def test_no_module_reads_with_pickle_or_eval():
    """Checkpoints are orbax arrays, policy files NumPy arrays and configs JSON: no code path
    unpickles or evaluates."""
    import ast

    package = pathlib.Path(jaxswarm.__file__).parent
    found = []
    for path in sorted(package.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                names = [node.func.id]
            elif isinstance(node, ast.keyword) and node.arg == "allow_pickle":
                names = ["allow_pickle"]
            found += [f"{path.name}:{node.lineno}: {n}" for n in names if n.split(".")[0] in BAD]
    assert not found, found
