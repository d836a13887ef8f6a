"""A training run's directory: the one module that reads and writes the files in it.

    runs/train/
      run.json         the run's identity: a run id made when the run was created
      config.json      the run's `TrainConfig` as JSON, written when the run starts
      sessions.jsonl   one line per session that ran it: versions, git revision, devices, argv
      metrics.jsonl    one line per chunk and seed, appended as the run goes
      curves.png       the training curves, drawn from metrics.jsonl at the end
      final.json       the output policy's final evaluation
      checkpoints/     orbax checkpoints (`jaxswarm.runs.checkpoint`): the whole run state and
                       the output policy, each with a record of its files' digests and the
                       run's identity
      tensorboard/     TensorBoard event files, a run per seed (`jaxswarm.runs.tracking`)
      wandb/           Weights & Biases' files of an offline run (`--track` only)
      run.lock         held by the process writing the run, while it runs

Every file is written atomically (a temporary file renamed into place) or appended line by
line, so an interrupted run leaves no half-written file; a metrics line torn by a full disk
is dropped when the file is read. One process at a time writes a run (`RunDir.lock`), and
`--overwrite` deletes only the files above, only where run.json marks a jaxswarm run. The
runner, `load_policy`, the
tournament, the credit view and the experiments all go through `RunDir`:

    run = RunDir("runs/train")
    config = run.read_config()      # TrainConfig; FileNotFoundError if it is no run
    records = run.read_metrics()    # [{"chunk": 1, "seed": 0, ...}, ...]
    final = run.read_final()        # final.json as a dict, None before the run ends
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from typing import Any

from jaxswarm.training.config import TrainConfig, config_from_dict, config_to_dict

MARKER, CONFIG, SESSIONS, METRICS, CURVES, FINAL, CHECKPOINTS, TENSORBOARD, WANDB = (
    "run.json",
    "config.json",
    "sessions.jsonl",
    "metrics.jsonl",
    "curves.png",
    "final.json",
    "checkpoints/",
    "tensorboard/",
    "wandb/",  # with --track only
)
FILES = (MARKER, CONFIG, SESSIONS, METRICS, CURVES, FINAL, CHECKPOINTS, TENSORBOARD, WANDB)
LOCK = "run.lock"
# what a run's identity compares, besides its run id: the config but for where the run lives,
# how a session starts it and on how many devices (a moved run resumes, on any devices)
NOT_IDENTITY = ("out", "resume", "devices", "total_env_steps")  # a run may be extended
NOT_IDENTITY_0_1 = ("out", "resume", "devices")  # the digest jaxswarm 0.1.0 first recorded
PACKAGES = ("jax", "jaxlib", "flax", "optax", "chex", "distrax", "flashbax", "orbax-checkpoint")


def write_text(path: str, text: str) -> None:
    """Writes a file atomically (a temporary file renamed into place): a reader never sees a
    half-written file."""
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def write_json(path: str, data: dict) -> None:
    """Writes JSON atomically (`write_text`)."""
    write_text(path, json.dumps(data, indent=2))


def read_json(path: str) -> Any:
    """A JSON file; ValueError naming the file and what is wrong when it is not JSON (an empty
    or truncated file included)."""
    with open(path) as f:
        text = f.read()
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        what = "empty" if not text.strip() else f"not valid JSON ({err.msg}: line {err.lineno})"
        raise ValueError(f"{path} is {what}") from None


def read_jsonl(path: str) -> list[dict[str, Any]]:
    """The records of a JSON-lines file ([] when it is missing). A last line cut short (a disk
    that filled during an append) is dropped with a note on stderr; any other broken line is a
    ValueError naming the file and the line."""
    if not os.path.exists(path):
        return []
    with open(path) as f:
        lines = f.read().split("\n")
    records = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            if number == len(lines):  # no newline after it: an append that did not finish
                print(
                    f"jaxswarm: {path}: line {number} is cut short (an interrupted write); "
                    "it is ignored",
                    file=sys.stderr,
                )
                continue
            raise ValueError(f"{path}: line {number} is not valid JSON") from None
    return records


def digest(path: str) -> str:
    """The SHA-256 of a file's bytes, in hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class RunDirInUse(BlockingIOError):
    """Another process holds the run directory's lock."""


