"""Every bad input of docs/reliability.md: what the user types, the one line they see, the exit
status; and the same text from Python. Nothing here compiles: bad input is refused first."""

import json
import os
import pathlib
import shutil

import jax.numpy as jnp
import pytest

import jaxswarm
from jaxswarm.cli import main
from jaxswarm.env import EnvParams, PursuitEvasion, validate_params
from jaxswarm.runs import rundir, runner
from jaxswarm.runs.rundir import RunDir
from jaxswarm.training.config import (
    CollectConfig,
    EnvConfig,
    TrainConfig,
    config_from_dict,
    override,
)
from tests.helpers import make_run, tiny_config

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
        E + "--num-processes: 'two' is not an integer",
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
        E + "--select.score: 'best' is not one of ['min_win_rate', 'mean_win_rate']",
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
    (
        "train --algo coma --coma.epsilon-end 1.0",
        E + "coma.epsilon_end must be in [0, 1), got 1.0",
        2,
    ),
    (
        "train --algo qmix --qmix.epsilon-start 0.01",
        E + "qmix.epsilon_start must be in [epsilon_end, 1], got 0.01",
        2,
    ),
    ("train --algo mfq --mfq.temperature 0", E + "mfq.temperature must be > 0, got 0.0", 2),
    (
        "train --seed 1.5",
        E + "--seed: '1.5' is not an integer",
        2,
    ),
    (
        "train --replay.batchsize 64",
        E + "unrecognized option --replay.batchsize; did you mean --replay.batch-size?",
        2,
    ),
    (
        "train --env.team-size",
        E + "--env.team-size needs a value (INT)",
        2,
    ),
    (
        "train --preset best",
        E + "--preset: 'best' is not one of ['default', 'paper']",
        2,
    ),
    ("train --preset", E + "--preset needs a value ({default,paper})", 2),
    (
        "train --mappo.num-epochs 4",
        E + "--mappo.num-epochs is an option of --algo mappo; this run trains smfmarl",
        2,
    ),
    (
        "train --env.arena big",
        E + "--env.arena: 'big' is not one of ['fixed', 'density_scaled']",
        2,
    ),
    ("train --seed 4e-1", E + "--seed: '4e-1' is not an integer", 2),
    ("train --resume=yes", E + "--resume takes no value (--resume or its --no- form)", 2),
    (
        "train --config missing.json",
        E + "--config missing.json: no such file (a run's config.json)",
        2,
    ),
    (
        "train --config RUN --preset paper",
        E + "--config and --preset exclude each other: each gives the whole config",
        2,
    ),
    ("export RUN stray", "jaxswarm export: error: unrecognized argument 'stray'", 2),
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
        "train --overwrite --out NOTRUN",
        E + "--overwrite: NOTRUN holds final.json, checkpoints/ but no jaxswarm run (run.json "
        "and config.json): nothing deleted; choose another --out",
        2,
    ),
    ("train --resume --out BROKEN", E + "BROKEN/config.json is empty", 2),
    (
        "train --resume --out WRONG",
        E + "WRONG/config.json: env.team_size must be an integer, got '5'",
        2,
    ),
    ("train --out RUN/config.json/run", E + "RUN/config.json/run: Not a directory", 1),
    (
        "train --seed -1",
        E + "seed must be in [0, 2147453647 - num_seeds = 2147453646], got -1",
        2,
    ),
    (
        "train --seed 4294967296",
        E + "seed must be in [-2147483648, 2147483647] (int32), got 4294967296",
        2,
    ),
    (
        "train --total-env-steps 2147483000",
        E + "total_env_steps must be <= 2147483647 - chunk_env_steps once rounded up to whole "
        "chunks (the env-step counter is an int32), got 2147483000",
        2,
    ),
    ("train --env.reward-scale nan", E + "env.reward_scale must be finite, got nan", 2),
    ("train --algo mfac --mfac.actor-lr inf", E + "mfac.actor_lr must be finite, got inf", 2),
    ("train --smfmarl.grad-clip -inf", E + "smfmarl.grad_clip must be finite, got -inf", 2),
    (
        "render --red kamikaze",
        "jaxswarm render: error: --red 'kamikaze' is not a policy: choose from ['evade', "
        "'pursuit', 'random'], a run directory, zoo:NAME or a .npz policy file",
        2,
    ),
    ("render --n-red -1", "jaxswarm render: error: --n-red must be >= 0, got -1", 2),
    (
        "render --red zoo:smfmarl-seed2 --n-red 5",
        "jaxswarm render: error: --n-red 5: zoo:smfmarl-seed2 was trained with env.team_size 15",
        2,
    ),
    ("render --blue missing.npz", "jaxswarm render: error: no policy file missing.npz", 2),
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
    ("tournament RUN", "jaxswarm tournament: error: no checkpoint in RUN/checkpoints", 2),
    (
        "tournament RUN --out RUN/config.json",
        "jaxswarm tournament: error: --out RUN/config.json is a file: the tournament writes a "
        "directory",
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
    """RUN holds a run's run.json and config.json (of the default config), EMPTY nothing,
    NOTRUN a checkpoints/ folder and a final.json of no jaxswarm run, BROKEN an empty
    config.json, WRONG a config.json with a value of the wrong type."""
    names = ("RUN", "EMPTY", "NOTRUN", "BROKEN", "WRONG")
    found = {name: tmp_path / name.lower() for name in names}
    for path in found.values():
        path.mkdir()
    runner.open_run_dir(RunDir(str(found["RUN"])), TrainConfig(out=str(found["RUN"])))
    (found["NOTRUN"] / "checkpoints").mkdir()
    (found["NOTRUN"] / "checkpoints" / "model.pt").write_text("theirs")
    (found["NOTRUN"] / "final.json").write_text("{}")
    (found["BROKEN"] / "config.json").write_text("")
    (found["WRONG"] / "config.json").write_text('{"env": {"team_size": "5"}}')
    return {name: str(path) for name, path in found.items()}


def with_dirs(text, dirs):
    for name in sorted(dirs, key=len, reverse=True):  # NOTRUN before RUN
        text = text.replace(name, dirs[name])
    return text


@pytest.mark.parametrize("command, line, code", CLI, ids=[c for c, _, _ in CLI])
def test_the_cli_answers_bad_input_with_one_line(command, line, code, dirs, capsys):
    assert main(with_dirs(command, dirs).split()) == code
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [with_dirs(line, dirs)]
    assert not (pathlib.Path(dirs["EMPTY"]) / "config.json").exists()
    notrun = pathlib.Path(dirs["NOTRUN"])  # --overwrite kept what is not a run's
    assert (notrun / "checkpoints" / "model.pt").read_text() == "theirs"
    assert (notrun / "final.json").exists() and not (notrun / "config.json").exists()


def test_a_run_directory_is_replaced_only_with_overwrite(dirs):
    run = pathlib.Path(dirs["RUN"])
    (run / "metrics.jsonl").write_text('{"chunk": 1}\n')
    (run / "notes.txt").write_text("mine")
    runner.open_run_dir(RunDir(str(run)), TrainConfig(out=str(run), algo="mfac"), overwrite=True)
    assert sorted(p.name for p in run.iterdir()) == ["config.json", "notes.txt", "run.json"]
    assert json.loads((run / "config.json").read_text())["algo"] == "mfac"


def foreign_checkpoint(run: pathlib.Path) -> None:
    """A run directory of the tiny config whose checkpoint holds another config's policy."""
    config = tiny_config(out=str(run))
    runner.open_run_dir(RunDir(str(run)), config)
    ckpt = RunDir(str(run)).checkpointer(config=config)
    ckpt.save(1, {"w": jnp.zeros(3)}, {"actor": {"kernel": jnp.zeros((5, 2))}})
    ckpt.wait()
    ckpt.close()


def policy_data(run: pathlib.Path) -> list[pathlib.Path]:
    """The files of checkpoint 1's policy arrays."""
    found = (run / "checkpoints" / "1" / "policy").rglob("*")
    return [path for path in found if path.is_file() and path.parent.name == "d"]


def truncated_checkpoint(run: pathlib.Path) -> None:
    foreign_checkpoint(run)
    for path in policy_data(run):
        path.write_bytes(path.read_bytes()[:10])


def flipped_byte(run: pathlib.Path) -> str:
    """An exported run whose checkpoint has one byte of its policy data changed."""
    run = pathlib.Path(make_run(run, "mfac"))
    path = max(policy_data(run), key=lambda p: p.stat().st_size)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    return str(run)


def copied_checkpoints(run: pathlib.Path) -> str:
    """A run of seed 0 whose checkpoints/ was copied from a run of seed 1, same config."""
    other = pathlib.Path(make_run(run.parent / "seed1", "mfac", seed=1))
    run = pathlib.Path(make_run(run, "mfac"))
    shutil.rmtree(run / "checkpoints")
    shutil.copytree(other / "checkpoints", run / "checkpoints")
    return str(run)


def no_checkpoint(run: pathlib.Path) -> str:
    runner.open_run_dir(RunDir(str(run)), tiny_config(out=str(run)))
    return str(run)


def config_file(run: pathlib.Path, text: str) -> RunDir:
    (run / "config.json").write_text(text)
    return RunDir(str(run))


def metrics_file(run: pathlib.Path, text: str) -> RunDir:
    (run / "metrics.jsonl").write_text(text)
    return RunDir(str(run))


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
        "checkpoint 1 in RUN/checkpoints is damaged: policy/",
    ),
    (
        'jaxswarm.load_policy("RUN")  # a byte of its checkpoint\'s data changed',
        lambda run: jaxswarm.load_policy(flipped_byte(run)),
        ValueError,
        "checkpoint 1 in RUN/checkpoints is damaged: policy/",
    ),
    (
        'jaxswarm.load_policy("RUN")  # its checkpoints/ copied from a run of seed 1',
        lambda run: jaxswarm.load_policy(copied_checkpoints(run)),
        ValueError,
        "checkpoint 1 in RUN/checkpoints belongs to another run: seed 1 there, 0 here; "
        "config_sha256 ",
    ),
    (
        'jaxswarm.load_policy("RUN")  # a run without a checkpoint yet',
        lambda run: jaxswarm.load_policy(no_checkpoint(run)),
        FileNotFoundError,
        "no checkpoint in RUN/checkpoints",
    ),
    (
        'RunDir("RUN").read_config()  # config.json is empty',
        lambda run: config_file(run, "").read_config(),
        ValueError,
        "RUN/config.json is empty",
    ),
    (
        'RunDir("RUN").read_config()  # config.json is cut short',
        lambda run: config_file(run, '{"algo": "mf').read_config(),
        ValueError,
        "RUN/config.json is not valid JSON (Unterminated string starting at: line 1)",
    ),
    (
        'RunDir("RUN").read_config()  # config.json holds a list',
        lambda run: config_file(run, "[1, 2]").read_config(),
        ValueError,
        "RUN/config.json holds no config (a JSON object)",
    ),
    (
        'RunDir("RUN").read_config()  # config.json: {"select": {"candidates": true}}',
        lambda run: config_file(run, '{"select": {"candidates": true}}').read_config(),
        ValueError,
        "RUN/config.json: select.candidates must be an integer, got True",
    ),
    (
        'RunDir("RUN").read_metrics()  # a broken line before the last',
        lambda run: metrics_file(run, '{"chunk": 1\n{"chunk": 2}\n').read_metrics(),
        ValueError,
        "RUN/metrics.jsonl: line 1 is not valid JSON",
    ),
    (
        'config_from_dict({"smfmarl": {"actor_hidden": [64, "64"]}})',
        lambda run: config_from_dict({"smfmarl": {"actor_hidden": [64, "64"]}}),
        ValueError,
        "smfmarl.actor_hidden entry 1 must be an integer, got (64, '64')",
    ),
    (
        'EnvConfig(advantage_weight=float("nan"))',
        lambda run: EnvConfig(advantage_weight=float("nan")),
        ValueError,
        "env.advantage_weight must be finite, got nan",
    ),
    (
        "TrainConfig(seed=-1)",
        lambda run: TrainConfig(seed=-1),
        ValueError,
        "seed must be in [0, 2147453647 - num_seeds = 2147453646], got -1",
    ),
    (
        'validate_params(EnvParams(dt=float("inf")))',
        lambda run: validate_params(EnvParams(dt=float("inf"))),
        ValueError,
        "EnvParams.dt must be finite, got inf",
    ),
    (
        'validate_params(EnvParams(gravity=float("nan")))',
        lambda run: validate_params(EnvParams(gravity=float("nan"))),
        ValueError,
        "EnvParams.gravity must be finite, got nan",
    ),
    (
        'validate_params(EnvParams(spawn_spacing=float("inf")))',
        lambda run: validate_params(EnvParams(spawn_spacing=float("inf"))),
        ValueError,
        "EnvParams.spawn_spacing must be finite, got inf",
    ),
    (
        'PettingZooParallelEnv(params=EnvParams(dt=float("nan")))',
        lambda run: pettingzoo_env(params=EnvParams(dt=float("nan"))),
        ValueError,
        "EnvParams.dt must be finite, got nan",
    ),
    (
        'round_robin(env, params, {"random": (random_policy, None)}, key, 2)',
        lambda run: one_entrant_round_robin(),
        ValueError,
        "match: no pairing to play: give at least two policies",
    ),
    (
        "jaxswarm.run(config, overwrite=True)  # out holds a checkpoints/ of no run",
        lambda run: jaxswarm.run(not_a_run(run), progress=False, overwrite=True),
        FileExistsError,
        "--overwrite: RUN holds checkpoints/ but no jaxswarm run (run.json and config.json): "
        "nothing deleted; choose another --out",
    ),
]


