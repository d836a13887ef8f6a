"""The red-versus-blue fixed-wing UAV pursuit-evasion game (SPEC §1)."""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.env import engagement, geometry, kinematics, observation, rewards
from jaxswarm.env.types import EnvParams, EnvState

SCATTER_EXTENT = 0.9  # scattered starts fill this fraction of the arena half-size
GLOBAL_DIM = 7  # per UAV in `global_state`: [x/L, y/L, sin ψ, cos ψ, v/v_max, φ/φ_max, alive]


class _Camp(NamedTuple):
    """Static description of one camp: its rows, its enemies' rows and its frame sign."""

    team: int
    own: slice
    enemy: slice
    sign: float


class _Kin(NamedTuple):
    """Per-UAV kinematic quantities shared by every camp view of one step."""

    pos: chex.Array  # f32[n, 2]
    heading: chex.Array  # f32[n]
    direction: chex.Array  # f32[n, 2] unit heading
    vel: chex.Array  # f32[n, 2]
    roll: chex.Array
    speed: chex.Array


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

    def __init__(self, n_red: int = 15, n_blue: int = 15, n_obs: int = 5, n_obs_allies: int = 4):
        for name, value, low in (
            ("n_red", n_red, 1),
            ("n_blue", n_blue, 1),
            ("n_obs", n_obs, 0),
            ("n_obs_allies", n_obs_allies, 0),
        ):
            if not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"PursuitEvasion: {name} must be an int >= {low}, got {value!r}")
        self.n_red, self.n_blue = int(n_red), int(n_blue)
        self.n_obs, self.n_obs_allies = int(n_obs), int(n_obs_allies)
        self.n_agents = self.n_red + self.n_blue
        self.obs_dim = observation.obs_dim(self.n_obs, self.n_obs_allies)
        self.global_dim = GLOBAL_DIM
        self.team_ids = np.array([0] * self.n_red + [1] * self.n_blue, np.int32)
        red, blue = slice(0, self.n_red), slice(self.n_red, self.n_agents)
        self._camps = (_Camp(0, red, blue, 1.0), _Camp(1, blue, red, -1.0))

    @property
    def default_params(self) -> EnvParams:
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
        halves = engagement.random_halves(key, 3 * self.n_agents)
        jitter = (2.0 / 2**engagement.RANDOM_BITS) * halves.reshape(self.n_agents, 3) - 1.0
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
        """One decision step (SPEC §1.2-1.6).

        Args:
            actions: f32[n, 2] (roll, speed) commands in [-1, 1]; clipped.

        Returns:
            (obs f32[n, obs_dim], state, reward f32[n], done bool[], info). info has
            "terminated", "truncated" (bool[]), "winner" (i32[]: 0 red, 1 blue, -1 draw,
            -2 not over), "caught" and "out_of_arena" (bool[n], this step) and "locks"
            (i8[n, n], Γ of eq. 15, row = pursuer).
        """
        n_pairs = 2 * self.n_red * self.n_blue
        z, u = engagement.step_draws(key, self.n_agents, n_pairs)
        u_camp = (
            u[: n_pairs // 2].reshape(self.n_red, self.n_blue),
            u[n_pairs // 2 :].reshape(self.n_blue, self.n_red),
        )

        # MOVE (eq. 8, 10, 11)
        alive0 = state.alive
        roll, speed = kinematics.apply_controls(state, actions, params)
        std = jnp.stack([params.noise_pos_std, params.noise_pos_std, params.noise_heading_std])
        pos, heading = kinematics.integrate(state.pos, state.heading, roll, speed, z * std, params)
        pos = jnp.where(alive0[:, None], pos, state.pos)
        heading = jnp.where(alive0, heading, state.heading)
        kin = self._kinematics(pos, heading, roll, speed)

        # ENGAGE (eq. 15) on the moved positions, all catches simultaneous
        tables = self._enemy_tables(kin)
        locked, caught = [], []
        for camp, table, uc in zip(self._camps, tables, u_camp):
            lk = engagement.locks(table, alive0[camp.own], alive0[camp.enemy], params)
            locked.append(lk)
            caught.append(engagement.captures(lk, uc, params))
        # caught[0][j, i]: red j catches blue i; a camp's losses are the other camp's columns.
        caught_agent = jnp.concatenate([jnp.any(caught[1], axis=0), jnp.any(caught[0], axis=0)])
        locked_agent = jnp.concatenate([jnp.any(locked[1], axis=0), jnp.any(locked[0], axis=0)])
        half = params.arena_half_size
        outside = (half > 0) & jnp.any(jnp.abs(pos) > half, axis=-1) & alive0
        removed = (caught_agent | outside) & alive0
        alive1 = alive0 & ~removed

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

        # REWARD (eq. 16-19) over each camp's observed enemies O_j: the enemy slots of the
        # returned observation (survivors of this step), one selection for both
        reward, enemy_slots = [], []
        for camp, table, other, lk, ct in zip(self._camps, tables, tables[::-1], locked, caught):
            radar = table.dist < params.radar_range
            valid = alive0[camp.own][:, None] & alive1[camp.enemy][None, :] & radar
            idx, present = observation.nearest(table.dist, valid, self.n_obs)
            enemy_slots.append((idx, present))
            slot = observation.gather_slots(
                jnp.stack(
                    [lk.astype(jnp.float32), table.dist, table.cos_aspect, other.cos_aspect.T],
                    axis=-1,
                ),
                idx,
            )
            lock_observed = jnp.any((slot[..., 0] > 0) & present, axis=-1)
            r_catch = rewards.catch_reward(jnp.sum(ct, axis=-1), lock_observed, params)
            r_def = rewards.defensive_reward(removed[camp.own], locked_agent[camp.own], params)
            r_adv = rewards.advantage_reward(
                slot[..., 1],
                geometry.safe_arccos(slot[..., 2]),
                geometry.safe_arccos(slot[..., 3]),
                present,
                params,
            )
            r_ep = rewards.episode_reward(done, winner, camp.team, params)
            total = r_catch + r_def + params.advantage_weight * r_adv + r_ep
            reward.append(jnp.where(alive0[camp.own], total, 0.0))

        new_state = EnvState(pos=pos, heading=heading, roll=roll, speed=speed, alive=alive1, t=t)
        obs = self._observe(kin, alive1, tables, enemy_slots, params)
        gamma = [(lk.astype(jnp.int8) + ct.astype(jnp.int8)) for lk, ct in zip(locked, caught)]
        zr = jnp.zeros((self.n_red, self.n_red), jnp.int8)
        zb = jnp.zeros((self.n_blue, self.n_blue), jnp.int8)
        info = {
            "terminated": terminated,
            "truncated": truncated,
            "winner": winner,
            "caught": caught_agent & alive0,
            "out_of_arena": outside,
            "locks": jnp.block([[zr, gamma[0]], [gamma[1], zb]]),
        }
        return obs, new_state, jnp.concatenate(reward), done, info

    # ------------------------------------------------------------ observation
    def observe(self, state: EnvState, params: EnvParams) -> chex.Array:
        """Observation f32[n, obs_dim] of a state (a deterministic function of it)."""
        kin = self._kinematics(state.pos, state.heading, state.roll, state.speed)
        tables = self._enemy_tables(kin)
        return self._observe(kin, state.alive, tables, None, params)

    def _kinematics(self, pos, heading, roll, speed) -> _Kin:
        direction = jnp.stack([jnp.cos(heading), jnp.sin(heading)], axis=-1)
        return _Kin(pos, heading, direction, speed[:, None] * direction, roll, speed)

    def _enemy_tables(self, kin: _Kin) -> list[geometry.PairTable]:
        """[red observing blue, blue observing red]."""
        red, blue = self._camps[0].own, self._camps[1].own
        return list(
            geometry.cross_tables(
                kin.pos[red], kin.direction[red], kin.pos[blue], kin.direction[blue]
            )
        )

    def _observe(self, kin, alive, tables, enemy_slots, params) -> chex.Array:
        out = []
        for c, camp in enumerate(self._camps):
            own, enemy = camp.own, camp.enemy
            table = tables[c]
            if enemy_slots is None:
                valid = alive[own][:, None] & alive[enemy][None, :]
                valid &= table.dist < params.radar_range
                idx, present = observation.nearest(table.dist, valid, self.n_obs)
            else:
                idx, present = enemy_slots[c]
            scale = observation.slot_scale(camp.sign, params)
            enemy_feats = observation.slot_features(
                observation.pair_features(
                    table, kin.heading[own], kin.vel[own], kin.heading[enemy], kin.vel[enemy]
                ),
                idx,
                present,
                scale,
            )
            allies = geometry.pair_table(kin.pos[own], kin.direction[own], kin.pos[own])
            m = self.team_size(camp.team)
            valid = alive[own][:, None] & alive[own][None, :] & ~jnp.eye(m, dtype=bool)
            valid &= allies.dist < params.radar_range
            a_idx, a_present = observation.nearest(allies.dist, valid, self.n_obs_allies)
            ally_feats = observation.slot_features(
                observation.pair_features(
                    allies, kin.heading[own], kin.vel[own], kin.heading[own], kin.vel[own]
                ),
                a_idx,
                a_present,
                scale,
            )
            own_feats = observation.own_features(
                kin.pos[own], kin.direction[own], kin.roll[own], kin.speed[own], camp.sign, params
            )
            out.append((own_feats, enemy_feats.reshape(m, -1), ally_feats.reshape(m, -1)))
        # Stack the camps first, then one concatenation over features.
        blocks = [jnp.concatenate(parts) for parts in zip(*out)]
        return jnp.where(alive[:, None], jnp.concatenate(blocks, axis=-1), 0.0)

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
