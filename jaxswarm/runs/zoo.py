"""Trained policies as single files: a run's output policy, its config and its final evaluation
in one NumPy `.npz` of a few tens of KiB, usable wherever a run directory is (`load_policy`,
`jaxswarm tournament`).

    jaxswarm export runs/mfac-seed2 --out mfac-seed2.npz
    policy, params = jaxswarm.load_policy("mfac-seed2.npz")
    policy, params = jaxswarm.load_policy("zoo:mfac-seed2")  # a policy shipped in the package

The package ships the output policies of the runs in docs/benchmarks.md under
`jaxswarm/zoo/` (`shipped()` lists their names). A file holds one seed's policy: the run's
config.json as written, the index of the seed in the run, the run's final.json, and the
policy's arrays with their tree paths, which loading checks against the network that the
config builds.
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
    """The file of "zoo:NAME" or of a path; FileNotFoundError naming what is missing."""
    if source.startswith(PREFIX):
        name = source[len(PREFIX) :]
        path = os.path.join(ZOO, name + SUFFIX)
        if not os.path.isfile(path):
            raise FileNotFoundError(
                f"no shipped policy {name!r} (jaxswarm.runs.zoo.shipped() lists them)"
            )
        return path
    if not os.path.isfile(source):
        raise FileNotFoundError(f"no policy file {source}")
    return source


def label(source: str) -> str:
    """A run directory as it is, a policy file without .npz, "zoo:NAME" as zoo/NAME: what a
    tournament names the entrant by (its last part, or more where they clash)."""
    if source.startswith(PREFIX):
        return os.path.join("zoo", source[len(PREFIX) :])
    return source[: -len(SUFFIX)] if source.endswith(SUFFIX) else source


def _paths(tree: Any) -> list[str]:
    return [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]


def export_policy(run_dir: str, out: str, seed_index: int = 0) -> str:
    """Writes the output policy of seed `seed_index` of the run directory `run_dir` to the file
    `out` (.npz) and returns `out`. The file appears whole or not at all."""
    from jaxswarm.runs.load import load_policy

    if not out.endswith(SUFFIX):
        raise ValueError(f"a policy file ends in {SUFFIX}, got {out}")
    run = RunDir(run_dir)
    meta = {
        "format": FORMAT,
        "config": run.read_config_dict(),
        "seed_index": seed_index,
        "final": run.read_final(),
    }
    _, params = load_policy(run_dir, seed_index)
    leaves = jax.tree.leaves(params)
    arrays = {f"leaf{i}": np.asarray(x) for i, x in enumerate(leaves)}
    arrays["paths"] = np.array(_paths(params))
    arrays["meta"] = np.array(json.dumps(meta))
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    partial = out + ".partial"
    with open(partial, "wb") as f:
        f.write(buffer.getvalue())
    os.replace(partial, out)
    return out


def read_meta(source: str) -> dict[str, Any]:
    """The file's {"format", "config" (config.json as the run wrote it), "seed_index", "final"
    (the run's final.json, or None)}; ValueError naming the file when it is no policy file.
    The file holds plain arrays and JSON text: np.load refuses pickled objects."""
    path = path_of(source)
    try:
        with np.load(path) as data:
            meta = json.loads(str(data["meta"]))
    except (OSError, ValueError, KeyError, EOFError):
        raise ValueError(
            f"{path} is not a jaxswarm policy file (jaxswarm export writes them)"
        ) from None
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path}: policy file format {meta.get('format')}, expected {FORMAT}")
    return meta


def read_config(source: str) -> TrainConfig:
    """The `TrainConfig` of the run the policy file came from."""
    return config_from_dict(read_meta(source)["config"])


def load_policy_file(source: str):
    """(policy_fn, params) of a policy file, as `jaxswarm.load_policy` gives them for a run
    directory; ValueError when its arrays do not fit the network its config builds."""
    from jaxswarm.training.train import make_train

    path = path_of(source)
    config = read_config(path)
    algo = make_train(config).algo
    like = jax.eval_shape(lambda: algo.policy_params(algo.init(jax.random.key(0))))
    with np.load(path) as data:
        paths = [str(p) for p in data["paths"]]
        leaves = [data[f"leaf{i}"] for i in range(len(paths))]
    expected = jax.tree.leaves(like)
    if paths != _paths(like) or [x.shape for x in leaves] != [x.shape for x in expected]:
        raise ValueError(f"{path}: its arrays do not fit the {config.algo} policy of its config")
    treedef = jax.tree.structure(like)
    params = jax.tree.unflatten(treedef, [jax.numpy.asarray(x) for x in leaves])
    return algo.policy, params
