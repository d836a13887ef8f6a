"""Command line: `jaxswarm train`, `jaxswarm tournament`, `jaxswarm render` and `jaxswarm export`.

Each command's options are the fields of a frozen config dataclass, so the defaults live in
one place: tyro writes the help from the dataclass and its fields' docstrings (`--help`, one
line an option; `-H`, with the descriptions), and `jaxswarm.flags` reads the arguments
against the same fields. Bad input ends with one line on stderr and exit status 2; a run
that diverges (a NaN or infinite loss or parameter) ends with one line and exit status 1.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
import typing
from typing import Annotated, Literal

import tyro

from jaxswarm.env import N_OBS, N_OBS_ALLIES, TEAM_SIZE, EnvParams
from jaxswarm.evaluation.policies import REFERENCE_POLICIES
from jaxswarm.flags import read_flags

WINNERS = {0: "red", 1: "blue", -1: "draw", -2: "not over"}


@dataclasses.dataclass(frozen=True)
class RenderConfig:
    """Play one engagement and draw it: an animation and a snapshot grid. Each camp's policy is
    a reference policy, a training run or a shipped or exported policy; with a trained one
    the game (team size, observation, episode length) is the one it was trained on."""

    red: str = "pursuit"
    """red's policy: random, pursuit or evade, a run directory, zoo:NAME (a shipped policy,
    `jaxswarm.runs.zoo.shipped()`) or a policy file (.npz, `jaxswarm export`)."""
    blue: str = "pursuit"
    """blue's policy, as --red."""
    seed: int = 0
    n_red: int = 0
    """UAVs of red (0: the trained policies' team size; 15 with reference policies only)."""
    n_blue: int = 0
    """UAVs of blue (0: as --n-red)."""
    n_obs: int = -1
    """nearest enemies in an observation (-1: the trained policies'; 5 otherwise)."""
    n_obs_allies: int = -1
    """nearest allies in an observation (-1: the trained policies'; 4 otherwise)."""
    steps: int = 0
    """episode length (0: the trained policies' max_steps; EnvParams.max_steps otherwise)."""
    out: str = "runs/render"
    """directory for engagement.mp4 (or .gif), snapshots.png and summary.json."""
    arena: Literal["fixed", "density_scaled"] = "fixed"
    """the arena with reference policies only: fixed (2 km) or density_scaled (grown with the
    teams); a trained policy plays in its own."""
    fps: int = 10
    every: int = 1
    """draw every Nth step (the last one always)."""
    format: Literal["auto", "mp4", "gif"] = "auto"
    """the animation's format: auto is MP4 where ffmpeg is found (matplotlib's
    `animation.ffmpeg_path`), GIF otherwise."""

    def __post_init__(self):
        for side in ("red", "blue"):
            name = getattr(self, side)
            if not _is_policy_source(name):
                raise ValueError(
                    f"--{side} {name!r} is not a policy: choose from {sorted(REFERENCE_POLICIES)}, "
                    "a run directory, zoo:NAME or a .npz policy file"
                )
        for fields, low in (
            (("n_red", "n_blue", "steps"), 0),
            (("fps", "every"), 1),
            (("n_obs", "n_obs_allies"), -1),
        ):
            for field in fields:
                if getattr(self, field) < low:
                    flag = field.replace("_", "-")
                    raise ValueError(f"--{flag} must be >= {low}, got {getattr(self, field)}")


def _is_policy_source(name: str) -> bool:
    from jaxswarm.runs import zoo

    return name in REFERENCE_POLICIES or zoo.is_policy_file(name) or os.path.isdir(name)


