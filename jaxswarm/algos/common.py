"""What the deterministic actor-critic algorithms share (SMFMARL, its agent view, MFAC): the
state layout, the actor, the optimisers, TD3's target smoothing and the Polyak step."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxswarm import networks

ACTION_DIM = 2


@struct.dataclass
class ActorCriticState:
    """Parameters, Polyak targets and optimiser states; critics stacked on a leading axis."""

    actor: Any
    critic: Any
    actor_target: Any
    critic_target: Any
    actor_opt: Any
    critic_opt: Any


class DeterministicActor(NamedTuple):
    """μ_θ(o) = tanh(MLP(o)): graphdef, init(key) -> params, policy and act as in `Algorithm`."""

    graphdef: Any
    init: Callable[[chex.PRNGKey], Any]
    policy: Callable[[Any, chex.Array, chex.PRNGKey], chex.Array]
    act: Callable[[Any, chex.Array, chex.PRNGKey, chex.Array], chex.Array]


def deterministic_actor(
    obs_dim: int, hidden: Sequence[int], egocentric: bool
) -> DeterministicActor:
    def make(key: chex.PRNGKey) -> networks.Actor:
        rngs = networks.Rngs(key)
        return networks.Actor(obs_dim, hidden, ACTION_DIM, rngs=rngs, egocentric=egocentric)

    graphdef, _ = networks.split(make(jax.random.key(0)))

    def policy(params, obs: chex.Array, key: chex.PRNGKey) -> chex.Array:
        del key
        return jnp.tanh(networks.merge(graphdef, params)(obs))

    def act(params, obs: chex.Array, key: chex.PRNGKey, sigma: chex.Array) -> chex.Array:
        a = policy(params, obs, key)
        return jnp.clip(a + sigma * jax.random.normal(key, a.shape), -1.0, 1.0)

    return DeterministicActor(graphdef, lambda key: networks.split(make(key))[1], policy, act)


def adam(lr: float, grad_clip: float) -> optax.GradientTransformation:
    """Adam after a global-norm clip of the gradient."""
    return optax.chain(optax.clip_by_global_norm(grad_clip), optax.adam(lr))


def init_state(actor, critics: list, actor_tx, critic_tx) -> ActorCriticState:
    """Targets start equal to the networks; the critics are stacked on a leading axis."""
    critic = jax.tree.map(lambda *xs: jnp.stack(xs), *critics)
    return ActorCriticState(
        actor, critic, actor, critic, actor_tx.init(actor), critic_tx.init(critic)
    )


def smooth_targets(actions: chex.Array, key: chex.PRNGKey, noise: float) -> chex.Array:
    """TD3's target policy smoothing: Gaussian noise of std `noise` clipped at 2.5 std (a no-op
    for noise 0)."""
    if noise <= 0:
        return actions
    eps = jnp.clip(noise * jax.random.normal(key, actions.shape), -2.5 * noise, 2.5 * noise)
    return jnp.clip(actions + eps, -1.0, 1.0)


def apply(tx, grads, opt_state, params) -> tuple[Any, Any]:
    """One optimiser step: (new params, new optimiser state)."""
    updates, opt_state = tx.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state


def advance(
    state: ActorCriticState, actor, critic, actor_opt, critic_opt, tau: float
) -> ActorCriticState:
    """The next state: new networks and optimiser states, targets moved by Polyak averaging."""
    polyak = lambda new, old: optax.incremental_update(new, old, tau)
    return ActorCriticState(
        actor=actor,
        critic=critic,
        actor_target=polyak(actor, state.actor_target),
        critic_target=polyak(critic, state.critic_target),
        actor_opt=actor_opt,
        critic_opt=critic_opt,
    )


def team_mean(actions: chex.Array, alive: chex.Array) -> tuple[chex.Array, chex.Array]:
    """(ā f32[..., d], N_alive f32[...]): the mean action of the alive agents."""
    count = jnp.sum(alive, axis=-1).astype(actions.dtype)
    total = jnp.sum(jnp.where(alive[..., None], actions, 0.0), axis=-2)
    return total / jnp.maximum(count, 1.0)[..., None], count
