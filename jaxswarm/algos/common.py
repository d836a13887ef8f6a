"""What the deterministic actor-critic algorithms share (SMFMARL's two views, MFAC, MADDPG,
SQDDPG): the state layout, the actor, the optimisers, TD3's target smoothing, the update tail
(`update`: the critics' gradient step, the DDPG actor step, the Polyak step), the metrics, and
the joint actions of a centralised critic's actor terms; and the masked means every algorithm
takes over alive agents."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxswarm.algos import networks
from jaxswarm.algos.base import CRITIC_LOSS, Q_MEAN, TARGET_MEAN, Algorithm, AlgorithmConfig

ACTION_DIM = 2


@dataclasses.dataclass(frozen=True)
class ActorCriticConfig(AlgorithmConfig):
    """Hyper-parameters every deterministic actor-critic here shares. The defaults are the
    settings that learn the 15v15 game (docs/design.md, "Defaults"); the paper preset
    (`jaxswarm.training.presets.paper`) has docs/model.md §2.4's (γ 0.99, 256-256 networks, one
    critic, raw observations).

    Attributes:
        gamma: discount.
        tau: Polyak rate of the target networks.
        actor_lr: Adam learning rate of the actor.
        critic_lr: Adam learning rate of the critic.
        grad_clip: global-norm clip of each update's gradient.
        actor_hidden: widths of the actor's hidden layers.
        critic_hidden: widths of the critic's hidden layers (SMFMARL's team view: its state
            encoder).
        action_l2: weight of the L2 penalty on the actor's pre-tanh outputs.
        egocentric: the actor and the critic's per-agent input read `networks.body_frame(o)`:
            the observation plus each slot's offset and bearing in the UAV's own frame.
        num_critics: 1, or 2 for clipped double-Q targets (the minimum of two target critics,
            TD3); the actor follows the first critic.
        target_noise: std of the clipped (at 2.5 std) Gaussian noise on the target actor's
            actions (TD3's target policy smoothing); 0 disables.
        sigma_start: std of the Gaussian exploration noise on actions at the start of the
            run, annealed linearly...
        sigma_end: ...to this value at its end.
    """

    gamma: float = 0.95
    tau: float = 0.005
    actor_lr: float = 1e-4
    critic_lr: float = 5e-4
    grad_clip: float = 10.0
    actor_hidden: tuple[int, ...] = (64, 64)
    critic_hidden: tuple[int, ...] = (128, 128)
    action_l2: float = 1e-3
    egocentric: bool = True
    num_critics: int = 2
    target_noise: float = 0.2
    sigma_start: float = 0.2
    sigma_end: float = 0.05

    def shared_checks(self) -> list[tuple[bool, str]]:
        """The (ok, message) checks of these fields, for a subclass's `check_config`."""
        return [
            (0.0 <= self.gamma < 1.0, "gamma must be in [0, 1)"),
            (0.0 < self.tau <= 1.0, "tau must be in (0, 1]"),
            (self.actor_lr > 0, "actor_lr must be > 0"),
            (self.critic_lr > 0, "critic_lr must be > 0"),
            (self.grad_clip > 0, "grad_clip must be > 0"),
            (min(self.actor_hidden, default=0) >= 1, "actor_hidden must be positive widths"),
            (min(self.critic_hidden, default=0) >= 1, "critic_hidden must be positive widths"),
            (self.action_l2 >= 0, "action_l2 must be >= 0"),
            (self.num_critics in (1, 2), "num_critics must be 1 or 2"),
            (self.target_noise >= 0, "target_noise must be >= 0"),
            (self.sigma_start >= 0, "sigma_start must be >= 0"),
            (self.sigma_end >= 0, "sigma_end must be >= 0"),
        ]

    def sigma(self, progress: chex.Array) -> chex.Array:
        """Exploration noise std at `progress` in [0, 1] of the run."""
        return self.sigma_start + (self.sigma_end - self.sigma_start) * progress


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
    """μ_θ(o) = tanh(MLP(o)): graphdef, init(key) -> params, policy and act as in `Algorithm`
    (Gaussian noise of std `ActorCriticConfig.sigma(progress)`, clipped to [-1, 1])."""

    graphdef: Any
    init: Callable[[chex.PRNGKey], Any]
    policy: Callable[[Any, chex.Array, chex.PRNGKey], chex.Array]
    act: Callable[[Any, chex.Array, chex.PRNGKey, chex.Array], chex.Array]


def deterministic_actor(config: ActorCriticConfig, obs_dim: int) -> DeterministicActor:
    def make(key: chex.PRNGKey) -> networks.Actor:
        rngs = networks.Rngs(key)
        return networks.Actor(
            obs_dim, config.actor_hidden, ACTION_DIM, rngs=rngs, egocentric=config.egocentric
        )

    graphdef, _ = networks.split(make(jax.random.key(0)))

    def policy(params, obs: chex.Array, key: chex.PRNGKey) -> chex.Array:
        del key
        return jnp.tanh(networks.merge(graphdef, params)(obs))

    def act(params, obs: chex.Array, key: chex.PRNGKey, progress: chex.Array) -> chex.Array:
        a = policy(params, obs, key)
        return jnp.clip(a + config.sigma(progress) * jax.random.normal(key, a.shape), -1.0, 1.0)

    return DeterministicActor(graphdef, lambda key: networks.split(make(key))[1], policy, act)


class Parts(NamedTuple):
    """What every deterministic actor-critic here builds the same way: its actor, a function
    from a critic's params to the critic module (`networks.merge`), the (actor, critic)
    optimisers and init(key) -> ActorCriticState with `num_critics` critics."""

    actor: DeterministicActor
    merge: Callable[[Any], Any]
    txs: tuple[optax.GradientTransformation, optax.GradientTransformation]
    init: Callable[[chex.PRNGKey], ActorCriticState]


def parts(config: ActorCriticConfig, obs_dim: int, make_critic: Callable) -> Parts:
    """The `Parts` of an actor-critic whose critic is `make_critic(key) -> nnx.Module`."""
    actor = deterministic_actor(config, obs_dim)
    critic_def, _ = networks.split(make_critic(jax.random.key(0)))
    txs = optimisers(config)

    def init(key: chex.PRNGKey) -> ActorCriticState:
        key_actor, key_critic = jax.random.split(key)
        keys = jax.random.split(key_critic, config.num_critics)
        critics = [networks.split(make_critic(k))[1] for k in keys]
        return init_state(actor.init(key_actor), critics, *txs)

    return Parts(actor, lambda params: networks.merge(critic_def, params), txs, init)


def algorithm(parts: Parts, update: Callable, coalition_value=None) -> Algorithm:
    """The `Algorithm` of an actor-critic: its actor acts and plays, `update` learns."""
    actor = parts.actor
    return Algorithm(
        parts.init,
        actor.act,
        update,
        actor.policy,
        lambda state: state.actor,
        coalition_value=coalition_value,
    )


def adam(lr: float, grad_clip: float) -> optax.GradientTransformation:
    """Adam after a global-norm clip of the gradient."""
    return optax.chain(optax.clip_by_global_norm(grad_clip), optax.adam(lr))


def optimisers(config: ActorCriticConfig) -> tuple[optax.GradientTransformation, ...]:
    """(actor_tx, critic_tx) of a config's learning rates and clip."""
    return tuple(adam(lr, config.grad_clip) for lr in (config.actor_lr, config.critic_lr))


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


def actor_step(
    actor: DeterministicActor,
    tx,
    config: ActorCriticConfig,
    state: ActorCriticState,
    obs,
    objective_of: Callable[[chex.Array], chex.Array],
) -> tuple[Any, Any, chex.Array, chex.Array]:
    """The DDPG actor step every actor-critic here takes: ascend `objective_of(μ_θ(obs))` (the
    critic's value of the actions f32[B, N, d], an f32[]) with `action_l2` x mean(pre-tanh²).
    Returns (actor params, optimiser state, loss, objective)."""

    def loss(params):
        pre = networks.merge(actor.graphdef, params)(obs)
        objective = objective_of(jnp.tanh(pre))
        return -objective + config.action_l2 * jnp.mean(pre**2), objective

    (loss_a, objective), grads = jax.value_and_grad(loss, has_aux=True)(state.actor)
    params, opt_state = apply(tx, grads, state.actor_opt, state.actor)
    return params, opt_state, loss_a, objective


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


class Step(NamedTuple):
    """What an actor-critic update step computed: the critics' loss (summed over critics)
    and its aux, the actor's loss and its objective."""

    critic_loss: chex.Array
    critic_aux: Any
    actor_loss: chex.Array
    objective: chex.Array


def update(
    parts: Parts,
    config: ActorCriticConfig,
    state: ActorCriticState,
    obs: chex.Array,
    critic_loss: Callable[[Any], tuple[chex.Array, Any]],
    actor_objective: Callable[[Any, chex.Array, Any], chex.Array],
) -> tuple[ActorCriticState, Step]:
    """The update tail every deterministic actor-critic here shares.

    One gradient step of the critics on `critic_loss(critics) -> (loss, aux)` (the critics'
    params stacked on a leading axis), then one DDPG step of the actor on the camp's
    observations `obs` f32[B, N, obs_dim], ascending `actor_objective(first critic, actions
    f32[B, N, d], aux) -> f32[]` against the first critic before this step (DDPG's order),
    then the Polyak step of every target (`advance`)."""
    actor, (actor_tx, critic_tx) = parts.actor, parts.txs
    (loss_c, aux), grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critic)
    critic, critic_opt = apply(critic_tx, grads, state.critic_opt, state.critic)
    first = jax.tree.map(lambda x: x[0], state.critic)
    objective_of = lambda actions: actor_objective(first, actions, aux)
    actor_params, actor_opt, loss_a, objective = actor_step(
        actor, actor_tx, config, state, obs, objective_of
    )
    new_state = advance(state, actor_params, critic, actor_opt, critic_opt, config.tau)
    return new_state, Step(loss_c, aux, loss_a, objective)


