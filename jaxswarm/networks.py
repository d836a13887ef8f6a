"""Flax NNX networks (SPEC §2.2): the actor and the Shapley mean-field critic v(s, m, c).

The learning code follows the NNX pattern of splitting once: `nnx.split(module)` gives a static
graph definition and a parameter pytree; jitted code passes the pytree through `lax.scan` and
`vmap` and calls `nnx.merge(graphdef, params)` where it needs the module.
"""

from __future__ import annotations

from collections.abc import Sequence

import chex
import jax
import jax.numpy as jnp
from flax import nnx

__all__ = ["MLP", "Actor", "MeanFieldCritic", "Rngs", "split", "merge"]

Rngs = nnx.Rngs


class MLP(nnx.Module):
    """Dense layers with ReLU between them (none after the last)."""

    def __init__(self, sizes: Sequence[int], *, rngs: nnx.Rngs, final_scale: float = 1.0):
        self.layers = nnx.List([nnx.Linear(a, b, rngs=rngs) for a, b in zip(sizes[:-1], sizes[1:])])
        if final_scale != 1.0:
            last = self.layers[-1]
            last.kernel.value = last.kernel.value * final_scale

    def __call__(self, x: chex.Array) -> chex.Array:
        for layer in self.layers[:-1]:
            x = jax.nn.relu(layer(x))
        return self.layers[-1](x)


class Actor(nnx.Module):
    """μ_θ(o_i): f32[..., obs_dim] -> pre-tanh f32[..., action_dim]; the action is tanh of it.

    One network for every agent of a camp (and for both camps in self-play).
    """

    def __init__(self, obs_dim: int, hidden: Sequence[int], action_dim: int, *, rngs: nnx.Rngs):
        # A small last layer starts the policy near a = 0 (straight and level at mid speed).
        self.mlp = MLP([obs_dim, *hidden, action_dim], rngs=rngs, final_scale=0.1)

    def __call__(self, obs: chex.Array) -> chex.Array:
        return self.mlp(obs)


class MeanFieldCritic(nnx.Module):
    """v_φ(s, m, c): an encoder of the team-centric global state, then a head on [h, m, c].

    The head's first layer is one dense layer on the concatenation [h, m, c], written as the
    sum of its h part and its (m, c) part, so that `encode(s)` runs once per state and `head`
    costs only O(head_width) per coalition (a critic evaluates 2·K·N coalitions per state;
    on a CPU the head's activations, not the encoder, set the cost of an update).

    Shapes: s f32[..., state_dim] -> z f32[..., H]; head(z f32[..., H], m f32[..., item_dim],
    c f32[...]) -> f32[...]; z broadcasts against the coalition axes.
    """

    def __init__(
        self,
        state_dim: int,
        hidden: Sequence[int],
        head_width: int,
        action_dim: int,
        *,
        rngs: nnx.Rngs,
        obs_dim: int = 0,
        embed_dim: int = 0,
        embed_hidden: int = 64,
    ):
        # embed_dim 0: a coalition's mean field is the mean of its actions (eq. 13). Otherwise
        # it is the mean of learned embeddings φ(o_j, a_j) f32[embed_dim] of its members.
        self.embed = (
            MLP([obs_dim + action_dim, embed_hidden, embed_dim], rngs=rngs) if embed_dim else None
        )
        item_dim = embed_dim or action_dim
        self.encoder = MLP([state_dim, *hidden], rngs=rngs)
        self.head_h = nnx.Linear(hidden[-1], head_width, rngs=rngs)
        self.head_mc = nnx.Linear(item_dim + 1, head_width, use_bias=False, rngs=rngs)
        self.out = nnx.Linear(head_width, 1, rngs=rngs)

    def items(self, obs: chex.Array, actions: chex.Array) -> chex.Array:
        """What a coalition averages: actions f32[..., d], or φ(o, a) with an embedding."""
        if self.embed is None:
            return actions
        return jnp.tanh(self.embed(jnp.concatenate([obs, actions], axis=-1)))

    def encode(self, state: chex.Array) -> chex.Array:
        return self.head_h(jax.nn.relu(self.encoder(state)))

    def head(self, z: chex.Array, mean: chex.Array, frac: chex.Array) -> chex.Array:
        mc = jnp.concatenate([mean, frac[..., None]], axis=-1)
        return self.out(jax.nn.relu(z + self.head_mc(mc)))[..., 0]

    def __call__(self, state: chex.Array, mean: chex.Array, frac: chex.Array) -> chex.Array:
        return self.head(self.encode(state), mean, frac)


def split(module: nnx.Module):
    """(graphdef, params): the static structure and the parameter pytree of a module."""
    return nnx.split(module)


def merge(graphdef, params) -> nnx.Module:
    return nnx.merge(graphdef, params)
