"""The discrete action grid of the value-based baselines (QMIX, MFQ) and COMA's policy, and
what they share.

Nine actions, the grid {−1, 0, 1}² of the env's two continuous controls (roll command, speed
command): index 3·(a₀ + 1) + (a₁ + 1), so index 4 is (0, 0), straight and level at mid speed.
A discrete policy returns the grid's continuous actions, so it plays every other policy,
discrete or continuous, and the env, replay buffer and evaluation see one action format.
The buffer's actions map back to their grid index by rounding; uniform warm-up actions of a
discrete algorithm are drawn on the grid (`random_act`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from jaxswarm.algos.base import AlgorithmConfig

NUM_ACTIONS = 9
# [9, 2]; NumPy, so that importing jaxswarm starts no JAX backend (`sharding.initialize`)
GRID = np.array([(x, y) for x in (-1.0, 0.0, 1.0) for y in (-1.0, 0.0, 1.0)], np.float32)


def to_action(index: chex.Array) -> chex.Array:
    """f32[..., 2]: the grid action of each index i32[...]."""
    return jnp.asarray(GRID)[index]


def to_index(actions: chex.Array) -> chex.Array:
    """i32[...]: the index of the grid point nearest each action f32[..., 2]."""
    cell = jnp.round(jnp.clip(actions, -1.0, 1.0)).astype(jnp.int32) + 1
    return 3 * cell[..., 0] + cell[..., 1]


def random_act(key: chex.PRNGKey, shape: tuple[int, ...]) -> chex.Array:
    """f32[*shape, 2]: uniform random grid actions."""
    return to_action(jax.random.randint(key, shape, 0, NUM_ACTIONS))


def epsilon_greedy(key: chex.PRNGKey, q: chex.Array, epsilon: chex.Array) -> chex.Array:
    """i32[...]: argmax of q f32[..., 9], replaced by a uniform action with probability ε."""
    key_coin, key_random = jax.random.split(key)
    greedy = jnp.argmax(q, axis=-1)
    uniform = jax.random.randint(key_random, greedy.shape, 0, NUM_ACTIONS)
    return jnp.where(jax.random.uniform(key_coin, greedy.shape) < epsilon, uniform, greedy)


@dataclasses.dataclass(frozen=True)
class ValueConfig(AlgorithmConfig):
    """Hyper-parameters the value-based baselines share (γ as the actor-critics').

    Attributes:
        gamma: discount.
        tau: Polyak rate of the target networks.
        lr: Adam learning rate.
        grad_clip: global-norm clip of each update's gradient.
        hidden: widths of the agent network's hidden layers.
        egocentric: the agent network reads `networks.body_frame(o)`.
    """

    gamma: float = 0.95
    tau: float = 0.005
    lr: float = 5e-4
    grad_clip: float = 10.0
    hidden: tuple[int, ...] = (64, 64)
    egocentric: bool = True

    def shared_checks(self) -> list[tuple[bool, str]]:
        """The (ok, message) checks of these fields, for a subclass's `check_config`."""
        return [
            (0.0 <= self.gamma < 1.0, "gamma must be in [0, 1)"),
            (0.0 < self.tau <= 1.0, "tau must be in (0, 1]"),
            (self.lr > 0, "lr must be > 0"),
            (self.grad_clip > 0, "grad_clip must be > 0"),
            (min(self.hidden, default=0) >= 1, "hidden must be positive widths"),
        ]


@struct.dataclass
class ValueState:
    """Parameters, their Polyak targets and the optimiser state of a value-based algorithm."""

    params: Any
    target: Any
    opt: Any


def init_state(params: Any, tx: optax.GradientTransformation) -> ValueState:
    """The target starts equal to the parameters."""
    return ValueState(params, params, tx.init(params))


def value_step(
    tx: optax.GradientTransformation,
    state: ValueState,
    loss_fn: Callable[[Any], tuple[chex.Array, Any]],
    tau: float,
) -> tuple[ValueState, chex.Array, Any]:
    """One gradient step on `loss_fn(params) -> (loss, aux)` and a Polyak step of the target:
    (new state, loss, aux)."""
    (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params)
    updates, opt = tx.update(grads, state.opt, state.params)
    params = optax.apply_updates(state.params, updates)
    return ValueState(params, optax.incremental_update(params, state.target, tau), opt), loss, aux


def taken(q: chex.Array, index: chex.Array) -> chex.Array:
    """f32[...]: q f32[..., 9] at the actions index i32[...]."""
    return jnp.take_along_axis(q, index[..., None], axis=-1)[..., 0]
