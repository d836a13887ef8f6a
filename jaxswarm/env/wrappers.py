"""Auto-reset: start a new episode when one ends, keeping the real final step for bootstrapping."""

from __future__ import annotations

from typing import Any

import chex
import jax
import jax.numpy as jnp

from jaxswarm.env.pursuit_evasion import PursuitEvasion
from jaxswarm.env.types import EnvParams, EnvState


class AutoReset:
    """Wraps a `PursuitEvasion`; `step` returns the first observation and state of a fresh
    episode when the episode ends, and puts the real last ones in info["final_obs"] and
    info["final_state"] (what a learner bootstraps from on truncation).

    The returned observation is computed once, from the selected state. info["final_obs"] is
    the wrapped step's own observation: under jit it costs nothing unless it is used (XLA drops
    dead code), so a learner that stores states and recomputes observations does not pay for it.

    Everything else (attributes, `reset`, `observe`, `global_state`) is the wrapped env's.
    """

    def __init__(self, env: PursuitEvasion):
        self.env = env

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def step(
        self,
        key: chex.PRNGKey,
        state: EnvState,
        actions: chex.Array,
        params: EnvParams,
        reset_state: EnvState | None = None,
    ) -> tuple[chex.Array, EnvState, chex.Array, chex.Array, dict[str, Any]]:
        """As `PursuitEvasion.step`; a finished episode restarts from `reset_state` if given,
        else from a fresh `reset_state(key)`."""
        key_step, key_reset = jax.random.split(key)
        final_obs, final_state, reward, done, info = self.env.step(key_step, state, actions, params)
        if reset_state is None:
            reset_state = self.env.reset_state(key_reset, params)
        next_state = jax.tree.map(lambda r, s: jnp.where(done, r, s), reset_state, final_state)
        obs = self.env.observe(next_state, params)
        info = dict(info, final_obs=final_obs, final_state=final_state)
        return obs, next_state, reward, done, info
