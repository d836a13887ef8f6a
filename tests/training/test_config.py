"""The run's configuration: sections, validation, JSON round trip, dotted overrides, CLI."""

import dataclasses
import typing

import pytest

from jaxswarm.training.config import (
    ALGORITHMS,
    TrainConfig,
    config_from_dict,
    config_to_dict,
    override,
)
from tests.tiny import TINY


def test_round_trip_through_json_dicts():
    import json

    assert config_from_dict(json.loads(json.dumps(config_to_dict(TINY)))) == TINY
    assert config_from_dict({}) == TrainConfig()  # missing fields take their defaults


def test_override_by_dotted_name():
    config = override(TINY, {"replay.batch_size": 16, "smfmarl.head_width": 5, "seed": 3})
    assert (config.replay.batch_size, config.smfmarl.head_width, config.seed) == (16, 5, 3)
    assert (
        dataclasses.replace(config, seed=TINY.seed, replay=TINY.replay, smfmarl=TINY.smfmarl)
        == TINY
    )
    for bad in ("replay.batch", "nothing", "seed.value"):
        with pytest.raises(ValueError, match="unknown config field"):
            override(TINY, {bad: 1})


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"collect.num_envs": 3}, "collect.num_envs must be even"),
        ({"algo": "dqn"}, "algo must be one of"),
        ({"env.advantage_range": -1.0}, "env.advantage_range"),
        ({"selfplay.exploring_starts": 1.5}, "selfplay.exploring_starts"),
        ({"selfplay.pool": 4}, "selfplay.pool must divide"),
        ({"select.candidates": -1}, "select.candidates"),
        ({"select.final_eval_episodes": 3}, "select.final_eval_episodes must be even"),
        ({"select.score": "max"}, "select.score must be one of"),
        ({"replay.buffer_size": 16}, "replay.buffer_size must hold"),
        ({"smfmarl.gamma": 1.0}, "smfmarl.gamma"),
        ({"algo": "mappo", "mappo.num_minibatches": 6401}, "mappo.num_minibatches must be <="),
        ({"coma.epsilon_end": 1.0}, "coma.epsilon_end must be in"),
        ({"mappo.clip_eps": 0.0}, "mappo.clip_eps must be > 0"),
        ({"coma.reward": "own"}, r"coma.reward must be one of \['team', 'agent'\], got 'own'"),
        ({"mfac.actor_lr": float("nan")}, "mfac.actor_lr must be finite, got nan"),
        ({"env.advantage_weight": float("inf")}, "env.advantage_weight must be finite, got inf"),
        ({"env.team_size": "5"}, "env.team_size must be an integer, got '5'"),
        ({"seed": -1}, r"seed must be in \[0, 2147453647 - num_seeds = 2147453646\], got -1"),
        ({"seed": 2**32}, "seed must be an integer|seed must be in"),
        ({"total_env_steps": 2**31 - 2}, "total_env_steps must be <= 2147483647"),
        ({"learning_rate": 1.0}, "unknown config field"),
    ],
)
def test_bad_values_name_the_field(changes, message):
    with pytest.raises(ValueError, match=message):
        override(TINY, changes)


def test_every_algorithm_section_is_registered_and_builds():
    assert sorted(ALGORITHMS) == [
        "coma", "ippo", "maddpg", "mappo", "mfac", "mfq", "qmix", "smfmarl", "sqddpg"
    ]  # fmt: skip
    for name, cls in ALGORITHMS.items():
        assert isinstance(getattr(TrainConfig(), name), cls)
        algo = getattr(TINY, name).build(obs_dim=20, state_dim=28, team_size=2)
        assert callable(algo.update) and callable(algo.policy)


def parse_train_args(args):
    from jaxswarm.cli import parse_train_command

    return parse_train_command(args)[0]


def test_the_cli_parses_sections_and_presets():
    from jaxswarm.training.presets import PRESETS, paper
    from tests.tiny import TINY_ARGS

    assert parse_train_args([]) == TrainConfig()
    assert parse_train_args(TINY_ARGS) == TINY
    assert parse_train_args(["--preset", "paper"]) == paper() != TrainConfig()
    cfg = parse_train_args(
        ["--replay.batch-size", "32", "--preset=paper", "--smfmarl.num-coalitions", "3"]
    )
    assert (cfg.replay.batch_size, cfg.smfmarl.num_coalitions, cfg.smfmarl.critic_view) == (
        32,
        3,
        "team",
    )
    assert parse_train_args(["--algo", "mfac", "--mfac.gamma", "0.9"]).mfac.gamma == 0.9
    for steps in ("4e6", "4_000_000", "4000000", "4.0E+6"):  # integers as researchers write them
        assert parse_train_args(["--total-env-steps", steps]).total_env_steps == 4_014_080
    cfg = parse_train_args(["--smfmarl.actor-hidden", "32", "16", "--replay.no-prioritised"])
    assert cfg.smfmarl.actor_hidden == (32, 16) and not cfg.replay.prioritised
    assert parse_train_args(["--env.team_size=5", "--env.n-obs=2"]).env.team_size == 5
    from jaxswarm.cli import TrainSession
    from jaxswarm.env import EnvParams
    from jaxswarm.training.train import make_train

    scaled = parse_train_args(["--env.team-size", "60", "--env.arena", "density_scaled"])
    trainer = make_train(scaled)  # 60 a side at 15v15's density: an arena twice as wide
    assert trainer.params.arena_half_size == pytest.approx(2 * EnvParams().arena_half_size)
    assert trainer.env.arena == "density_scaled"

    assert set(typing.get_args(typing.get_type_hints(TrainSession)["preset"])) == set(PRESETS)


def test_train_help_shows_the_chosen_algorithms_options_only_in_under_120_lines(capsys):
    from jaxswarm.cli import main
    from jaxswarm.training.config import ALGORITHMS

    for algo in ALGORITHMS:
        assert main(["train", "--algo", algo, "--help"]) == 0
        lines = capsys.readouterr().out.splitlines()
        assert len(lines) < 120, (algo, len(lines))
        text = "\n".join(lines)
        assert f"--{algo}." in text and "--algo {smfmarl,mfac," in text
        for other in ALGORITHMS:
            assert other == algo or f"--{other}." not in text, (algo, other)
        for flag in ("--preset", "--config", "--overwrite", "--track", "--coordinator"):
            assert flag in text
    assert main(["train", "--algo", "qmix", "-H"]) == 0
    verbose = capsys.readouterr().out
    assert "mixing" in verbose and len(verbose.splitlines()) > 120  # with the descriptions


def test_jaxswarm_help_lists_the_commands_and_version_prints_it(capsys):
    import jaxswarm
    from jaxswarm.cli import COMMANDS, main

    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert all(f"  {name} " in out for name in COMMANDS)
    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"jaxswarm {jaxswarm.__version__}\n"


def test_the_step_counts_are_rounded_as_the_run_makes_them_so_no_two_values_give_one_run():
    given, made = TrainConfig(total_env_steps=4_000_000), TrainConfig(total_env_steps=4_014_080)
    assert given == made and given.total_env_steps == 4_014_080 == given.num_chunks * 50_176
    assert TrainConfig(chunk_env_steps=50_000).chunk_env_steps == 50_176  # 98 phases of 512
    assert config_to_dict(given)["total_env_steps"] == 4_014_080  # what config.json holds
    assert TrainConfig(total_env_steps=4_014_081).total_env_steps == 4_064_256  # one more chunk