def render_game(cfg: RenderConfig):
    """(env, env params, red's (policy, params), blue's) of an engagement: the trained
    policies' game, where the flags left at 0 / -1 take it; ValueError where a flag asks
    for another team size or observation than a trained policy's, or the two trained
    policies play different games."""
    from jaxswarm.analysis.tournament import load_game
    from jaxswarm.env import PursuitEvasion, validate_params
    from jaxswarm.evaluation.policies import get_policy
    from jaxswarm.runs.load import load_policy

    trained = tuple(name for name in (cfg.red, cfg.blue) if name not in REFERENCE_POLICIES)
    if trained:
        _, _, configs = load_game(trained)
        game = configs[0].env
        sizes = {"n_red": game.team_size, "n_blue": game.team_size}
        sizes.update(n_obs=game.n_obs, n_obs_allies=game.n_obs_allies)
        for field, value in sizes.items():
            given = getattr(cfg, field)
            if given not in (0, -1, value):
                name = "team_size" if field in ("n_red", "n_blue") else field
                raise ValueError(
                    f"--{field.replace('_', '-')} {given}: {trained[0]} was trained with "
                    f"env.{name} {value}"
                )
        steps = cfg.steps or game.max_steps
    else:
        n_red = cfg.n_red or TEAM_SIZE
        sizes = {"n_red": n_red, "n_blue": cfg.n_blue or n_red}
        sizes["n_obs"] = N_OBS if cfg.n_obs < 0 else cfg.n_obs
        sizes["n_obs_allies"] = N_OBS_ALLIES if cfg.n_obs_allies < 0 else cfg.n_obs_allies
        steps = cfg.steps or EnvParams.max_steps
    arena = configs[0].env.arena if trained else cfg.arena
    if trained and cfg.arena != "fixed" and cfg.arena != arena:
        raise ValueError(f"--arena {cfg.arena}: {trained[0]} was trained with env.arena {arena}")
    env = PursuitEvasion(
        sizes["n_red"], sizes["n_blue"], sizes["n_obs"], sizes["n_obs_allies"], arena=arena
    )
    if trained:
        from jaxswarm.training.train import env_params

        params = env_params(configs[0], env).replace(max_steps=steps)
    else:
        params = env.default_params.replace(max_steps=steps)
    side = lambda name: (
        (get_policy(name), None) if name in REFERENCE_POLICIES else load_policy(name)
    )
    return env, validate_params(params), side(cfg.red), side(cfg.blue)


def render(cfg: RenderConfig) -> dict:
    """Plays and renders one episode; returns the summary it writes."""
    import jax
    import numpy as np

    from jaxswarm.env.render import animation_format, save_animation, save_snapshots
    from jaxswarm.evaluation.rollout import play_episode
    from jaxswarm.runs.rundir import write_json

    env, params, red, blue = render_game(cfg)
    suffix = animation_format(cfg.format)
    os.makedirs(cfg.out, exist_ok=True)
    t0 = time.perf_counter()
    play = jax.jit(lambda key: play_episode(env, params, red, blue, key, params.max_steps))
    traj = jax.device_get(play(jax.random.key(cfg.seed)))
    print(f"played {int(traj.length)} steps in {time.perf_counter() - t0:.1f} s (incl. compile)")
    length, n_red = int(traj.length), env.n_red
    alive = np.asarray(traj.states.alive[length])
    summary = {
        "red": cfg.red,
        "blue": cfg.blue,
        "seed": cfg.seed,
        "n_red": n_red,
        "n_blue": env.n_blue,
        "steps": length,
        "winner": WINNERS[int(traj.winner)],
        "red_alive": int(alive[:n_red].sum()),
        "blue_alive": int(alive[n_red:].sum()),
        "red_return": float(np.asarray(traj.reward)[:, :n_red].sum()),
        "blue_return": float(np.asarray(traj.reward)[:, n_red:].sum()),
    }
    times = [t for t in range(0, 81, 10) if t <= length]
    save_snapshots(os.path.join(cfg.out, "snapshots.png"), traj.states, params, n_red, times)
    animation = f"engagement.{suffix}"
    title = f"{cfg.red} (red) vs {cfg.blue} (blue)"
    frames = save_animation(
        os.path.join(cfg.out, animation),
        traj.states,
        params,
        n_red,
        length=length,
        fps=cfg.fps,
        every=cfg.every,
        title=title,
    )
    write_json(os.path.join(cfg.out, "summary.json"), summary)
    print(
        f"{title}: winner {summary['winner']}, "
        f"alive {summary['red_alive']} vs {summary['blue_alive']}; "
        f"{frames} frames -> {cfg.out}/{animation}, snapshots.png, summary.json"
    )
    return summary


@dataclasses.dataclass(frozen=True)
class TrainSession:
    """How this command starts the run; none of it is part of the run's config."""

    preset: Literal["default", "paper"] = "default"
    """the config to start from: TrainConfig() or the paper's (jaxswarm.training.presets)."""
    config: str = ""
    """start from a saved config.json (a file, or a run directory); other flags override it."""
    overwrite: bool = False
    """replace the run in --out (its files only)."""
    track: bool = False
    """log to Weights & Biases too (pip install "jaxswarm[track]"; offline without a key)."""
    coordinator: str = ""
    """HOST:PORT of process 0 of a run over several processes (docs/design.md)."""
    num_processes: int = 0
    """the run's process count, with --coordinator (0: JAX_NUM_PROCESSES or detected)."""
    process_id: int = -1
    """this process's index, with --coordinator (-1: JAX_PROCESS_ID or detected)."""


def train(args) -> dict:
    """`jaxswarm train`: the run of a config (`jaxswarm.run`), over several processes when a
    coordinator is given (`jaxswarm.training.sharding.initialize`); returns its final.json."""
    from jaxswarm.runs.runner import run
    from jaxswarm.training import sharding

    config, session = args
    sharding.initialize(
        session.coordinator or None,
        session.num_processes or None,
        None if session.process_id < 0 else session.process_id,
    )
    return run(config, overwrite=session.overwrite, track=session.track).final


