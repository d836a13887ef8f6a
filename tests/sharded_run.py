"""The tiny run on four (fake CPU) devices and over two processes, for tests/test_runner.py.

    python -m tests.sharded_run OUT

Starts `processes/`: `jaxswarm train` of the tiny run as two processes of one CPU device each,
joined by `jax.distributed` on localhost (`--coordinator`), data parallel over the two. Then
sets `--xla_force_host_platform_device_count=4` before JAX starts in this process and writes
into OUT:
- `envs/`: `jaxswarm train` of the tiny run, data parallel over the 4 devices (the CLI);
- `resumed/`: a copy of it from its chunk-3 checkpoint, resumed on the 4 devices;
- `placement.json`: how the envs run's train state lies on the devices, whether its compiled
  chunk averages over them (an all-reduce), and the first chunk's metrics of the tiny config
  with 2 seeds, one a device; and the error for a batch the devices cannot split.
"""

import os
import shutil
import socket
import subprocess
import sys

_FLAGS = os.environ.get("XLA_FLAGS", "")  # the two processes': one device each
os.environ["XLA_FLAGS"] = (_FLAGS + " --xla_force_host_platform_device_count=4").strip()

import json  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxswarm import runner  # noqa: E402
from jaxswarm.cli import main  # noqa: E402
from tests.helpers import tiny_config  # noqa: E402
from tests.tiny import TINY_ARGS  # noqa: E402


def shard_shapes(x) -> list[list[int]]:
    return [list(s.data.shape) for s in x.addressable_shards]


def placement(config) -> dict:
    """Where a fresh train state of `config` lies, and its chunk's collectives."""
    _, programs = runner._compiled(runner._program_key(config))
    state = programs.init(jax.vmap(jax.random.key)(np.arange(config.num_seeds)))
    text = programs.chunk.lower(state).compile().as_text()
    return (
        {
            "devices": len(state.obs.sharding.device_set),
            "obs": shard_shapes(state.obs),
            "buffer_items": shard_shapes(jax.tree.leaves(state.buffer.experience)[0]),
            "params": shard_shapes(jax.tree.leaves(state.algo)[0]),
            "all_reduce": "all-reduce" in text,
        },
        programs,
        state,
    )


def start_processes(out: str, count: int = 2) -> list[subprocess.Popen]:
    """`jaxswarm train` of the tiny run into `out` as `count` processes on this host, each
    writing its terminal output to `out`.I.log."""
    with socket.socket() as s:  # a free port for the coordinator
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "XLA_FLAGS": _FLAGS}
    args = [*TINY_ARGS, "--checkpoint-every", "3", "--out", out]
    cluster = ["--coordinator", f"localhost:{port}", "--num-processes", str(count)]
    processes = []
    for i in range(count):
        with open(f"{out}.{i}.log", "w") as log:
            command = [sys.executable, "-m", "jaxswarm", "train", *args, *cluster]
            processes.append(
                subprocess.Popen(
                    [*command, "--process-id", str(i)], env=env, stdout=log, stderr=log
                )
            )
    return processes


def main_(out: str) -> None:
    processes = start_processes(os.path.join(out, "processes"))
    envs, resumed = os.path.join(out, "envs"), os.path.join(out, "resumed")
    args = [*TINY_ARGS, "--checkpoint-every", "3", "--devices", "4"]
    assert main(["train", *args, "--out", envs]) == 0
    shutil.copytree(envs, resumed)
    shutil.rmtree(os.path.join(resumed, "checkpoints", "4"))
    os.remove(os.path.join(resumed, "final.json"))
    assert main(["train", *args, "--out", resumed, "--resume"]) == 0

    record, _, _ = placement(tiny_config(devices=4))
    seeds, programs, state = placement(tiny_config(devices=2, num_seeds=2))
    _, metrics = programs.chunk(state)
    seeds["chunk_metrics"] = {k: np.asarray(v).tolist() for k, v in metrics.items()}
    try:  # a batch that four devices cannot split
        runner._compiled(tiny_config(devices=4, **{"replay.batch_size": 6}))
        refused = None
    except ValueError as err:
        refused = str(err)
    codes = [p.wait(timeout=900) for p in processes]
    for i, code in enumerate(codes):
        if code:
            with open(os.path.join(out, f"processes.{i}.log")) as f:
                print(f.read()[-3000:], file=sys.stderr)
    with open(os.path.join(out, "placement.json"), "w") as f:
        json.dump({"envs": record, "seeds": seeds, "refused": refused, "processes": codes}, f)


if __name__ == "__main__":
    main_(sys.argv[1])
