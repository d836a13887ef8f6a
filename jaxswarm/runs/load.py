"""Trained policies and learners from run directories: `load_policy("runs/train")` gives the
run's output policy (or a policy file's, `jaxswarm.runs.zoo`), `load_learner` its critics too,
`load_run_state` the whole checkpoint.
"""

from __future__ import annotations

from typing import Any

import jax

from jaxswarm.runs import zoo
from jaxswarm.runs.programs import RunState, make_init
from jaxswarm.runs.rundir import RunDir
from jaxswarm.training.config import TrainConfig
from jaxswarm.training.train import Trainer, make_train


def load_trainer(run_dir: str, seed_index: int = 0) -> tuple[TrainConfig, Trainer]:
    """(config, trainer) of a training run directory, with `seed_index` checked."""
    config = RunDir(run_dir).read_config()
    if not 0 <= seed_index < config.num_seeds:
        raise ValueError(f"seed_index must be in [0, {config.num_seeds}), got {seed_index}")
    return config, make_train(config)


def load_policy(run_dir: str, seed_index: int = 0):
    """(policy_fn, params) of the output policy of a training run directory (its last
    checkpoint's), or of a policy file (`jaxswarm.runs.zoo`: "zoo:NAME" for one shipped in
    the package, or a path ending in .npz).

    policy_fn(params, obs f32[n_team, obs_dim], key) -> actions f32[n_team, 2], the greedy
    policy, in the same form as the reference policies of `jaxswarm.evaluation.policies`. A
    run over several seeds holds one policy per seed: `seed_index` picks one (a policy file
    holds one).
    """
    if zoo.is_policy_file(run_dir):
        if seed_index:
            raise ValueError(f"{run_dir} holds one policy: seed_index must be 0")
        return zoo.load_policy_file(run_dir)
    config, trainer = load_trainer(run_dir, seed_index)
    return trainer.algo.policy, _output_policy(run_dir, config, trainer, seed_index)


def load_run_state(run_dir: str) -> tuple[Trainer, int, RunState]:
    """(trainer, chunk, state) of the last checkpoint of a run directory: the whole
    `RunState` of every seed (replay buffer and kept candidates included)."""
    config, trainer = load_trainer(run_dir)
    return (trainer, *_run_state(run_dir, config, trainer))


def load_learner(run_dir: str, seed_index: int = 0):
    """(trainer, algo_state, policy_params) of one seed of a run directory: the learner's
    whole algorithm state (critics included) at the last checkpoint, e.g. for
    `jaxswarm.analysis.credit`, and the run's output policy as `load_policy` reads it. Reads
    the whole run state, replay buffer included."""
    config, trainer = load_trainer(run_dir, seed_index)
    _, state = _run_state(run_dir, config, trainer)
    policy = _output_policy(run_dir, config, trainer, seed_index)
    return trainer, jax.tree.map(lambda x: x[seed_index], state.train.algo), policy


def _run_state(run_dir: str, config: TrainConfig, trainer: Trainer) -> tuple[int, RunState]:
    keys = jax.random.split(jax.random.key(0), config.num_seeds)
    return _restore(run_dir, config, "state", jax.eval_shape(make_init(trainer), keys))


def _output_policy(run_dir: str, config: TrainConfig, trainer: Trainer, seed_index: int) -> Any:
    like = jax.eval_shape(
        lambda: jax.vmap(lambda k: trainer.algo.policy_params(trainer.algo.init(k)))(
            jax.random.split(jax.random.key(0), config.num_seeds)
        )
    )
    params = _restore(run_dir, config, "policy", like)[1]
    return jax.tree.map(lambda x: x[seed_index], params)


def _restore(run_dir: str, config: TrainConfig, item: str, like: Any) -> tuple[int, Any]:
    ckpt = RunDir(run_dir).checkpointer(config=config)  # checks the run's identity
    try:
        if item == "policy":
            return None, ckpt.restore_policy(like)
        return ckpt.restore(like)
    finally:
        ckpt.close()