class RunDir:
    """The files of the run in `path` (which need not exist yet)."""

    def __init__(self, path: str):
        self.path = path

    def file(self, name: str) -> str:
        """The path of one of the run's `FILES`."""
        return os.path.join(self.path, name.rstrip("/"))

    @property
    def checkpoints(self) -> str:
        return self.file(CHECKPOINTS)

    def holds_run(self) -> bool:
        """Whether any file a run writes is there."""
        return any(os.path.exists(self.file(name)) for name in FILES)

    def is_run(self) -> bool:
        """Whether a run was started here (its config.json exists)."""
        return os.path.exists(self.file(CONFIG))

    def is_jaxswarm_run(self) -> bool:
        """Whether jaxswarm made this run directory (its run.json and config.json exist)."""
        return self.is_run() and os.path.isfile(self.file(MARKER))

    # ------------------------------------------------------------------ run.json, identity
    def run_id(self) -> str | None:
        """The id made when the run was created (None for a run without run.json: one an
        earlier jaxswarm wrote)."""
        if not os.path.isfile(self.file(MARKER)):
            return None
        marker = read_json(self.file(MARKER))
        if not isinstance(marker, dict) or not isinstance(marker.get("run_id"), str):
            raise ValueError(f"{self.file(MARKER)} is not a jaxswarm run marker")
        return marker["run_id"]

    def identity(self, config: TrainConfig) -> dict[str, Any] | None:
        """What each checkpoint of this run records and restore compares: the run id, a
        digest of the config (but for `NOT_IDENTITY`), the algorithm, the first seed, the
        seed count and the team size. None for a run without run.json."""
        run_id = self.run_id()
        if run_id is None:
            return None
        return {
            "algo": config.algo,
            "seed": config.seed,
            "num_seeds": config.num_seeds,
            "team_size": config.env.team_size,
            "config_sha256": config_digest(config, NOT_IDENTITY),
            "run_id": run_id,
        }

    # ------------------------------------------------------------------ run.lock
    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Holds the run directory's lock (an advisory `flock` on run.lock, which the system
        releases however the process ends) while the block runs; RunDirInUse naming the
        holder when another process has it. A run.lock left by a killed process is taken
        over, with a note on stderr naming it. Without a directory there is nothing to lock."""
        if not os.path.isdir(self.path):
            yield
            return
        try:
            import fcntl
        except ImportError:  # no flock (Windows): runs are not locked
            yield
            return
        path = self.file(LOCK)
        while True:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "unknown"
                os.close(fd)
                raise RunDirInUse(
                    f"{self.path} is in use by another jaxswarm process ({holder}): wait for "
                    "it to end, or choose another --out"
                ) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:  # its holder removed it as we opened it
                same = False
            if same:
                break
            os.close(fd)
        left = os.pread(fd, 200, 0).decode(errors="replace").strip()
        if left:
            print(
                f"jaxswarm: {path} was left by {left}, which no longer runs; taken over",
                file=sys.stderr,
            )
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode(), 0)
        try:
            yield
        finally:
            os.unlink(path)  # while still held: a process waiting on it opens a new file
            os.close(fd)

    def finished(self) -> bool:
        """Whether the run ended (its final.json exists)."""
        return os.path.exists(self.file(FINAL))

    # ------------------------------------------------------------------ config.json
    def read_config_dict(self) -> dict[str, Any]:
        """config.json as written; FileNotFoundError naming the directory when it is no run."""
        if not self.is_run():
            raise FileNotFoundError(f"{self.path} is not a training run (no config.json)")
        saved = read_json(self.file(CONFIG))
        if not isinstance(saved, dict):
            raise ValueError(f"{self.file(CONFIG)} holds no config (a JSON object)")
        return saved

    def read_config(self) -> TrainConfig:
        """The run's `TrainConfig`; ValueError naming the file and an unknown or invalid
        field."""
        data = self.read_config_dict()
        try:
            return config_from_dict(data)
        except ValueError as err:
            raise ValueError(f"{self.file(CONFIG)}: {err}") from None

    def write_config(self, config: TrainConfig) -> dict[str, Any]:
        """Writes config.json (without `resume`: how a session starts the run is not part of
        the run) and returns what it wrote."""
        saved = config_to_dict(config)
        saved.pop("resume")
        write_json(self.file(CONFIG), saved)
        return saved

    # ------------------------------------------------------------------ metrics.jsonl
    def read_metrics(self) -> list[dict[str, Any]]:
        """Every metrics line, in order ([] before the first chunk; a last line cut short by
        an interrupted append is dropped, `read_jsonl`)."""
        return read_jsonl(self.file(METRICS))

    def chunks_done(self) -> int:
        """The last chunk with a metrics line (0 before the first)."""
        return max((record["chunk"] for record in self.read_metrics()), default=0)

    def append_metrics(self, records: list[dict[str, Any]]) -> None:
        """Appends one line per record."""
        with open(self.file(METRICS), "a") as f:
            f.writelines(json.dumps(record) + "\n" for record in records)

    def keep_metrics(self, last_chunk: int) -> None:
        """Drops the lines of chunks after `last_chunk` (written before an interruption, but
        not covered by a checkpoint), atomically."""
        if os.path.exists(self.file(METRICS)):
            kept = [r for r in self.read_metrics() if r["chunk"] <= last_chunk]
            write_text(self.file(METRICS), "".join(json.dumps(r) + "\n" for r in kept))

    def plot_curves(self) -> None:
        """Draws curves.png from metrics.jsonl."""
        from jaxswarm.runs.plots import plot_curves

        config = self.read_config()
        seeds = f"seed {config.seed}" if config.num_seeds == 1 else f"{config.num_seeds} seeds"
        title = f"{config.algo}, {seeds}: {os.path.basename(os.path.abspath(self.path))}"
        plot_curves(self.read_metrics(), self.file(CURVES), title)

    # ------------------------------------------------------------------ final.json
    def read_final(self) -> dict[str, Any] | None:
        """final.json, or None before the run has ended."""
        if not self.finished():
            return None
        return read_json(self.file(FINAL))

    def write_final(self, final: dict[str, Any]) -> None:
        write_json(self.file(FINAL), final)

    def discard_final(self) -> None:
        """Deletes final.json: a run extended past its end has none until it ends again."""
        with contextlib.suppress(FileNotFoundError):
            os.remove(self.file(FINAL))

    # ------------------------------------------------------------------ sessions.jsonl
    def append_session(self, start_chunk: int) -> None:
        """Appends this session's `session_record`."""
        with open(self.file(SESSIONS), "a") as f:
            f.write(json.dumps(session_record(start_chunk)) + "\n")

    # ------------------------------------------------------------------ the directory
    def create(self, config: TrainConfig, new: bool = True) -> None:
        """Makes the directory, run.json (a new run id: a `new` run; a resumed one keeps its
        own) and config.json."""
        os.makedirs(self.path, exist_ok=True)
        if new:
            marker = {
                "jaxswarm_run": 1,
                "run_id": uuid.uuid4().hex,
                "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            }
            write_json(self.file(MARKER), marker)
        self.write_config(config)

    def check_overwrite(self) -> None:
        """FileExistsError where files a run writes are here but run.json and config.json do
        not mark a jaxswarm run: a directory of other files that happen to share a name
        (checkpoints/, final.json) keeps them."""
        if self.holds_run() and not self.is_jaxswarm_run():
            theirs = ", ".join(n for n in FILES if os.path.exists(self.file(n)))
            raise FileExistsError(
                f"--overwrite: {self.path} holds {theirs} but no jaxswarm run (run.json and "
                "config.json): nothing deleted; choose another --out"
            )

    def delete_run(self) -> None:
        """Deletes the files a run writes (and their temporary copies), nothing else, where
        they are a jaxswarm run's (`check_overwrite`)."""
        self.check_overwrite()
        for name in FILES:
            path = self.file(name)
            if name.endswith("/"):
                shutil.rmtree(path, ignore_errors=True)
            for file in (path, path + ".tmp"):
                if os.path.isfile(file):
                    os.remove(file)

    def checkpointer(self, keep: int = 1, config: TrainConfig | None = None):
        """The run's `Checkpointer` over checkpoints/, keeping the last `keep`; with the run's
        `config`, each checkpoint records the run's `identity` and restore checks it."""
        from jaxswarm.runs.checkpoint import Checkpointer

        identity = self.identity(config) if config is not None else None
        earlier = (config_digest(config, NOT_IDENTITY_0_1),) if config is not None else ()
        return Checkpointer(self.checkpoints, keep, identity, earlier)

    def check_resumes(self, config: TrainConfig) -> None:
        """ValueError naming every field in which `config` differs from the run here, but for
        where the run lives, on how many devices (a moved run directory resumes, on any
        devices) and a larger `total_env_steps` (a run may be extended, not shortened);
        FileNotFoundError when there is no run."""
        if not self.is_run():
            raise FileNotFoundError(f"--resume: no run in {self.path} (config.json missing)")
        previous = json.loads(json.dumps(config_to_dict(self.read_config())))  # counts rounded
        previous.pop("resume")
        given = config_to_dict(config)
        given.pop("resume")
        if given["total_env_steps"] >= previous["total_env_steps"]:
            given["total_env_steps"] = previous["total_env_steps"]  # extended
        diff = differences(previous, json.loads(json.dumps(given)), skip=("out", "devices"))
        if diff:
            raise ValueError(
                f"--resume: config differs from the run in {self.path}: {'; '.join(diff)}"
            )


# fields added since checkpoints first recorded a config digest, with their defaults: a field
# at its default is left out of the digest, so that earlier checkpoints keep their identity
ADDED = {"env.arena": "fixed"}


def config_digest(config: TrainConfig, leave_out: tuple[str, ...]) -> str:
    """The SHA-256 of the config's JSON, but for the fields `leave_out` and the `ADDED` ones
    at their defaults."""
    saved = config_to_dict(config)
    for name in leave_out:
        saved.pop(name)
    for name, default in ADDED.items():
        *path, last = name.split(".")
        node = saved
        for part in path:
            node = node[part]
        if node.get(last) == default:
            node.pop(last)
    return hashlib.sha256(json.dumps(saved, sort_keys=True).encode()).hexdigest()


def differences(run: dict, given: dict, prefix: str = "", skip: tuple = ()) -> list[str]:
    """'field: run X, given Y' for each (nested, dotted) field whose values differ."""
    diff = []
    for k in sorted((set(run) | set(given)) - set(skip)):
        a, b = run.get(k), given.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            diff += differences(a, b, f"{prefix}{k}.")
        elif a != b:
            diff.append(f"{prefix}{k}: run {a!r}, given {b!r}")
    return diff


def session_record(start_chunk: int = 0) -> dict:
    """What a session of a run ran on: its start, the software (package versions, the git
    revision of a source checkout, None for an installed package), the JAX backend and
    devices, and the command line."""
    import importlib.metadata
    import platform
    import sys

    import jax

    versions = {}
    for name in ("jaxswarm", *PACKAGES):
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "start_chunk": start_chunk,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "packages": versions,
        "git": _git_revision(),
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "argv": sys.argv,
    }


def _git_revision() -> dict | None:
    """{"revision", "dirty"} of the git checkout jaxswarm is imported from, or None."""
    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # jaxswarm/
    source = os.path.dirname(package)
    git = lambda *args: subprocess.run(
        ["git", "-C", source, *args], capture_output=True, text=True, timeout=10, check=True
    ).stdout.strip()
    try:
        if os.path.realpath(git("rev-parse", "--show-toplevel")) != os.path.realpath(source):
            return None  # an installed copy inside some other repository
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
        return {"revision": git("rev-parse", "HEAD"), "dirty": dirty}
    except (OSError, subprocess.SubprocessError):
        return None
