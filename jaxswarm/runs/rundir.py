"""A training run's directory: the one module that reads and writes the files in it.

    runs/train/
      config.json      the run's `TrainConfig` as JSON, written when the run starts
      sessions.jsonl   one line per session that ran it: versions, git revision, devices, argv
      metrics.jsonl    one line per chunk and seed, appended as the run goes
      curves.png       the training curves, drawn from metrics.jsonl at the end
      final.json       the output policy's final evaluation
      checkpoints/     orbax checkpoints (`jaxswarm.runs.checkpoint`): the whole run state and
                       the output policy

Every file is written atomically (a temporary file renamed into place) or appended line by
line, so an interrupted run leaves no half-written file. The runner, `load_policy`, the
tournament, the credit view and the experiments all go through `RunDir`:

    run = RunDir("runs/train")
    config = run.read_config()      # TrainConfig; FileNotFoundError if it is no run
    records = run.read_metrics()    # [{"chunk": 1, "seed": 0, ...}, ...]
    final = run.read_final()        # final.json as a dict, None before the run ends
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from typing import Any

from jaxswarm.training.config import TrainConfig, config_from_dict, config_to_dict

CONFIG, SESSIONS, METRICS, CURVES, FINAL, CHECKPOINTS = (
    "config.json",
    "sessions.jsonl",
    "metrics.jsonl",
    "curves.png",
    "final.json",
    "checkpoints/",
)
FILES = (CONFIG, SESSIONS, METRICS, CURVES, FINAL, CHECKPOINTS)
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

    def finished(self) -> bool:
        """Whether the run ended (its final.json exists)."""
        return os.path.exists(self.file(FINAL))

    # ------------------------------------------------------------------ config.json
    def read_config_dict(self) -> dict[str, Any]:
        """config.json as written; FileNotFoundError naming the directory when it is no run."""
        if not self.is_run():
            raise FileNotFoundError(f"{self.path} is not a training run (no config.json)")
        with open(self.file(CONFIG)) as f:
            return json.load(f)

    def read_config(self) -> TrainConfig:
        """The run's `TrainConfig`; ValueError naming an unknown or invalid field."""
        return config_from_dict(self.read_config_dict())

    def write_config(self, config: TrainConfig) -> dict[str, Any]:
        """Writes config.json (without `resume`: how a session starts the run is not part of
        the run) and returns what it wrote."""
        saved = config_to_dict(config)
        saved.pop("resume")
        write_json(self.file(CONFIG), saved)
        return saved

    # ------------------------------------------------------------------ metrics.jsonl
    def _metrics_lines(self) -> list[str]:
        if not os.path.exists(self.file(METRICS)):
            return []
        with open(self.file(METRICS)) as f:
            return [line for line in f if line.strip()]

    def read_metrics(self) -> list[dict[str, Any]]:
        """Every metrics line, in order ([] before the first chunk)."""
        return [json.loads(line) for line in self._metrics_lines()]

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
            kept = [x for x in self._metrics_lines() if json.loads(x)["chunk"] <= last_chunk]
            write_text(self.file(METRICS), "".join(kept))

    def plot_curves(self) -> None:
        """Draws curves.png from metrics.jsonl."""
        from jaxswarm.runs.plots import plot_curves

        plot_curves(self.read_metrics(), self.file(CURVES))

    # ------------------------------------------------------------------ final.json
    def read_final(self) -> dict[str, Any] | None:
        """final.json, or None before the run has ended."""
        if not self.finished():
            return None
        with open(self.file(FINAL)) as f:
            return json.load(f)

    def write_final(self, final: dict[str, Any]) -> None:
        write_json(self.file(FINAL), final)

    # ------------------------------------------------------------------ sessions.jsonl
    def append_session(self, start_chunk: int) -> None:
        """Appends this session's `session_record`."""
        with open(self.file(SESSIONS), "a") as f:
            f.write(json.dumps(session_record(start_chunk)) + "\n")

    # ------------------------------------------------------------------ the directory
    def create(self, config: TrainConfig) -> None:
        """Makes the directory and writes config.json."""
        os.makedirs(self.path, exist_ok=True)
        self.write_config(config)

    def delete_run(self) -> None:
        """Deletes the files a run writes (and their temporary copies), nothing else."""
        for name in FILES:
            path = self.file(name)
            if name.endswith("/"):
                shutil.rmtree(path, ignore_errors=True)
            for file in (path, path + ".tmp"):
                if os.path.isfile(file):
                    os.remove(file)

    def checkpointer(self, keep: int = 1):
        """The run's `Checkpointer` over checkpoints/, keeping the last `keep`."""
        from jaxswarm.runs.checkpoint import Checkpointer

        return Checkpointer(self.checkpoints, keep)

    def check_resumes(self, config: TrainConfig) -> None:
        """ValueError naming every field in which `config` differs from the run here, but for
        where the run lives and on how many devices (a moved run directory resumes, on any
        devices); FileNotFoundError when there is no run."""
        if not self.is_run():
            raise FileNotFoundError(f"--resume: no run in {self.path} (config.json missing)")
        previous = self.read_config_dict()
        previous.pop("resume", None)
        config_from_dict(previous)  # validates the saved file
        given = config_to_dict(config)
        given.pop("resume")
        diff = differences(previous, json.loads(json.dumps(given)), skip=("out", "devices"))
        if diff:
            raise ValueError(
                f"--resume: config differs from the run in {self.path}: {'; '.join(diff)}"
            )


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
