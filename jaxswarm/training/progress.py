"""Progress from inside a compiled chunk.

A chunk is one XLA program of many collect-and-learn iterations; each iteration reports its
env-step counter to the host through `jax.debug.callback`, and whatever listens (the run's
progress bar) sees the chunk advance. Nothing listens by default: the report is then a call
that does nothing, and the program's values do not depend on it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

import jax
import numpy as np

_listeners: list[Callable[[int], None]] = []


def _report(env_steps) -> None:
    steps = int(np.max(env_steps))  # one counter per seed (vmapped), all equal
    for listener in list(_listeners):
        listener(steps)


def report(env_steps: jax.Array) -> None:
    """Inside a traced program: tell the listeners the env steps reached (per seed). Each
    device reports its own shard (no gather across devices: seeds a device share nothing)."""
    jax.debug.callback(_report, env_steps, partitioned=True)


@contextlib.contextmanager
def listening(listener: Callable[[int], None]) -> Iterator[None]:
    """Calls `listener(env_steps)` at every report made while the block runs."""
    _listeners.append(listener)
    try:
        yield
    finally:
        _listeners.remove(listener)
