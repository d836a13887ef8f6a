"""Checkpoints of a training run (orbax): the whole run state, and the policy on its own.

This is the only module that imports orbax. A run directory's `checkpoints/<step>/` holds two
items: "state" (every array of the run: the `TrainState`'s parameters, optimiser, replay
buffer, opponent pool, env states, keys and counters, and the kept candidates, so a resumed run
continues exactly) and "policy" (the run's output policy parameters,
`jaxswarm.training.selection`; all that `jaxswarm.load_policy` reads). `RunDir.checkpointer`
makes the `Checkpointer` of a run directory.

Once orbax has written a checkpoint, `checkpoints/<step>/jaxswarm.json` records the SHA-256 of
each of its files and the run's identity (`RunDir.identity`: run id, config digest,
algorithm, seeds, team size). Restore checks both: a checkpoint of another run is refused
naming what differs, and a damaged one (a file changed or missing, or no record because the
save was interrupted) is passed over for the newest intact one, with a note on stderr.
"""

from __future__ import annotations

import logging
import os
import sys
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from jaxswarm.runs.rundir import digest, read_json, write_json

ITEMS = ("state", "policy")
RECORD = "jaxswarm.json"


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


def _not_wait_advice(record: logging.LogRecord) -> bool:
    """False for orbax's warning that waiting for the previous save took long: the runner
    waits for every save on purpose (the next chunk updates the state in place), so the
    advice to checkpoint less often does not apply, and it would land inside the progress
    bar."""
    return not str(record.msg).startswith("Waiting for previous save")


logging.getLogger("absl").addFilter(_not_wait_advice)


class Checkpointer:
    """Saves and restores (state, policy) pairs in the folder `path`, keeping the last `keep`;
    each checkpoint records `identity` (a dict, or None for a run without one) and restore
    requires the same. Saving is asynchronous (`wait` blocks until the files are written; the
    runner waits before its next chunk), and a checkpoint only becomes visible once complete."""

    def __init__(self, path: str, keep: int = 1, identity: dict | None = None, earlier: tuple = ()):
        path = os.path.abspath(path)
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True)
        handlers = {item: ocp.StandardCheckpointHandler() for item in ITEMS}
        self.manager = ocp.CheckpointManager(path, options=options, item_handlers=handlers)
        self.path = path
        self.identity = identity
        self.earlier = earlier  # config digests an earlier jaxswarm recorded for this config
        self.pending: list[int] = []  # saved, not yet recorded

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def save(self, step: int, state: Any, policy: Any) -> None:
        """Starts writing checkpoint `step` (`wait` completes it and writes its record)."""
        self.manager.save(
            step,
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(_to_saveable(state)),
                policy=ocp.args.StandardSave(_to_saveable(policy)),
            ),
        )
        self.pending.append(step)

    def wait(self) -> None:
        """Blocks until the checkpoints saved are written, then records their files' digests
        and the run's identity."""
        self.manager.wait_until_finished()
        pending, self.pending = self.pending, []
        for step in pending:
            folder = self._folder(step)
            if jax.process_index() == 0 and os.path.isdir(folder):  # not yet rotated out
                files = {rel: digest(os.path.join(folder, rel)) for rel in _files(folder)}
                record = {"identity": self.identity, "step": step, "sha256": files}
                write_json(os.path.join(folder, RECORD), record)

    def _folder(self, step: int) -> str:
        return os.path.join(self.path, str(step))

    def _check(self, step: int, item: str) -> tuple[str | None, str | None]:
        """(why checkpoint `step` is damaged or None, why it belongs to another run or None),
        over the files of `item`."""
        folder = self._folder(step)
        if self.identity is None:  # a run without an identity: its checkpoints have none
            return None, None
        try:
            record = read_json(os.path.join(folder, RECORD))
            recorded, files = record["identity"], record["sha256"]
        except (OSError, ValueError, KeyError, TypeError):
            return f"it has no intact {RECORD} (an interrupted save?)", None
        if not isinstance(recorded, dict):
            return None, "it records no run identity (another program or jaxswarm wrote it)"
        if recorded.get("config_sha256") in self.earlier:
            recorded = {**recorded, "config_sha256": self.identity["config_sha256"]}
        if recorded != self.identity:
            short = lambda v: f"{v[:8]}..." if isinstance(v, str) and len(v) > 16 else repr(v)
            diff = [
                f"{k} {short(recorded.get(k))} there, {short(v)} here"
                for k, v in self.identity.items()  # the run id and config digest last
                if recorded.get(k) != v
            ]
            return None, "; ".join(diff)
        present = set(_files(folder, item))
        listed = {rel for rel in files if rel.split(os.sep)[0] == item}
        for rel in sorted(listed | present):
            if rel not in present:
                return f"{rel} is missing", None
            if rel not in listed:
                return f"{rel} is not in its record", None
            if digest(os.path.join(folder, rel)) != files[rel]:
                return f"{rel} differs from its recorded SHA-256", None
        return None, None

    def _intact_step(self, item: str, step: int | None, missing: str) -> int:
        """`step`, or the newest checkpoint whose `item` is intact (a note on stderr for each
        newer damaged one); ValueError for a checkpoint of another run or none intact."""
        steps = [step] if step is not None else sorted(self.manager.all_steps(), reverse=True)
        if not steps:
            raise FileNotFoundError(missing)
        damaged = []
        for s in steps:
            broken, foreign = self._check(s, item)
            if foreign:
                raise ValueError(f"checkpoint {s} in {self.path} belongs to another run: {foreign}")
            if not broken:
                for bad, why in damaged:
                    print(
                        f"jaxswarm: checkpoint {bad} in {self.path} is damaged ({why}); "
                        f"using checkpoint {s}",
                        file=sys.stderr,
                    )
                return s
            damaged.append((s, broken))
        bad, why = damaged[0]
        more = f" (and {len(damaged) - 1} older ones)" if len(damaged) > 1 else ""
        raise ValueError(f"checkpoint {bad} in {self.path} is damaged{more}: {why}")

    def _restore(self, item: str, like: Any, step: int | None, missing: str) -> tuple[int, Any]:
        step = self._intact_step(item, step, missing)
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
        """(step, state) of checkpoint `step` (default: the newest intact one), shaped like
        `like_state`.

        Raises FileNotFoundError when there is none and ValueError when its arrays do not match
        `like_state` (a different config), it belongs to another run, or none is intact.
        """
        return self._restore("state", like_state, step, "no checkpoint to resume from")

    def restore_policy(self, like_policy: Any, step: int | None = None) -> Any:
        """The policy parameters of checkpoint `step` (default: the newest intact one); errors
        as `restore`."""
        missing = f"no checkpoint in {self.path}"
        return self._restore("policy", like_policy, step, missing)[1]

    def drop_after(self, step: int) -> None:
        """Deletes the checkpoints after `step` (damaged ones a resume passed over)."""
        for s in self.manager.all_steps():
            if s > step:
                self.manager.delete(s)

    def close(self) -> None:
        self.wait()
        self.manager.close()


def _files(folder: str, under: str = "") -> list[str]:
    """The files below `folder` (below its subfolder `under` if given), relative to it, but
    for the record."""
    top = os.path.join(folder, under)
    found = []
    for root, _, names in os.walk(top):
        for name in names:
            rel = os.path.relpath(os.path.join(root, name), folder)
            if rel != RECORD:
                found.append(rel)
    return sorted(found)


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
