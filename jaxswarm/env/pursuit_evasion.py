"""The red-versus-blue fixed-wing UAV pursuit-evasion game (docs/model.md §1): reset, step,
observe and the team-centric global state; the pairs a step reads come from `env.pairs`."""

from __future__ import annotations

import math
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.env import engagement, geometry, kinematics, observation, rewards
from jaxswarm.env.pairs import Kinematics, Pairs, PairSearch, state_kinematics
from jaxswarm.env.types import (
    N_OBS,
    N_OBS_ALLIES,
    TEAM_SIZE,
    EnvParams,
    EnvState,
    density_scaled,
)

SCATTER_EXTENT = 0.9  # scattered starts fill this fraction of the arena half-size
GRID_FROM_AGENTS = 1000  # "auto" searches a grid from this many UAVs (docs/benchmarks.md)
ARENAS = ("fixed", "density_scaled")
GLOBAL_DIM = 7  # per UAV in `global_state`: [x/L, y/L, sin ψ, cos ψ, v/v_max, φ/φ_max, alive]


class PursuitEvasion:
    """n_red versus n_blue fixed-wing UAVs; pure functions of (key, state, actions, params).

    Example:
        >>> env = PursuitEvasion(n_red=3, n_blue=3)
        >>> obs, state = env.reset(jax.random.key(0), env.default_params)
        >>> actions = jnp.zeros((env.n_agents, 2))
        >>> obs, state, reward, done, info = env.step(jax.random.key(1), state, actions,
        ...                                           env.default_params)
        >>> obs.shape == (6, env.obs_dim)
        True
    """

    def __init__(
        self,
        n_red: int = TEAM_SIZE,
        n_blue: int = TEAM_SIZE,
        n_obs: int = N_OBS,
        n_obs_allies: int = N_OBS_ALLIES,
        search: str = "auto",
        capacity: int = 16,
        arena: str = "fixed",
    ):
        """`arena` sets `default_params`' arena: "fixed", EnvParams' 2 km square at any team
        size, or "density_scaled", grown with the team so that UAVs per unit area stay at
        15v15's (`density_scaled`).

        `search` finds the pairs within radar range: "dense" builds the table of every pair
        (O(n²)); "grid" searches a grid of radar-range cells (`neighbours`, up to 32,768 UAVs)
        and falls back to the dense table in a step where a row of three cells holds more than
        `capacity` UAVs; "auto" (the default) is "grid" where it was measured faster, from
        GRID_FROM_AGENTS UAVs in all in the density-scaled arena, and "dense" otherwise (in
        the fixed arena every row of cells is crowded from 50 a side: the grid only adds its
        cost, docs/benchmarks.md). Both give the same results (docs/design.md, "Large
        swarms")."""
        for name, value, low in (
            ("n_red", n_red, 1),
            ("n_blue", n_blue, 1),
            ("n_obs", n_obs, 0),
            ("n_obs_allies", n_obs_allies, 0),
        ):
            if not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"PursuitEvasion: {name} must be an int >= {low}, got {value!r}")
        if search not in ("auto", "dense", "grid"):
            raise ValueError(f"PursuitEvasion: search must be auto, dense or grid, got {search!r}")
        if arena not in ARENAS:
            raise ValueError(f"PursuitEvasion: arena must be one of {list(ARENAS)}, got {arena!r}")
        if capacity < 1:
            raise ValueError(f"PursuitEvasion: capacity must be >= 1, got {capacity!r}")
        if search == "grid" and n_red + n_blue > 2**15:
            n = n_red + n_blue
            raise ValueError(f"PursuitEvasion: search grid takes up to 32768 UAVs, got {n}")
        self.n_red, self.n_blue = int(n_red), int(n_blue)
        self.n_obs, self.n_obs_allies = int(n_obs), int(n_obs_allies)
        self.n_agents = self.n_red + self.n_blue
        self.obs_dim = observation.obs_dim(self.n_obs, self.n_obs_allies)
        self.global_dim = GLOBAL_DIM
        self.team_ids = np.array([0] * self.n_red + [1] * self.n_blue, np.int32)
        self.arena = arena
        spread = arena == "density_scaled"
        grid = search == "grid" or (
            search == "auto" and spread and GRID_FROM_AGENTS <= self.n_agents <= 2**15
        )
        # (cells a side, capacity): a side of sqrt(n) cells spans about 0.8 sqrt(n) radar
        # ranges, the extent of `density_scaled`'s arena
        cells = (math.ceil(math.sqrt(self.n_agents)), int(capacity)) if grid else None
        self._pairs = PairSearch(self.n_red, self.n_blue, self.n_obs, self.n_obs_allies, cells)
        self._camps = self._pairs.camps
        self.search = "grid" if grid else "dense"

    @property
    def default_params(self) -> EnvParams:
        if self.arena == "density_scaled":
            return density_scaled(EnvParams(), (self.n_red + self.n_blue) / 2)
        return EnvParams()

    def team_size(self, team: int) -> int:
        return self.n_red if team == 0 else self.n_blue

    # ------------------------------------------------------------------ reset
    def reset(self, key: chex.PRNGKey, params: EnvParams) -> tuple[chex.Array, EnvState]:
        """Both camps in jittered formations `spawn_separation` apart, facing each other (or,
        with probability `spawn_scatter`, every UAV at a uniform position and heading).

        Returns:
            (obs f32[n, obs_dim], state).
        """
        state = self.reset_state(key, params)
        return self.observe(state, params), state

    def reset_state(self, key: chex.PRNGKey, params: EnvParams) -> EnvState:
        """The state `reset` starts from, without computing its observation.

        With probability `params.spawn_scatter` (one draw per episode; default 0) the episode
        starts scattered instead: every UAV at a uniform position in the square of
        SCATTER_EXTENT x the arena half-size (spawn_separation without an arena) about the
        centre, with a uniform heading: an engagement that starts mid-fight, near the edge or
        out of radar contact. The formation start's random stream does not depend on it.
        """
        base_pos, base_heading = self._formation(params)
        jitter = engagement.signed_uniforms(key, (self.n_agents, 3))
        pos = base_pos + params.spawn_jitter * jitter[:, :2]
        heading = kinematics.wrap_angle(base_heading + params.spawn_heading_jitter * jitter[:, 2])
        key_draw, key_pos, key_heading = jax.random.split(jax.random.fold_in(key, 1), 3)
        scatter = jax.random.uniform(key_draw) < params.spawn_scatter
        extent = SCATTER_EXTENT * observation.position_scale(params)
        pos = jnp.where(
            scatter,
            jax.random.uniform(key_pos, pos.shape, minval=-extent, maxval=extent),
            pos,
        )
        heading = jnp.where(
            scatter,
            jax.random.uniform(key_heading, heading.shape, minval=-jnp.pi, maxval=jnp.pi),
            heading,
        )
        return EnvState(
            pos=pos,
            heading=heading,
            roll=jnp.zeros(self.n_agents),
            speed=jnp.full((self.n_agents,), params.speed_init, jnp.float32),
            alive=jnp.ones(self.n_agents, bool),
            t=jnp.zeros((), jnp.int32),
        )

    def _formation(self, params: EnvParams) -> tuple[chex.Array, chex.Array]:
        """Unjittered spawn: red centred at (-sep/2, 0) facing +x; blue its mirror image."""

        def block(m: int) -> chex.Array:
            # Ranks of up to `cols` UAVs, each rank centred; the whole block centred on its mean.
            cols = math.ceil(math.sqrt(2 * m))
            k = np.arange(m)
            rank, file = k // cols, k % cols
            in_rank = np.minimum(cols, m - rank * cols)
            offsets = np.stack([-rank, file - (in_rank - 1) / 2], axis=-1).astype(np.float32)
            offsets -= offsets.mean(axis=0)
            centre = jnp.stack([-params.spawn_separation / 2, jnp.zeros(())])
            return centre + params.spawn_spacing * offsets

        pos = jnp.concatenate([block(self.n_red), -block(self.n_blue)])
        heading = jnp.asarray(np.where(self.team_ids == 0, 0.0, np.pi), jnp.float32)
        return pos, heading

    # ------------------------------------------------------------------- step
    def step(
        self, key: chex.PRNGKey, state: EnvState, actions: chex.Array, params: EnvParams
    ) -> tuple[chex.Array, EnvState, chex.Array, chex.Array, dict[str, Any]]:
        """One decision step (docs/model.md §1.2-1.6).

        Args:
            actions: f32[n, 2] (roll, speed) commands in [-1, 1]; clipped.

        Returns:
            (obs f32[n, obs_dim], state, reward f32[n], done bool[], info). info has
            "terminated", "truncated" (bool[]), "winner" (i32[]: 0 red, 1 blue, -1 draw,
            -2 not over), "caught" and "out_of_arena" (bool[n], this step), "locks"
            (i8[n, n], Γ of eq. 15, row = pursuer) and "dense_pairs" (bool[]: this step's
            pairs came from the dense table, as always with search "dense").
        """
        z, seed = engagement.step_draws(key, self.n_agents)

        # MOVE (eq. 8, 10, 11)
        alive0 = state.alive
        roll, speed = kinematics.apply_controls(state, actions, params)
        std = jnp.stack([params.noise_pos_std, params.noise_pos_std, params.noise_heading_std])
        pos, heading = kinematics.integrate(state.pos, state.heading, roll, speed, z * std, params)
        pos = jnp.where(alive0[:, None], pos, state.pos)
        heading = jnp.where(alive0, heading, state.heading)
        kin = state_kinematics(pos, heading, roll, speed)
        half = params.arena_half_size
        outside = (half > 0) & jnp.any(jnp.abs(pos) > half, axis=-1) & alive0

        # ENGAGE (eq. 15) on the moved positions, all catches simultaneous, and every
        # UAV's radar slots among the survivors
        pairs, dense = self._pairs(kin, alive0, outside, seed, params)
        alive1 = alive0 & ~pairs.removed

        # TERMINATE
        n_red_alive = jnp.sum(alive1[: self.n_red])
        n_blue_alive = jnp.sum(alive1[self.n_red :])
        t = state.t + 1
        terminated = (n_red_alive == 0) | (n_blue_alive == 0)
        truncated = (t >= params.max_steps) & ~terminated
        done = terminated | truncated
        winner = jnp.where(
            n_red_alive > n_blue_alive, 0, jnp.where(n_blue_alive > n_red_alive, 1, -1)
        )
        winner = jnp.where(done, winner, -2).astype(jnp.int32)

        # REWARD (eq. 16-19) over each UAV's observed enemies O_j: the enemy slots of the
        # returned observation (survivors of this step)
        r_catch = rewards.catch_reward(pairs.n_caught, pairs.lock_observed, params)
        r_def = rewards.defensive_reward(pairs.removed, pairs.locked, params)
        r_adv = rewards.advantage_reward(
            pairs.slot_dist,
            geometry.safe_arccos(pairs.slot_cos),
            geometry.safe_arccos(pairs.slot_cos_back),
            pairs.present,
            params,
        )
        r_ep = jnp.where(
            jnp.asarray(self.team_ids) == 0,
            rewards.episode_reward(done, winner, 0, params),
            rewards.episode_reward(done, winner, 1, params),
        )
        total = r_catch + r_def + params.advantage_weight * r_adv + r_ep
        reward = jnp.where(alive0, total, 0.0)

        new_state = EnvState(pos=pos, heading=heading, roll=roll, speed=speed, alive=alive1, t=t)
        info = {
            "terminated": terminated,
            "truncated": truncated,
            "winner": winner,
            "caught": pairs.caught,
            "out_of_arena": outside,
            "locks": self._pairs.lock_table(kin, alive0, seed, params),
            "dense_pairs": dense,
        }
        return self._observation(kin, alive1, pairs, params), new_state, reward, done, info

    # ------------------------------------------------------------ observation
    def observe(self, state: EnvState, params: EnvParams) -> chex.Array:
        """Observation f32[n, obs_dim] of a state (a deterministic function of it)."""
        kin = state_kinematics(state.pos, state.heading, state.roll, state.speed)
        none = jnp.zeros_like(state.alive)
        pairs, _ = self._pairs(kin, state.alive, none, None, params)
        return self._observation(kin, state.alive, pairs, params)

    def _observation(self, kin: Kinematics, alive: chex.Array, pairs: Pairs, params) -> chex.Array:
        own = [
            observation.own_features(
                kin.pos[c.own], kin.direction[c.own], kin.roll[c.own], kin.speed[c.own],
                c.sign, params,
            )
            for c in self._camps
        ]  # fmt: skip
        obs = jnp.concatenate([jnp.concatenate(own), pairs.enemy, pairs.allies], axis=-1)
        return jnp.where(alive[:, None], obs, 0.0)

    # ------------------------------------------------------------------ pairs
    # ----------------------------------------------------------- global state
    def global_state(
        self, state: EnvState, team: int | chex.Array, params: EnvParams | None = None
    ) -> chex.Array:
        """Team-centric critic input f32[n, GLOBAL_DIM]: every UAV's absolute features in
        `team`'s frame, own camp's rows first; a dead UAV's row is all zero (alive flag 0 included).

        `team` may be a traced int (0 red, 1 blue).
        """
        params = self.default_params if params is None else params
        team = jnp.asarray(team)
        sign = 1.0 - 2.0 * team.astype(jnp.float32)
        order_red = np.arange(self.n_agents)
        order_blue = np.concatenate([np.arange(self.n_red, self.n_agents), np.arange(self.n_red)])
        order = jnp.where(team == 0, order_red, order_blue)
        scale = observation.position_scale(params)
        feats = jnp.concatenate(
            [
                sign * state.pos / scale,
                sign * jnp.sin(state.heading)[:, None],
                sign * jnp.cos(state.heading)[:, None],
                (state.speed / params.speed_max)[:, None],
                (state.roll / params.roll_max)[:, None],
                jnp.ones((self.n_agents, 1)),
            ],
            axis=-1,
        )
        feats = jnp.where(state.alive[:, None], feats, 0.0)
        return feats[order]