def one_entrant_round_robin():
    import jax

    from jaxswarm.evaluation.evaluate import round_robin
    from jaxswarm.evaluation.policies import random_policy

    env = PursuitEvasion(2, 2, 2, 1)
    entrants = {"random": (random_policy, None)}
    return round_robin(env, env.default_params, entrants, jax.random.key(0), 2)


def pettingzoo_env(**kwargs):
    from jaxswarm.interop.pettingzoo_env import PettingZooParallelEnv

    return PettingZooParallelEnv(**kwargs)


def not_a_run(run: pathlib.Path):
    (run / "checkpoints").mkdir()
    return tiny_config(out=str(run))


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
    assert len(cli) + len(python) >= 60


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


# faults of the run directory itself: (the case as docs/reliability.md lists it, the line on
# stderr, the exit status); RUN is the run directory, PID and HOST the other process's
DIRECTORY_FAULTS = [
    (
        "`jaxswarm train --resume --out RUN` while another process runs RUN",
        "jaxswarm train: error: RUN is in use by another jaxswarm process (pid PID on HOST): "
        "wait for it to end, or choose another --out",
        1,
    ),
    (
        "`jaxswarm train --overwrite --out RUN` while another process runs RUN",
        "jaxswarm train: error: RUN is in use by another jaxswarm process (pid PID on HOST): "
        "wait for it to end, or choose another --out",
        1,
    ),
    (
        "a run of RUN after the process that held it was killed",
        "jaxswarm: RUN/run.lock was left by pid PID on HOST, which no longer runs; taken over",
        0,
    ),
    (
        "`jaxswarm train --out RUN` where RUN cannot be written (its lock file is refused)",
        "jaxswarm train: error: RUN/run.lock: Permission denied",
        1,
    ),
]
DIRECTORY_FAULT = {case: (line, code) for case, line, code in DIRECTORY_FAULTS}
HOLD = """
import sys, time
from jaxswarm.runs.rundir import RunDir
with RunDir(sys.argv[1]).lock():
    print("held", flush=True)
    time.sleep(120)
"""