def metrics(config: ActorCriticConfig, step: Step, target_mean: chex.Array) -> dict:
    """An actor-critic update's metrics: the critic loss per critic, the actor's loss and
    objective (its critic's mean value) and the targets' mean."""
    return {
        CRITIC_LOSS: step.critic_loss / config.num_critics,
        "actor_loss": step.actor_loss,
        Q_MEAN: step.objective,
        TARGET_MEAN: target_mean,
    }


def masked_mean(x: chex.Array, mask: chex.Array) -> chex.Array:
    """Mean of x over the entries where mask (x's shape, bool or 0/1) holds; 0 where none does."""
    mask = mask.astype(x.dtype)
    return jnp.sum(x * mask) / jnp.maximum(jnp.sum(mask), 1.0)


def per_transition(td: chex.Array, alive: chex.Array) -> chex.Array:
    """f32[B]: a team transition's priority from its agents' TD errors f32[B, N], the mean of
    |td| over its alive agents (alive bool[B, N])."""
    alive = alive.astype(td.dtype)
    return jnp.sum(jnp.abs(td) * alive, -1) / jnp.maximum(jnp.sum(alive, -1), 1.0)


def team_mean(actions: chex.Array, alive: chex.Array) -> tuple[chex.Array, chex.Array]:
    """(ā f32[..., d], N_alive f32[...]): the mean action of the alive agents."""
    count = jnp.sum(alive, axis=-1).astype(actions.dtype)
    total = jnp.sum(jnp.where(alive[..., None], actions, 0.0), axis=-2)
    return total / jnp.maximum(count, 1.0)[..., None], count


def own_action_joints(policy_actions: chex.Array, buffer_actions: chex.Array) -> chex.Array:
    """f32[..., N, N, d]: joint action i is the buffer's with agent i's action replaced by
    the policy's (row i of the result: the joint that agent i's actor term values)."""
    n = policy_actions.shape[-2]
    own = jnp.eye(n, dtype=bool)[:, :, None]  # [i, j, 1]: j == i
    return jnp.where(own, policy_actions[..., None, :, :], buffer_actions[..., None, :, :])
