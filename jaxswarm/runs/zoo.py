"""Trained policies as single files: a run's output policy, its config and its final evaluation
in one NumPy `.npz` of a few tens of KiB, which `load_policy` and `jaxswarm tournament` take
where they take a run directory.

    jaxswarm export runs/mfac-seed2 --out mfac-seed2.npz
    policy, params = jaxswarm.load_policy("mfac-seed2.npz")
    policy, params = jaxswarm.load_policy("zoo:mfac-seed2")  # a policy shipped in the package

The package ships the output policies of the runs in docs/benchmarks.md under
`jaxswarm/zoo/` (`shipped()` lists their names). A file holds one seed's policy: the run's
config.json as written, the index of the seed in the run, the run's final.json (every seed's
figures, as the run wrote it), and the policy's arrays with their tree paths, shapes and
dtypes, which loading checks against the network that the config builds.
"""

from __future__ import annotations

import io
import json
import os
from typing import Any

import jax
import numpy as np

from jaxswarm.runs.rundir import RunDir
from jaxswarm.training.config import TrainConfig, config_from_dict

ZOO = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "zoo")
PREFIX, SUFFIX = "zoo:", ".npz"
FORMAT = 1


def is_policy_file(source: str) -> bool:
    """Whether `source` names a policy file ("zoo:NAME" or a path ending in .npz) rather than
    a run directory."""
    return source.startswith(PREFIX) or source.endswith(SUFFIX)


def shipped() -> list[str]:
    """The names of the policies shipped in the package ("zoo:NAME")."""
    if not os.path.isdir(ZOO):
        return []
    return sorted(f[: -len(SUFFIX)] for f in os.listdir(ZOO) if f.endswith(SUFFIX))


def path_of(source: str) -> str:
    """The file of "zoo:NAME" (a shipped policy) or of a path; FileNotFoundError naming what
    is missing."""
    if source.startswith(PREFIX):
        name = source[len(PREFIX) :]
        if name not in shipped():
            raise FileNotFoundError(
                f"no shipped policy {name!r}; the package ships {', '.join(shipped())}"
            )
        return os.path.join(ZOO, name + SUFFIX)
    if not os.path.isfile(source):
        raise FileNotFoundError(f"no policy file {source}")
    return source


def label(source: str) -> str:
    """A run directory as it is, a policy file without .npz, "zoo:NAME" as zoo/NAME: what a
    tournament names the entrant by (its last part, or more where they clash)."""
    if source.startswith(PREFIX):
        return os.path.join("zoo", source[len(PREFIX) :])
    return source[: -len(SUFFIX)] if source.endswith(SUFFIX) else source


def default_name(run_dir: str, seed_index: int, config: TrainConfig) -> str:
    """The run directory's name, .npz (with -seedS for a seed of a run of several)."""
    name = os.path.basename(os.path.normpath(run_dir))
    if config.num_seeds > 1:
        name += f"-seed{config.seed + seed_index}"
    return name + SUFFIX


def _layout(tree: Any) -> list[str]:
    """ "path: dtype[shape]" of every leaf, the path without flax's trailing .value."""
    flat = jax.tree_util.tree_flatten_with_path(tree)[0]
    paths = [jax.tree_util.keystr(p).removesuffix(".value") for p, _ in flat]
    return [f"{p}: {x.dtype}{list(x.shape)}" for p, (_, x) in zip(paths, flat)]


def export_policy(run_dir: str, out: str, seed_index: int = 0, overwrite: bool = False) -> str:
    """Writes the output policy of seed `seed_index` of the run directory `run_dir` to the file
    `out` (.npz) and returns `out`; FileExistsError where `out` exists, unless `overwrite`.
    The file appears whole or not at all."""
    from jaxswarm.runs.load import load_policy

    if not out.endswith(SUFFIX):
        raise ValueError(f"a policy file ends in {SUFFIX}, got {out}")
    if os.path.exists(out) and not overwrite:
        raise FileExistsError(f"{out} exists: pass --overwrite to replace it, or another --out")
    run = RunDir(run_dir)
    meta = {
        "format": FORMAT,
        "config": run.read_config_dict(),
        "seed_index": seed_index,
        "final": run.read_final(),
    }
    _, params = load_policy(run_dir, seed_index)
    arrays = {f"leaf{i}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(params))}
    arrays["layout"] = np.array(_layout(params))
    arrays["meta"] = np.array(json.dumps(meta))
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    partial = f"{out}.{os.getpid()}.partial"
    try:
        with open(partial, "wb") as f:
            f.write(buffer.getvalue())
            f.flush()
            os.fsync(f.fileno())
        os.replace(partial, out)
    finally:
        if os.path.exists(partial):
            os.remove(partial)
    return out


def _read(path: str) -> tuple[dict[str, Any], list[str], list[np.ndarray]]:
    """(meta, layout, leaves) of a policy file; ValueError naming it when it is none (np.load
    refuses pickled objects: the file holds plain arrays and JSON text)."""
    try:
        with np.load(path) as data:
            meta = json.loads(str(data["meta"]))
            layout = [str(x) for x in data["layout"]]
            leaves = [data[f"leaf{i}"] for i in range(len(layout))]
        if not isinstance(meta, dict):
            raise ValueError("meta is not an object")
    except Exception:  # a truncated zip, another kind of file, missing entries
        raise ValueError(
            f"{path} is not a jaxswarm policy file (jaxswarm export writes them)"
        ) from None
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path}: policy file format {meta.get('format')}, expected {FORMAT}")
    return meta, layout, leaves


def read_meta(source: str) -> dict[str, Any]:
    """The file's {"format", "config" (config.json as the run wrote it), "seed_index", "final"
    (the run's final.json, every seed's figures, or None)}; ValueError naming the file when it
    is no policy file."""
    return _read(path_of(source))[0]


def read_config(source: str) -> TrainConfig:
    """The `TrainConfig` of the run the policy file came from."""
    return config_from_dict(read_meta(source)["config"])


def load_policy_file(source: str):
    """(policy_fn, params) of a policy file, as `jaxswarm.load_policy` gives them for a run
    directory; ValueError when its arrays do not fit the network its config builds (their
    paths, dtypes and shapes)."""
    from jaxswarm.training.train import make_train

    path = path_of(source)
    meta, layout, leaves = _read(path)
    config = config_from_dict(meta["config"])
    algo = make_train(config).algo
    like = jax.eval_shape(lambda: algo.policy_params(algo.init(jax.random.key(0))))
    expected = _layout(like)
    if (
        layout != expected
        or len(leaves) != len(expected)
        or _layout(leaves_like(like, leaves)) != expected
    ):
        raise ValueError(f"{path}: its arrays do not fit the {config.algo} policy of its config")
    return algo.policy, leaves_like(like, [jax.numpy.asarray(x) for x in leaves])


def leaves_like(like: Any, leaves: list) -> Any:
    """`leaves` in the tree structure of `like`."""
    return jax.tree.unflatten(jax.tree.structure(like), leaves)