def parse_train_command(args: list[str]):
    """(config, TrainSession) of `jaxswarm train ARGS`: the session's flags say where the
    config starts (`--preset NAME`, `--config FILE`, or with `--resume --out DIR` the run's own
    config.json), every other flag overrides a field of it. A flag of an algorithm other than
    the run's (`--mappo.*` without `--algo mappo`) is refused."""
    from jaxswarm.training import presets
    from jaxswarm.training.config import ALGORITHMS, TrainConfig, override

    given, rest = read_flags(TrainSession, args, known_only=True)
    session = TrainSession(**given)
    if "preset" in given and session.config:
        raise ValueError("--config and --preset exclude each other: each gives the whole config")
    base = _saved_config(session.config) if session.config else presets.preset(session.preset)
    values = read_flags(TrainConfig, rest)
    if values.get("resume"):  # continues the run's own config; the flags given must agree
        resumed = _resumed_config(values.get("out", TrainConfig.out))
        if resumed is not None:
            if "preset" in given or session.config:
                which = "--preset" if "preset" in given else "--config"
                raise ValueError(f"--resume continues the run's own config: {which} does not apply")
            base = resumed
    algo = values.get("algo", base.algo)
    for field in values:
        section = field.split(".")[0]
        if section in ALGORITHMS and section != algo and "." in field:
            raise ValueError(
                f"--{field.replace('_', '-')} is an option of --algo {section}; this run "
                f"trains {algo}"
            )
    return override(base, values), session


def train_help(args: list[str], verbose: bool) -> None:
    """Prints `jaxswarm train --help`: the session's options, the common ones and the section
    of the algorithm that `--algo` names (the default's without it), one line each; the
    options' descriptions with `verbose` (-H, --help-verbose)."""
    from jaxswarm.training.config import ALGORITHMS, TrainConfig

    algo = TrainConfig.algo
    for i, arg in enumerate(args):
        if arg == "--algo" and i + 1 < len(args):
            algo = args[i + 1]
        elif arg.startswith("--algo="):
            algo = arg.partition("=")[2]
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {sorted(ALGORITHMS)}, got {algo!r}")
    hints = typing.get_type_hints(TrainConfig, include_extras=True)
    fields = [
        ("session", Annotated[TrainSession, tyro.conf.OmitArgPrefixes], TrainSession()),
        ("algo", Annotated[str, tyro.conf.arg(metavar="{" + ",".join(ALGORITHMS) + "}")], algo),
    ]
    fields += [  # the other algorithms' sections, hidden
        (name, Annotated[hints[name], tyro.conf.Suppress], ALGORITHMS[name]())
        for name in ALGORITHMS
        if name != algo
    ]
    shown = dataclasses.make_dataclass(
        "TrainConfig",
        [(name, kind, dataclasses.field(default=value)) for name, kind, value in fields],
        bases=(TrainConfig,),
        frozen=True,
    )
    shown.__doc__ = TrainConfig.__doc__
    description = (
        f"Train {algo} by self-play into --out: run.json, config.json, sessions.jsonl, "
        "metrics.jsonl, tensorboard/, curves.png, final.json and checkpoints/. "
        "--resume --out DIR continues DIR's run from its own config.json (a larger "
        "--total-env-steps extends it). jaxswarm train --algo NAME --help: NAME's options; "
        "-H: every option's description."
    )
    tyro.cli(
        shown,
        default=shown(algo=algo),
        args=["--help"],
        prog="jaxswarm train",
        description=description,
        compact_help=not verbose,
    )


def _saved_config(path: str):
    """The TrainConfig of a config.json (`--config FILE`, or a run directory holding one), as
    a new run: `resume` off."""
    from jaxswarm.runs.rundir import CONFIG, read_json
    from jaxswarm.training.config import config_from_dict

    file = os.path.join(path, CONFIG) if os.path.isdir(path) else path
    if not os.path.isfile(file):
        raise FileNotFoundError(f"--config {path}: no such file (a run's config.json)")
    data = read_json(file)
    if not isinstance(data, dict):
        raise ValueError(f"{file} holds no config (a JSON object)")
    try:
        return dataclasses.replace(config_from_dict(data), resume=False)
    except ValueError as err:
        raise ValueError(f"{file}: {err}") from None


def _resumed_config(out: str):
    """The saved config of the run in `out` that `--resume` continues (with `out` and
    `resume` set), or None where `out` holds no run (the run then refuses, naming what is
    missing)."""
    from jaxswarm.runs.rundir import RunDir

    run = RunDir(out)
    if not run.is_run():
        return None
    return dataclasses.replace(run.read_config(), out=out, resume=True)


