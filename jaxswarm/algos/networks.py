"""Flax NNX networks (docs/model.md §2.2): the actor and the Shapley mean-field critic v(s, m, c).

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

from jaxswarm.env.observation import body_frame, body_frame_dim

__all__ = [
    "MLP",
    "NormMLP",
    "Actor",
    "MeanFieldCritic",
    "MemberCritic",
    "MarginalCritic",
    "QMixer",
    "Rngs",
    "obs_features",
    "with_clock",
    "split",
    "merge",
]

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


def with_clock(x: chex.Array, clock: chex.Array) -> chex.Array:
    """x f32[..., d] with the episode clock f32[p] (a prefix of x's leading axes, e.g. [B]
    against [B, N, d]) appended as its last feature: f32[..., d + 1]."""
    clock = clock.reshape(clock.shape + (1,) * (x.ndim - clock.ndim))
    return jnp.concatenate([x, jnp.broadcast_to(clock, x.shape[:-1] + (1,))], axis=-1)


class NormMLP(nnx.Module):
    """The MAPPO authors' MLP (marlbenchmark/on-policy `MLPBase`): a LayerNorm of the input,
    then for each hidden width a dense layer, ReLU and a LayerNorm, then a dense output layer;
    orthogonal weights (gain √2 for the hidden layers, `out_gain` for the output), zero
    biases."""

    def __init__(self, sizes: Sequence[int], *, rngs: nnx.Rngs, out_gain: float = 1.0):
        ortho = nnx.initializers.orthogonal
        hidden = nnx.initializers.orthogonal(scale=jnp.sqrt(2.0))
        self.norm_in = nnx.LayerNorm(sizes[0], epsilon=1e-5, rngs=rngs)
        pairs = list(zip(sizes[:-2], sizes[1:-1]))
        self.layers = nnx.List([nnx.Linear(a, b, kernel_init=hidden, rngs=rngs) for a, b in pairs])
        self.norms = nnx.List([nnx.LayerNorm(b, epsilon=1e-5, rngs=rngs) for _, b in pairs])
        self.out = nnx.Linear(sizes[-2], sizes[-1], kernel_init=ortho(scale=out_gain), rngs=rngs)

    def __call__(self, x: chex.Array) -> chex.Array:
        x = self.norm_in(x)
        for layer, norm in zip(self.layers, self.norms):
            x = norm(jax.nn.relu(layer(x)))
        return self.out(x)


def obs_features(obs_dim: int, egocentric: bool):
    """(features, width): what a network reads of an observation f32[..., obs_dim], the
    observation itself or with `egocentric` `observation.body_frame` of it, and its width."""
    if egocentric:
        return body_frame, body_frame_dim(obs_dim)
    return (lambda obs: obs), obs_dim


class Actor(nnx.Module):
    """μ_θ(o_i): f32[..., obs_dim] -> pre-tanh f32[..., action_dim]; the action is tanh of it.

    One network for every agent of a camp (and for both camps in self-play).
    """

    def __init__(
        self,
        obs_dim: int,
        hidden: Sequence[int],
        action_dim: int,
        *,
        rngs: nnx.Rngs,
        egocentric: bool = False,
    ):
        # A small last layer starts the policy near a = 0 (straight and level at mid speed).
        self.egocentric = egocentric
        width = body_frame_dim(obs_dim) if egocentric else obs_dim
        self.mlp = MLP([width, *hidden, action_dim], rngs=rngs, final_scale=0.1)

    def __call__(self, obs: chex.Array) -> chex.Array:
        return self.mlp(body_frame(obs) if self.egocentric else obs)


class MeanFieldCritic(nnx.Module):
    """v_φ(s, τ, m, c): an encoder of the team-centric global state with the episode clock
    (its input [s, τ], `with_clock`), then a head on [h, m, c].

    The head's first layer is one dense layer on the concatenation [h, m, c], written as the
    sum of its h part and its (m, c) part, so that `encode(s)` runs once per state and `head`
    costs only O(head_width) per coalition (a critic evaluates 2·K·N coalitions per state;
    on a CPU the head's activations, not the encoder, set the cost of an update).

    Shapes: [s, τ] f32[..., state_dim + 1] -> z f32[..., H]; head(z f32[..., H], m
    f32[..., item_dim], c f32[...]) -> f32[...]; z broadcasts against the coalition axes.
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
        egocentric: bool = False,
    ):
        # embed_dim 0: a coalition's mean field is the mean of its actions (eq. 13). Otherwise
        # it is the mean of learned embeddings φ(o_j, a_j) f32[embed_dim] of its members
        # (of body_frame(o_j) with `egocentric`).
        self.egocentric = egocentric
        width = (body_frame_dim(obs_dim) if egocentric else obs_dim) + action_dim
        self.embed = MLP([width, embed_hidden, embed_dim], rngs=rngs) if embed_dim else None
        item_dim = embed_dim or action_dim
        self.encoder = MLP([state_dim, *hidden], rngs=rngs)
        self.head_h = nnx.Linear(hidden[-1], head_width, rngs=rngs)
        self.head_mc = nnx.Linear(item_dim + 1, head_width, use_bias=False, rngs=rngs)
        self.out = nnx.Linear(head_width, 1, rngs=rngs)

    def items(self, obs: chex.Array, actions: chex.Array) -> chex.Array:
        """What a coalition averages: actions f32[..., d], or φ(o, a) with an embedding."""
        if self.embed is None:
            return actions
        obs = body_frame(obs) if self.egocentric else obs
        return jnp.tanh(self.embed(jnp.concatenate([obs, actions], axis=-1)))

    def encode(self, state: chex.Array) -> chex.Array:
        return self.head_h(jax.nn.relu(self.encoder(state)))

    def head(self, z: chex.Array, mean: chex.Array, frac: chex.Array) -> chex.Array:
        mc = jnp.concatenate([mean, frac[..., None]], axis=-1)
        return self.out(jax.nn.relu(z + self.head_mc(mc)))[..., 0]

    def __call__(self, state: chex.Array, mean: chex.Array, frac: chex.Array) -> chex.Array:
        return self.head(self.encode(state), mean, frac)


