"""A batch of environments stepped together, resetting only the ones that finished."""

from __future__ import annotations

from typing import Any

import chex
import jax
import jax.numpy as jnp

from jaxswarm.env.pursuit_evasion import PursuitEvasion
from jaxswarm.env.types import EnvParams, EnvState


class VecEnv:
    """`num_envs` copies of a `PursuitEvasion` on a leading batch axis, with automatic reset.

    Same contract as `vmap(AutoReset(env).step)`: a finished env comes back as the first state
    and observation of a fresh episode, with the real last ones in info["final_obs"] and
    info["final_state"]. The difference is cost. `vmap(AutoReset)` must compute a reset state
    and its observation for every env on every step (inside vmap, a branch becomes a select);
    here the batch is one program, so a `lax.switch` resets nobody when no env finished, and
    otherwise gathers up to `reset_budget` finished envs (default num_envs // 32), resets and
    observes just those, and scatters them back. Only when more than `reset_budget` finish in
    the same step are all envs reset the vmapped way. Under a further vmap (over seeds, say)
    the switch turns into a select again and every branch runs.

    The reset keys depend on which envs finished, so the random stream differs from
    `vmap(AutoReset)` with the same key.
    """

    def __init__(self, env: PursuitEvasion, num_envs: int, reset_budget: int | None = None):
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"VecEnv: num_envs must be an int >= 1, got {num_envs!r}")
        budget = max(1, num_envs // 32) if reset_budget is None else reset_budget
        if not isinstance(budget, int) or not 1 <= budget <= num_envs:
            raise ValueError(f"VecEnv: reset_budget must be in [1, num_envs], got {budget!r}")
        self.env, self.num_envs, self.reset_budget = env, num_envs, budget

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def reset(self, key: chex.PRNGKey, params: EnvParams) -> tuple[chex.Array, EnvState]:
        """(obs f32[num_envs, n, obs_dim], state with a leading num_envs axis)."""
        keys = jax.random.split(key, self.num_envs)
        return jax.vmap(self.env.reset, in_axes=(0, None))(keys, params)

    def step(
        self, key: chex.PRNGKey, state: EnvState, actions: chex.Array, params: EnvParams
    ) -> tuple[chex.Array, EnvState, chex.Array, chex.Array, dict[str, Any]]:
        """Steps every env (actions f32[num_envs, n, 2]); rewards f32[num_envs, n],
        done bool[num_envs], info fields with a leading num_envs axis."""
        width, budget = self.num_envs, self.reset_budget
        key_step, key_reset = jax.random.split(key)
        obs, final, reward, done, info = jax.vmap(self.env.step, in_axes=(0, 0, 0, None))(
            jax.random.split(key_step, width), state, actions, params
        )
        info = dict(info, final_obs=obs, final_state=final)

        def fresh(n: int) -> tuple[chex.Array, EnvState]:
            states = jax.vmap(self.env.reset_state, in_axes=(0, None))(
                jax.random.split(key_reset, n), params
            )
            return jax.vmap(self.env.observe, in_axes=(0, None))(states, params), states

        def keep(_):
            return obs, final

        def reset_some(_):
            (idx,) = jnp.nonzero(done, size=budget, fill_value=width)
            new_obs, new_state = fresh(budget)
            put = lambda old, new: old.at[idx].set(new, mode="drop")
            return put(obs, new_obs), jax.tree.map(put, final, new_state)

        def reset_all(_):
            new_obs, new_state = fresh(width)

            def select(new, old):
                return jnp.where(done.reshape((width,) + (1,) * (old.ndim - 1)), new, old)

            return select(new_obs, obs), jax.tree.map(select, new_state, final)

        n_done = jnp.sum(done)
        branch = jnp.where(n_done == 0, 0, jnp.where(n_done <= budget, 1, 2))
        obs, state = jax.lax.switch(branch, (keep, reset_some, reset_all), None)
        return obs, state, reward, done, info