def parse_render_args(args: list[str]) -> RenderConfig:
    return RenderConfig(**read_flags(RenderConfig, args))


def parse_tournament_args(args: list[str]):
    from jaxswarm.analysis.tournament import TournamentConfig

    return TournamentConfig(**read_flags(TournamentConfig, args))


def tournament(cfg) -> list[dict]:
    from jaxswarm.analysis.tournament import tournament as play

    return play(cfg)


@dataclasses.dataclass(frozen=True)
class ExportConfig:
    """Write a run's output policy, config and final evaluation to one policy file (.npz),
    which `jaxswarm tournament` and `jaxswarm.load_policy` take where they take a run."""

    run: tyro.conf.Positional[str]
    """run directory of `jaxswarm train`."""
    out: str = ""
    """the policy file (default: the run directory's name, with -seedS for a seed of a run of
    several, .npz, in the current directory)."""
    seed_index: int = 0
    """which seed of a run of several vmapped seeds."""
    overwrite: bool = False
    """replace the policy file if it exists."""


def parse_export_args(args: list[str]) -> ExportConfig:
    return ExportConfig(**read_flags(ExportConfig, args))


def export(cfg: ExportConfig) -> str:
    from jaxswarm.runs.rundir import RunDir
    from jaxswarm.runs.zoo import default_name, export_policy

    config = RunDir(cfg.run).read_config()
    out = cfg.out or default_name(cfg.run, cfg.seed_index, config)
    out = export_policy(cfg.run, out, cfg.seed_index, cfg.overwrite)
    print(f"wrote {out} ({os.path.getsize(out) / 1024:.0f} KiB)")
    return out


COMMANDS = {
    "train": (parse_train_command, train),
    "tournament": (parse_tournament_args, tournament),
    "render": (parse_render_args, render),
    "export": (parse_export_args, export),
}


SUMMARIES = {
    "train": "train by self-play into a run directory (--algo NAME --help: its options)",
    "tournament": "play runs and shipped policies against each other and the references",
    "render": "play one engagement and draw it (an animation and a snapshot grid)",
    "export": "write a run's output policy, config and final evaluation to one small file",
}


def usage() -> str:
    lines = ["usage: jaxswarm COMMAND [--help] [options]", "", "commands:"]
    lines += [f"  {name:<11} {SUMMARIES[name]}" for name in COMMANDS]
    lines += [
        "",
        "  --version   the installed version",
        "",
        "jaxswarm COMMAND --help for its options.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(usage(), file=sys.stdout if argv else sys.stderr)
        return 0 if argv else 2
    if argv[0] == "--version":
        from jaxswarm import __version__

        print(f"jaxswarm {__version__}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(
            f"jaxswarm: error: unknown command {name!r}; choose from {sorted(COMMANDS)}",
            file=sys.stderr,
        )
        return 2
    parse, run = COMMANDS[name]
    try:
        if {"-h", "--help", "-H", "--help-verbose"} & set(rest):
            return _help(name, rest)
        config = parse(rest)
    except (ValueError, FileNotFoundError) as err:
        print(f"jaxswarm {name}: error: {err}", file=sys.stderr)
        return 2
    try:
        run(config)
    except (ValueError, FileNotFoundError, FileExistsError) as err:  # bad input
        print(f"jaxswarm {name}: error: {err}", file=sys.stderr)
        return 2
    except (FloatingPointError, OSError) as err:  # a run that diverged; the system's faults
        print(f"jaxswarm {name}: error: {_os_message(err)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as err:  # Ctrl-C; a run says how to resume
        print(f"jaxswarm {name}: {err or 'interrupted'}", file=sys.stderr)
        return 130
    return 0


def _help(name: str, args: list[str]) -> int:
    """Prints a command's help (tyro's, from its config dataclass; train's one line an option
    but with -H); returns 0."""
    verbose = bool({"-H", "--help-verbose"} & set(args))
    try:
        if name == "train":
            train_help(args, verbose)
        else:
            from jaxswarm.analysis.tournament import TournamentConfig

            cls = {"render": RenderConfig, "export": ExportConfig}.get(name, TournamentConfig)
            tyro.cli(cls, args=["--help"], prog=f"jaxswarm {name}")  # each with its description
    except SystemExit as done:  # tyro exits after the help
        return done.code if isinstance(done.code, int) else 0
    return 0


def _os_message(err: Exception) -> str:
    """One line for an OSError ("runs/x/metrics.jsonl: No space left on device"), or the
    error's own text."""
    if isinstance(err, OSError) and err.strerror and not isinstance(err, BlockingIOError):
        where = f"{err.filename}: " if err.filename else ""
        return f"{where}{err.strerror}"
    return str(err)


if __name__ == "__main__":
    sys.exit(main())