class MemberCritic(nnx.Module):
    """A coalition member's own value q(o_j, a_j, m, c) = out(relu(P(o_j, a_j, τ) + M(m, c))),
    m the coalition's mean action f32[action_dim], c its size fraction and τ the episode clock
    (the agent-view critic of `jaxswarm.algos.smfmarl_agent`). P runs once per agent, the
    linear M once per coalition, so a (coalition, member) pair costs O(head_width)."""

    def __init__(
        self,
        obs_dim: int,
        hidden: Sequence[int],
        head_width: int,
        action_dim: int = 2,
        *,
        rngs: nnx.Rngs,
        egocentric: bool = False,
    ):
        self.egocentric = egocentric
        width = body_frame_dim(obs_dim) if egocentric else obs_dim
        self.member = MLP([width + action_dim + 1, *hidden, head_width], rngs=rngs)
        self.field = nnx.Linear(action_dim + 1, head_width, use_bias=False, rngs=rngs)
        self.out = nnx.Linear(head_width, 1, rngs=rngs)

    def members(self, obs: chex.Array, actions: chex.Array, clock: chex.Array) -> chex.Array:
        """P f32[..., head_width] of each agent's observation and action f32[..., N, ·] at
        the clock f32[...]."""
        obs = body_frame(obs) if self.egocentric else obs
        return self.member(with_clock(jnp.concatenate([obs, actions], axis=-1), clock))

    def field_term(self, mean: chex.Array, frac: chex.Array) -> chex.Array:
        return self.field(jnp.concatenate([mean, frac[..., None]], axis=-1))

    def q(self, p: chex.Array, f: chex.Array) -> chex.Array:
        return self.out(jax.nn.relu(p + f))[..., 0]


class MarginalCritic(nnx.Module):
    """SQDDPG's approximate marginal contribution Φ̂(o_1..o_N, τ, a_C, i) (Wang et al. 2020):
    an MLP on the team's observations, the episode clock, the joint action masked to the
    coalition C ∪ {i} in agent-id slots (zeros outside it) with one membership flag a slot (a
    zero is a real continuous action here), and one-hot i (one network for every agent).

    Its first layer is written as the sum of its observations part, `encode` once per state,
    and its (joint action, membership, id) part once per (coalition, agent); the input, and
    the cost per coalition, grow with the team.

    Shapes: team f32[..., N·obs_width + 1] -> z f32[..., hidden[0]]; contribution(z, joint
    f32[..., N, action_dim], members f32[..., N], agent f32[..., N]) -> f32[...]; z broadcasts
    against the coalition axes.
    """

    def __init__(
        self,
        team_dim: int,
        team_size: int,
        hidden: Sequence[int],
        action_dim: int,
        *,
        rngs: nnx.Rngs,
    ):
        self.state_in = nnx.Linear(team_dim, hidden[0], rngs=rngs)
        joint_dim = team_size * (action_dim + 2)
        self.joint_in = nnx.Linear(joint_dim, hidden[0], use_bias=False, rngs=rngs)
        self.rest = MLP([*hidden, 1], rngs=rngs)

    def encode(self, team: chex.Array) -> chex.Array:
        return self.state_in(team)

    def contribution(
        self, z: chex.Array, joint: chex.Array, members: chex.Array, agent: chex.Array
    ) -> chex.Array:
        joint = joint.reshape(joint.shape[:-2] + (-1,))
        lead = joint.shape[:-1]
        members = jnp.broadcast_to(members, lead + members.shape[-1:])
        agent = jnp.broadcast_to(agent, lead + agent.shape[-1:])
        x = jnp.concatenate([joint, members, agent], axis=-1)
        return self.rest(jax.nn.relu(z + self.joint_in(x)))[..., 0]


class QMixer(nnx.Module):
    """QMIX's mixing network (Rashid et al. 2018): Q_tot = w₂ᵀ elu(W₁ᵀ q + b₁) + b₂(s), the
    weights W₁ f32[N, E] and w₂ f32[E] the absolute values of hypernetworks on the global state
    s, so that ∂Q_tot/∂q_i ≥ 0 for every state.

    Shapes: q f32[..., N], s f32[..., state_dim] -> Q_tot f32[...].
    """

    def __init__(
        self, state_dim: int, team_size: int, embed: int, hyper_hidden: int, *, rngs: nnx.Rngs
    ):
        self.n, self.embed = team_size, embed
        self.w1 = MLP([state_dim, hyper_hidden, team_size * embed], rngs=rngs)
        self.b1 = nnx.Linear(state_dim, embed, rngs=rngs)
        self.w2 = MLP([state_dim, hyper_hidden, embed], rngs=rngs)
        self.b2 = MLP([state_dim, embed, 1], rngs=rngs)

    def __call__(self, q: chex.Array, state: chex.Array) -> chex.Array:
        w1 = jnp.abs(self.w1(state)).reshape(state.shape[:-1] + (self.n, self.embed))
        hidden = jax.nn.elu(jnp.einsum("...n,...ne->...e", q, w1) + self.b1(state))
        return jnp.sum(hidden * jnp.abs(self.w2(state)), -1) + self.b2(state)[..., 0]


def split(module: nnx.Module):
    """(graphdef, params): the static structure and the parameter pytree of a module."""
    return nnx.split(module)


def merge(graphdef, params) -> nnx.Module:
    return nnx.merge(graphdef, params)
