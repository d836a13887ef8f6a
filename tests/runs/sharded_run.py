"""The tiny run over two processes of two (fake CPU) devices each, for tests/test_runner.py.

    python -m tests.runs.sharded_run OUT              # starts the two processes and waits for them
    python -m tests.runs.sharded_run OUT PORT I       # process I of the two

The two processes join by `jax.distributed` on localhost:PORT (`sharding.initialize`), so the
run's mesh spans 4 devices, data parallel over them. Each process does the same, in step, and
process 0 writes into OUT:
- `processes/`: `jaxswarm train` of the tiny run;
- `resumed/`: a copy of it from its chunk-3 checkpoint, resumed by both processes;
- `placement.json`: how the run's train state lies on process 0's devices, whether its
  compiled chunk averages over the devices (an all-reduce), the first chunk's metrics of the
  tiny config with 4 seeds, one a device, and the error for a batch the devices cannot split;
  with the two processes' exit codes (written by the first command).
Each process's terminal output goes to OUT/processes.I.log.
"""

import json
import os
import shutil
import socket
import subprocess
import sys


def shard_shapes(x) -> list[list[int]]:
    return [list(s.data.shape) for s in x.addressable_shards]


def placement(config) -> tuple[dict, object, object]:
    """Where a fresh train state of `config` lies on this process's devices, and its
    chunk's collectives; with the compiled chunk and that state."""
    import jax
    import numpy as np

    from jaxswarm.runs.programs import compiled, program_key

    _, programs = compiled(program_key(config))
    state = programs.init(jax.vmap(jax.random.key)(np.arange(config.num_seeds))).train
    programs.compile_chunk(state)
    chunk = programs.chunk
    text = chunk.as_text()
    return (
        {
            "devices": len(state.obs.sharding.device_set),
            "obs": shard_shapes(state.obs),
            "buffer_items": shard_shapes(jax.tree.leaves(state.buffer.experience)[0]),
            "params": shard_shapes(jax.tree.leaves(state.algo)[0]),
            "all_reduce": "all-reduce" in text,
        },
        chunk,
        state,
    )


def process(out: str, port: int, index: int) -> None:
    """Process `index` of the two: the run, its resumption, the placements."""
    flags = os.environ.get("XLA_FLAGS", "")
    os.environ["XLA_FLAGS"] = (flags + " --xla_force_host_platform_device_count=2").strip()
    import numpy as np

    from jaxswarm.cli import main
    from jaxswarm.runs.programs import compiled
    from jaxswarm.training import sharding
    from tests.helpers import tiny_config
    from tests.tiny import TINY_ARGS

    sharding.initialize(f"localhost:{port}", 2, index)
    run, resumed = os.path.join(out, "processes"), os.path.join(out, "resumed")
    args = [*TINY_ARGS, "--checkpoint-every", "3"]
    assert main(["train", *args, "--out", run]) == 0
    if index == 0:
        shutil.copytree(run, resumed)
        shutil.rmtree(os.path.join(resumed, "checkpoints", "4"))
        os.remove(os.path.join(resumed, "final.json"))
    sharding.barrier("copied")
    assert main(["train", *args, "--out", resumed, "--resume"]) == 0

    record, _, _ = placement(tiny_config())  # the run's programs, compiled already
    seeds, chunk, state = placement(tiny_config(num_seeds=4))
    _, metrics = chunk(state)
    metrics = sharding.to_host(metrics)
    seeds["chunk_metrics"] = {k: np.asarray(v).tolist() for k, v in metrics.items()}
    try:  # a batch that four devices cannot split
        compiled(tiny_config(devices=4, **{"replay.batch_size": 6}))
        refused = None
    except ValueError as err:
        refused = str(err)
    if index == 0:
        with open(os.path.join(out, "placement.json"), "w") as f:
            json.dump({"envs": record, "seeds": seeds, "refused": refused}, f)


def start(out: str) -> None:
    """Both processes, each writing its terminal output to OUT/processes.I.log; adds their exit
    codes to placement.json."""
    with socket.socket() as s:  # a free port for the coordinator
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    procs = []
    for i in range(2):
        with open(os.path.join(out, f"processes.{i}.log"), "w") as log:
            command = [sys.executable, "-m", "tests.runs.sharded_run", out, str(port), str(i)]
            procs.append(subprocess.Popen(command, stdout=log, stderr=log))
    codes = [p.wait(timeout=900) for p in procs]
    for i, code in enumerate(codes):
        if code:
            with open(os.path.join(out, f"processes.{i}.log")) as f:
                print(f.read()[-3000:], file=sys.stderr)
    path = os.path.join(out, "placement.json")
    placed = {}
    if os.path.exists(path):
        with open(path) as f:
            placed = json.load(f)
    with open(path, "w") as f:
        json.dump({**placed, "processes": codes}, f)
    sys.exit(1 if any(codes) else 0)


if __name__ == "__main__":
    if len(sys.argv) == 2:
        start(sys.argv[1])
    else:
        process(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
