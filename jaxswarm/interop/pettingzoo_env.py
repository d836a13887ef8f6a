"""PettingZoo `ParallelEnv` view of `PursuitEvasion` (NumPy at the boundary, JAX inside)."""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from jaxswarm.env import EnvParams, PursuitEvasion, validate_params
from jaxswarm.interop.jaxmarl_env import agent_names


class PettingZooParallelEnv(ParallelEnv):
    """Parallel PettingZoo env. Agents leave `agents` when caught, out of the arena, or when the
    episode ends (terminated or truncated); actions of absent agents are ignored.
    `render_mode="rgb_array"`: `render()` returns the current state drawn as
    `jaxswarm.env.render` draws it, uint8[480, 480, 3].
    """

    metadata = {"name": "jaxswarm_pursuit_evasion_v0", "render_modes": ["rgb_array"]}

    def __init__(
        self,
        env: PursuitEvasion | None = None,
        params: EnvParams | None = None,
        seed: int = 0,
        render_mode: str | None = None,
    ):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode {render_mode!r} is not one of {self.metadata['render_modes']}"
            )
        self.render_mode = render_mode
        self.env = PursuitEvasion() if env is None else env
        self.params = validate_params(self.env.default_params if params is None else params)
        self.possible_agents = agent_names(self.env)
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._key = jax.random.key(seed)
        self._state = None
        self._reset = jax.jit(self.env.reset)
        self._step = jax.jit(self.env.step)

    @functools.cache  # noqa: B019 - PettingZoo wants the same object back
    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, (self.env.obs_dim,), np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (2,), np.float32)

    def _next_key(self) -> jax.Array:
        self._key, key = jax.random.split(self._key)
        return key

    def _obs_dict(self, obs: np.ndarray, agents: list[str]) -> dict[str, np.ndarray]:
        return {a: obs[self._index[a]] for a in agents}

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._key = jax.random.key(seed)
        obs, self._state = self._reset(self._next_key(), self.params)
        self.agents = list(self.possible_agents)
        obs = np.asarray(obs)
        return self._obs_dict(obs, self.agents), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        joint = np.zeros((self.env.n_agents, 2), np.float32)
        for agent, action in actions.items():
            if agent in self._index:
                joint[self._index[agent]] = np.asarray(action, np.float32).reshape(2)
        obs, self._state, reward, done, info = self._step(
            self._next_key(), self._state, jnp.asarray(joint), self.params
        )
        obs, reward = np.asarray(obs), np.asarray(reward)
        alive = np.asarray(self._state.alive)
        truncated_all = bool(info["truncated"])
        terminated_all = bool(info["terminated"])
        live = self.agents
        terminations = {a: terminated_all or not alive[self._index[a]] for a in live}
        truncations = {a: truncated_all and alive[self._index[a]] for a in live}
        rewards = {a: float(reward[self._index[a]]) for a in live}
        winner = int(info["winner"])
        infos = {a: {"winner": winner} for a in live}
        observations = self._obs_dict(obs, live)
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        return observations, rewards, terminations, truncations, infos

    def render(self) -> np.ndarray | None:
        """The current state as an RGB image (render_mode "rgb_array"), else None."""
        if self.render_mode is None:
            return None
        if self._state is None:
            raise RuntimeError("call reset() before render()")
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from jaxswarm.env.render import draw_state

        fig, ax = plt.subplots(figsize=(6, 6), dpi=80)
        draw_state(ax, jax.device_get(self._state), self.params, self.env.n_red)
        fig.canvas.draw()
        image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        plt.close(fig)
        return image