def test_one_process_at_a_time_writes_a_run_directory(dirs, capsys):
    import socket
    import subprocess
    import sys

    run = dirs["RUN"]
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, run],
        stdout=subprocess.PIPE,
        text=True,
        cwd=pathlib.Path(__file__).resolve().parents[1],
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        named = lambda line: (
            line.replace("RUN", run)
            .replace("PID", str(holder.pid))
            .replace("HOST", socket.gethostname())
        )
        for args, case in (
            (["--resume"], "`jaxswarm train --resume --out RUN` while another process runs RUN"),
            (
                ["--overwrite"],
                "`jaxswarm train --overwrite --out RUN` while another process runs RUN",
            ),
        ):
            code = main(["train", *args, "--out", run])
            line, status = DIRECTORY_FAULT[case]
            assert (capsys.readouterr().err.splitlines(), code) == ([named(line)], status)
        assert (pathlib.Path(run) / "config.json").exists()  # --overwrite deleted nothing
    finally:
        holder.kill()  # as kill -9: its lock file stays, naming it
        holder.wait()
    with RunDir(run).lock():
        pass
    line, _ = DIRECTORY_FAULT["a run of RUN after the process that held it was killed"]
    assert capsys.readouterr().err.splitlines() == [named(line)]
    assert not (pathlib.Path(run) / "run.lock").exists()  # a lock released is removed


def test_a_directory_that_cannot_be_written_is_one_line(dirs, capsys, monkeypatch):
    """As a read-only directory answers a process that is not root (the tests may run as root,
    which any directory lets write)."""
    import errno

    run = dirs["EMPTY"]

    def refused(path, *args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", path)

    monkeypatch.setattr(rundir.os, "open", refused)
    code = main(["train", "--out", run])
    monkeypatch.undo()
    case = "`jaxswarm train --out RUN` where RUN cannot be written (its lock file is refused)"
    line, status = DIRECTORY_FAULT[case]
    assert (capsys.readouterr().err.splitlines(), code) == ([line.replace("RUN", run)], status)
    assert os.listdir(run) == []


def test_docs_reliability_lists_every_directory_fault():
    doc = DOC.read_text()
    missing = [f"| {c} | `{line}` | {code} |" for c, line, code in DIRECTORY_FAULTS]
    missing = [row for row in missing if row not in doc]
    assert not missing, "\n".join(missing)
