"""`jaxswarm train`, killed with SIGKILL at a chosen moment (tests/test_runner.py).

    python -m tests.runs.killed_run MOMENT TRAIN_ARGS...

MOMENT is `chunk:N` (while the compiled chunk N runs), `checkpoint:N` (while checkpoint N is
being written, right after the runner handed it to orbax) or `final` (while the output
policy's final evaluation runs). The process kills itself at that moment, as `kill -9` from
outside would: no handler runs, no file is closed or flushed. Without MOMENT reached, the run
ends normally and the process exits with `jaxswarm train`'s status.
"""

import os
import signal
import sys

import jax
import numpy as np

from jaxswarm.cli import main
from jaxswarm.runs.checkpoint import Checkpointer
from jaxswarm.runs.programs import Programs


def _die():
    os.kill(os.getpid(), signal.SIGKILL)


def _kill_after(fn, when):
    """`fn`, dispatched (JAX runs it asynchronously), then the kill when `when(args)` holds
    (asked first: `fn` may donate its arguments)."""

    def wrapped(*args):
        die = when(*args)
        out = fn(*args)
        if die:
            _die()
        return out

    return wrapped


def arm(moment: str) -> None:
    what, _, n = moment.partition(":")
    init = Programs.__init__

    if what == "chunk":

        def programs_init(self, trainer, *args):
            init(self, trainer, *args)
            steps = trainer.config.steps_per_chunk
            index = lambda state: int(np.asarray(jax.device_get(state.env_steps))[0]) // steps
            self.chunk = _kill_after(self.chunk, lambda state: index(state) + 1 == int(n))

        Programs.__init__ = programs_init
    elif what == "checkpoint":
        save = Checkpointer.save
        Checkpointer.save = _kill_after(save, lambda self, step, *_: step == int(n))
    elif what == "final":

        def programs_init(self, trainer, *args):
            init(self, trainer, *args)
            self.final = _kill_after(self.final, lambda *_: True)

        Programs.__init__ = programs_init
    else:
        raise SystemExit(f"unknown moment {moment!r}")


if __name__ == "__main__":
    arm(sys.argv[1])
    sys.exit(main(["train", *sys.argv[2:]]))
