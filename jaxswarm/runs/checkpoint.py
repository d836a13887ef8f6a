"""Checkpoints of a training run (orbax): the whole run state, and the policy on its own.

This is the only module that imports orbax. A run directory's `checkpoints/<step>/` holds two
items: "state" (every array of the run: the `TrainState`'s parameters, optimiser, replay
buffer, opponent pool, env states, keys and counters, and the kept candidates, so a resumed run
continues exactly) and "policy" (the run's output policy parameters,
`jaxswarm.training.selection`; all that `jaxswarm.load_policy` reads). `RunDir.checkpointer`
makes the `Checkpointer` of a run directory.
"""

from __future__ import annotations

import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

ITEMS = ("state", "policy")


def _is_key(x: Any) -> bool:
    return hasattr(x, "dtype") and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def _to_saveable(tree: Any) -> Any:
    """Typed PRNG keys become their raw uint32 data (orbax stores plain arrays)."""
    return jax.tree.map(lambda x: jax.random.key_data(x) if _is_key(x) else x, tree)


def _from_saveable(tree: Any, like: Any) -> Any:
    """Back to `like`'s types. orbax returns arrays committed to a device; passing them through
    the host makes them uncommitted, like freshly built ones, so a resumed run reuses the
    compiled programs (and the persistent compilation cache) of a fresh one."""

    def restore(x, ref):
        if x.is_fully_addressable:  # an array over several processes stays where it is
            x = jnp.asarray(np.asarray(x))
        return jax.random.wrap_key_data(x) if _is_key(ref) else x

    return jax.tree.map(restore, tree, like)


def _abstract(tree: Any) -> Any:
    """The saveable layout of `tree`, of arrays or of `jax.ShapeDtypeStruct`s, placed as
    `tree`'s arrays are (a sharded run restores onto its devices, whatever it was saved on)."""
    place = lambda s, x: jax.ShapeDtypeStruct(
        s.shape, s.dtype, sharding=x.sharding if isinstance(x, jax.Array) else None
    )
    return jax.tree.map(place, jax.eval_shape(_to_saveable, tree), tree)


class Checkpointer:
    """Saves and restores (state, policy) pairs in the folder `path`, keeping the last `keep`.
    Saving is asynchronous (`wait` blocks until the files are written; the runner waits before
    its next chunk), and a checkpoint only becomes visible once complete."""

    def __init__(self, path: str, keep: int = 1):
        path = os.path.abspath(path)
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True)
        handlers = {item: ocp.StandardCheckpointHandler() for item in ITEMS}
        self.manager = ocp.CheckpointManager(path, options=options, item_handlers=handlers)
        self.path = path

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def save(self, step: int, state: Any, policy: Any) -> None:
        self.manager.save(
            step,
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(_to_saveable(state)),
                policy=ocp.args.StandardSave(_to_saveable(policy)),
            ),
        )

    def _restore(self, item: str, like: Any, step: int | None, missing: str) -> tuple[int, Any]:
        step = self.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(missing)
        where = f"checkpoint {step} in {self.path}"
        try:
            stored = self.manager.item_metadata(step)[item]
        except Exception as err:  # orbax and tensorstore raise many kinds for a bad file
            raise ValueError(f"{where} is unreadable: {_first_line(err)}") from None
        if stored is None:
            raise ValueError(f"{where} has no {item!r} item: not a jaxswarm checkpoint")
        expected = _abstract(like)
        differs = _differences(_layout(stored), _layout(expected), item)
        if differs:
            raise ValueError(f"{where} does not match this config: {differs}")
        args = ocp.args.Composite(**{item: ocp.args.StandardRestore(expected)})
        try:
            out = self.manager.restore(step, args=args)
        except Exception as err:
            raise ValueError(f"{where} is corrupt or truncated: {_first_line(err)}") from None
        return step, _from_saveable(out[item], like)

    def restore(self, like_state: Any, step: int | None = None) -> tuple[int, Any]:
        """(step, state) of checkpoint `step` (default: the latest), shaped like `like_state`.

        Raises FileNotFoundError when there is none and ValueError when its arrays do not match
        `like_state` (a different config).
        """
        return self._restore("state", like_state, step, "no checkpoint to resume from")

    def restore_policy(self, like_policy: Any, step: int | None = None) -> Any:
        """The policy parameters of checkpoint `step` (default: the latest); errors as `restore`."""
        return self._restore("policy", like_policy, step, "no checkpoint in this run directory")[1]

    def wait(self) -> None:
        self.manager.wait_until_finished()

    def close(self) -> None:
        self.manager.close()


def _layout(tree: Any) -> dict[str, str]:
    """{"algo.actor.mlp.layers.0.kernel": "float32[1, 41, 8]", ...} of an array tree."""
    name = lambda k: str(getattr(k, "name", getattr(k, "key", getattr(k, "idx", k))))
    return {
        ".".join(name(k) for k in path): f"{np.dtype(x.dtype).name}{list(x.shape)}"
        for path, x in jax.tree_util.tree_flatten_with_path(tree)[0]
    }


def _differences(stored: dict[str, str], expected: dict[str, str], item: str) -> str:
    """The first array that differs between a checkpoint and this config, and how many do."""
    lines = [
        f"{item}.{path} is {stored.get(path, 'absent')} there, {expected.get(path, 'absent')} here"
        for path in sorted(set(stored) | set(expected))
        if stored.get(path) != expected.get(path)
    ]
    if len(lines) > 1:
        lines[0] += f" (and {len(lines) - 1} more arrays differ)"
    return lines[0] if lines else ""


def _first_line(err: Exception) -> str:
    text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    return text if len(text) <= 200 else text[:197] + "..."
