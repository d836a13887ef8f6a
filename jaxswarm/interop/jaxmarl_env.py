"""JaxMARL-style dict-keyed view of `PursuitEvasion` (reset(key) / step(key, state, actions))."""

from __future__ import annotations

from functools import partial
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxswarm.env import AutoReset, EnvParams, EnvState, PursuitEvasion, validate_params


def agent_names(env: PursuitEvasion) -> list[str]:
    """["red_0", ..., "red_{n_red-1}", "blue_0", ...], in the env's row order."""
    return [f"red_{i}" for i in range(env.n_red)] + [f"blue_{i}" for i in range(env.n_blue)]


class Box(NamedTuple):
    """A minimal JAX box space (shape, bounds, dtype, `sample`), like JaxMARL's `Box`."""

    low: float
    high: float
    shape: tuple[int, ...]
    dtype: Any = jnp.float32

    def sample(self, key: chex.PRNGKey) -> chex.Array:
        low = max(self.low, -1.0) if self.low == -jnp.inf else self.low
        high = min(self.high, 1.0) if self.high == jnp.inf else self.high
        return jax.random.uniform(key, self.shape, self.dtype, low, high)

    def contains(self, x: chex.Array) -> chex.Array:
        return jnp.all((x >= self.low) & (x <= self.high))


class JaxMARLEnv:
    """Wraps `PursuitEvasion` with fixed params in JaxMARL's `MultiAgentEnv` interface.

    Observations, actions and rewards are dicts keyed by `agents`; dones has "__all__"; `step`
    resets automatically when the episode ends, as JaxMARL's envs do. Per-agent dones are True
    for UAVs that are no longer alive.

    Example:
        >>> from jaxmarl.wrappers.baselines import LogWrapper  # doctest: +SKIP
        >>> env = LogWrapper(JaxMARLEnv(PursuitEvasion(3, 3)))  # doctest: +SKIP
    """

    def __init__(self, env: PursuitEvasion, params: EnvParams | None = None):
        self.env = env
        self.params = validate_params(env.default_params if params is None else params)
        self.agents = agent_names(env)
        self.num_agents = len(self.agents)
        self.observation_spaces = {a: Box(-jnp.inf, jnp.inf, (env.obs_dim,)) for a in self.agents}
        self.action_spaces = {a: Box(-1.0, 1.0, (2,)) for a in self.agents}

    @property
    def name(self) -> str:
        return f"PursuitEvasion{self.env.n_red}v{self.env.n_blue}"

    @property
    def agent_classes(self) -> dict[str, list[str]]:
        return {"red": self.agents[: self.env.n_red], "blue": self.agents[self.env.n_red :]}

    def observation_space(self, agent: str) -> Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> Box:
        return self.action_spaces[agent]

    def _to_dict(self, x: chex.Array) -> dict[str, chex.Array]:
        return {a: x[i] for i, a in enumerate(self.agents)}

    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key: chex.PRNGKey) -> tuple[dict[str, chex.Array], EnvState]:
        obs, state = self.env.reset(key, self.params)
        return self._to_dict(obs), state

    def get_obs(self, state: EnvState) -> dict[str, chex.Array]:
        return self._to_dict(self.env.observe(state, self.params))

    @partial(jax.jit, static_argnums=(0,))
    def step(
        self,
        key: chex.PRNGKey,
        state: EnvState,
        actions: dict[str, chex.Array],
        reset_state: EnvState | None = None,
    ):
        stacked = jnp.stack([jnp.asarray(actions[a], jnp.float32) for a in self.agents])
        obs, next_state, reward, done, info = AutoReset(self.env).step(
            key, state, stacked, self.params, reset_state
        )
        agent_done = done | ~state.alive | info["caught"] | info["out_of_arena"]
        dones = dict(self._to_dict(agent_done), __all__=done)
        info = {k: v for k, v in info.items() if k in ("terminated", "truncated", "winner")}
        return self._to_dict(obs), next_state, self._to_dict(reward), dones, info
