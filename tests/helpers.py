"""Reusable test helpers: hand-placed states and deterministic params."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxswarm.env import EnvParams, EnvState


def make_state(pos, heading, speed=20.0, roll=0.0, alive=True, t=0) -> EnvState:
    """A state from per-UAV lists (scalars broadcast)."""
    pos = jnp.asarray(pos, jnp.float32)
    n = pos.shape[0]
    full = lambda v, dtype=jnp.float32: jnp.broadcast_to(jnp.asarray(v, dtype), (n,))
    return EnvState(
        pos=pos,
        heading=full(heading),
        roll=full(roll),
        speed=full(speed),
        alive=full(alive, bool),
        t=jnp.asarray(t, jnp.int32),
    )


def quiet_params(**overrides) -> EnvParams:
    """Default params without noise (deterministic motion), with overrides."""
    return EnvParams(noise_pos_std=0.0, noise_heading_std=0.0).replace(**overrides)


# compiler options for a long compiled loop: the suite compiles at LLVM level 0 (conftest.py),
# which compiles fastest but runs a loop of thousands of updates about three times slower
OPTIMISED = {"xla_backend_optimization_level": 1}

NEVER = 2.0  # catch_threshold above every uniform: locks never become catches
ALWAYS = 0.0  # catch_threshold at or below every uniform: every lock is a catch


def mirror(state: EnvState, n_red: int) -> EnvState:
    """Swaps the camps (equal sizes) and rotates the world by π: the game seen from the other
    side. Positions negate exactly; headings shift by π."""
    order = np.concatenate([np.arange(n_red, 2 * n_red), np.arange(n_red)])
    heading = state.heading[order] + jnp.pi
    heading = jnp.where(heading > jnp.pi, heading - 2 * jnp.pi, heading)
    return state.replace(
        pos=-state.pos[order],
        heading=heading,
        roll=state.roll[order],
        speed=state.speed[order],
        alive=state.alive[order],
    )


def swap_camps(x, n_red: int):
    """Reorders a per-agent array so that blue rows come first."""
    return jnp.concatenate([x[n_red:], x[:n_red]])


_JITTED: dict = {}


def jitted(env, method: str):
    """One jitted function per (env, method), shared by a test module's tests."""
    key = (id(env), method)
    if key not in _JITTED:
        import jax

        _JITTED[key] = (env, jax.jit(getattr(env, method)))
    return _JITTED[key][1]


def tiny_config(**changes):
    """A training run small enough to compile and run in seconds: 2v2, 4 envs, 96-step chunks
    (4 chunks), tiny networks; `changes` are dotted overrides ({"replay.prioritised": True})."""
    from jaxswarm.training.config import override
    from tests.tiny import TINY

    return override(TINY, changes) if changes else TINY


def numpy_dense(layer, x):
    """An nnx.Linear layer in numpy: x @ kernel (+ bias)."""
    y = x @ np.asarray(layer.kernel.value)
    return y if layer.bias is None else y + np.asarray(layer.bias.value)


def numpy_mlp(mlp, x):
    """`networks.MLP` in numpy from its weights: dense layers with ReLU between them."""
    *hidden, last = mlp.layers
    for layer in hidden:
        x = np.maximum(numpy_dense(layer, x), 0)
    return numpy_dense(last, x)


def make_run(path, algo, **changes):
    """A run directory as `jaxswarm train` leaves it, with an untrained policy: config.json and a
    checkpoint whose "policy" item is the algorithm's initial policy of each seed."""
    import jax

    from jaxswarm.runs import runner
    from jaxswarm.runs.rundir import RunDir
    from jaxswarm.training.train import make_train

    config = tiny_config(algo=algo, out=str(path), **changes)
    runner.open_run_dir(RunDir(str(path)), config)
    algo = make_train(config).algo
    keys = jax.random.split(jax.random.key(7), config.num_seeds)
    policy = jax.vmap(lambda k: algo.policy_params(algo.init(k)))(keys)
    ckpt = RunDir(str(path)).checkpointer(config=config)
    ckpt.save(1, {"step": jnp.zeros(1)}, policy)
    ckpt.wait()
    ckpt.close()
    return str(path)
