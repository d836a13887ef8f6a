"""The red-versus-blue fixed-wing UAV pursuit-evasion game (SPEC §1)."""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.env import engagement, geometry, kinematics, neighbours, observation, rewards
from jaxswarm.env.types import EnvParams, EnvState

SCATTER_EXTENT = 0.9  # scattered starts fill this fraction of the arena half-size
GRID_FROM_AGENTS = 1000  # "auto" searches a grid from this many UAVs (docs/benchmarks.md)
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


class _Pairs(NamedTuple):
    """What a step reads of the pairs of UAVs, per UAV (rows of the state): the engagement of
    eq. 15 and the radar slots of eq. 9 (enemies among the step's survivors)."""

    removed: chex.Array  # bool[n] caught or out of the arena this step
    caught: chex.Array  # bool[n] caught this step
    locked: chex.Array  # bool[n] some enemy locks it
    n_caught: chex.Array  # i32[n] enemies it caught
    lock_observed: chex.Array  # bool[n] it locks an enemy of its slots
    slot_dist: chex.Array  # f32[n, n_obs] Δr_ji of its enemy slots
    slot_cos: chex.Array  # f32[n, n_obs] cos φ_ji
    slot_cos_back: chex.Array  # f32[n, n_obs] cos φ_ij
    present: chex.Array  # bool[n, n_obs]
    enemy: chex.Array  # f32[n, n_obs * SLOT_DIM] normalised enemy slots
    allies: chex.Array  # f32[n, n_obs_allies * SLOT_DIM] normalised ally slots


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
        n_red: int = 15,
        n_blue: int = 15,
        n_obs: int = 5,
        n_obs_allies: int = 4,
        search: str = "auto",
        capacity: int = 16,
    ):
        """`search` finds the pairs within radar range: "dense" builds the table of every pair
        (O(n²)); "grid" searches a grid of radar-range cells (`neighbours`, up to 32,768 UAVs)
        and falls back to the dense table in a step where a row of three cells holds more than
        `capacity` UAVs; "auto" (the default) is "grid" from GRID_FROM_AGENTS UAVs in all.
        Both give the same results (docs/design.md, "Large swarms")."""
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
        red, blue = slice(0, self.n_red), slice(self.n_red, self.n_agents)
        self._camps = (_Camp(0, red, blue, 1.0), _Camp(1, blue, red, -1.0))
        grid = search == "grid" or (search == "auto" and GRID_FROM_AGENTS <= self.n_agents <= 2**15)
        # (cells a side, capacity): a side of sqrt(n) cells spans about 0.8 sqrt(n) radar
        # ranges, the extent of `density_scaled`'s arena
        self._grid = (math.ceil(math.sqrt(self.n_agents)), int(capacity)) if grid else None
        self.search = "grid" if grid else "dense"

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
        kin = self._kinematics(pos, heading, roll, speed)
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
            "locks": self._lock_table(kin, alive0, seed, params),
            "dense_pairs": dense,
        }
        return self._observation(kin, alive1, pairs, params), new_state, reward, done, info

    # ------------------------------------------------------------ observation
    def observe(self, state: EnvState, params: EnvParams) -> chex.Array:
        """Observation f32[n, obs_dim] of a state (a deterministic function of it)."""
        kin = self._kinematics(state.pos, state.heading, state.roll, state.speed)
        none = jnp.zeros_like(state.alive)
        pairs, _ = self._pairs(kin, state.alive, none, None, params)
        return self._observation(kin, state.alive, pairs, params)

    def _kinematics(self, pos, heading, roll, speed) -> _Kin:
        direction = jnp.stack([jnp.cos(heading), jnp.sin(heading)], axis=-1)
        return _Kin(pos, heading, direction, speed[:, None] * direction, roll, speed)

    def _observation(self, kin: _Kin, alive: chex.Array, pairs: _Pairs, params) -> chex.Array:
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
    def _pairs(self, kin, alive0, outside, seed, params) -> tuple[_Pairs, chex.Array]:
        """What the step reads of the pairs of UAVs, and whether they came from the dense
        table (bool[]). `seed` None: no captures (`observe`).

        Dense: the observer-by-target tables of every pair (O(n²)). With the grid search:
        each UAV's candidates (`neighbours.candidates`), and the dense tables only in a step
        where a window overflows. Both give the same results (floats to rounding).
        """
        if self._grid is None:
            return self._pairs_dense(kin, alive0, outside, seed, params), jnp.array(True)
        grid, capacity = self._grid
        cand = neighbours.candidates(kin.pos, alive0, params.radar_range, grid, capacity)
        found = self._pairs_near(kin, alive0, outside, seed, params, cand)
        dense = lambda ops: self._pairs_dense(*ops)
        operands = (kin, alive0, outside, seed, params)
        return neighbours.unless(cand.overflow, dense, found, operands), cand.overflow

    def _engage(self, kin, alive0, seed, params):
        """The dense tables [red observing blue, blue observing red], with each camp's locks
        and captures (eq. 15) over them."""
        red, blue = self._camps[0].own, self._camps[1].own
        tables = geometry.cross_tables(
            kin.pos[red], kin.direction[red], kin.pos[blue], kin.direction[blue]
        )
        rows = np.arange(self.n_agents)
        locked, caught = [], []
        for camp, table in zip(self._camps, tables):
            lk = engagement.locks(table, alive0[camp.own], alive0[camp.enemy], params)
            if seed is None:
                ct = jnp.zeros_like(lk)
            else:
                pursuer, target = rows[camp.own][:, None], rows[camp.enemy][None, :]
                u = neighbours.pair_uniforms(seed, pursuer, target, self.n_agents)
                ct = engagement.captures(lk, u, params)
            locked.append(lk)
            caught.append(ct)
        return tables, locked, caught

    def _lock_table(self, kin, alive0, seed, params) -> chex.Array:
        """info["locks"]: Γ i8[n, n], row = pursuer. Dense whatever the search (computed only
        when used: XLA drops it otherwise)."""
        _, locked, caught = self._engage(kin, alive0, seed, params)
        gamma = [(lk.astype(jnp.int8) + ct.astype(jnp.int8)) for lk, ct in zip(locked, caught)]
        zr = jnp.zeros((self.n_red, self.n_red), jnp.int8)
        zb = jnp.zeros((self.n_blue, self.n_blue), jnp.int8)
        return jnp.block([[zr, gamma[0]], [gamma[1], zb]])

    def _pairs_dense(self, kin, alive0, outside, seed, params) -> _Pairs:
        tables, locked, caught = self._engage(kin, alive0, seed, params)
        # caught[0][j, i]: red j catches blue i; a camp's losses are the other camp's columns.
        caught_agent = jnp.concatenate([jnp.any(caught[1], axis=0), jnp.any(caught[0], axis=0)])
        locked_agent = jnp.concatenate([jnp.any(locked[1], axis=0), jnp.any(locked[0], axis=0)])
        removed = (caught_agent | outside) & alive0
        alive1 = alive0 & ~removed

        per_camp = []
        for camp, table, other, lk in zip(self._camps, tables, tables[::-1], locked):
            own, enemy = camp.own, camp.enemy
            valid = alive0[own][:, None] & alive1[enemy][None, :]
            valid &= table.dist < params.radar_range
            idx, present = observation.nearest(table.dist, valid, self.n_obs)
            slot = observation.gather_slots(
                jnp.stack(
                    [lk.astype(jnp.float32), table.dist, table.cos_aspect, other.cos_aspect.T],
                    axis=-1,
                ),
                idx,
            )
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
            valid = alive1[own][:, None] & alive1[own][None, :] & ~jnp.eye(m, dtype=bool)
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
            per_camp.append(
                (
                    jnp.any((slot[..., 0] > 0) & present, axis=-1),
                    slot[..., 1],
                    slot[..., 2],
                    slot[..., 3],
                    present,
                    enemy_feats.reshape(m, -1),
                    ally_feats.reshape(m, -1),
                )
            )
        return _Pairs(
            removed,
            caught_agent & alive0,
            locked_agent,
            jnp.concatenate([jnp.sum(ct, axis=-1) for ct in caught]),
            *(jnp.concatenate(parts) for parts in zip(*per_camp)),
        )

    def _pairs_near(self, kin, alive0, outside, seed, params, cand) -> _Pairs:
        """`_pairs_dense` over each observer's candidates (columns: observers, rows: their
        candidates), with the same formulas on the same floats; the slots' features are then
        computed again from the slots' UAVs."""
        n, team = self.n_agents, self.team_ids
        first = np.where(team == 0, 0, self.n_red)  # where each UAV's camp starts
        enemy_first = np.where(team == 0, self.n_red, 0)
        per_uav = jnp.concatenate(
            [
                kin.pos.T,
                kin.direction.T,
                jnp.asarray(np.stack([team, np.arange(n)]), jnp.float32),
                alive0[None].astype(jnp.float32),
            ]
        )
        x, y, dir_x, dir_y, c_team, c_index, c_alive0 = cand.of(per_uav)  # each f32[c, n]
        idx = c_index.astype(jnp.int32)
        dx = x - kin.pos[None, :, 0]
        dy = y - kin.pos[None, :, 1]
        dist = jnp.sqrt(dx * dx + dy * dy)
        d = kin.direction
        cos_aspect = geometry.cosine(d[None, :, 0] * dx + d[None, :, 1] * dy, dist)
        cos_back = geometry.cosine(dir_x * -dx + dir_y * -dy, dist)  # the candidate's φ
        same = c_team == jnp.asarray(team, jnp.float32)
        enemy, ally = cand.valid & ~same, cand.valid & same

        near = enemy & alive0 & (c_alive0 > 0) & (dist < params.catch_range)
        cone = jnp.cos(params.catch_angle)
        lock = near & (cos_aspect > cone)  # the observer locks the candidate
        locked_by = near & (cos_back > cone)  # the candidate locks the observer
        if seed is None:
            caught, caught_by = jnp.zeros_like(lock), jnp.zeros_like(lock)
        else:
            me = jnp.arange(n)
            caught = engagement.captures(lock, neighbours.pair_uniforms(seed, me, idx, n), params)
            caught_by = engagement.captures(
                locked_by, neighbours.pair_uniforms(seed, idx, me, n), params
            )
        caught_agent = jnp.any(caught_by, axis=0) & alive0
        removed = (caught_agent | outside) & alive0
        alive1 = alive0 & ~removed
        c_alive1 = cand.of(alive1[None].astype(jnp.float32))[0] > 0

        radar = dist < params.radar_range
        sizes = np.array([self.n_red, self.n_blue])
        valid = enemy & alive0 & c_alive1 & radar
        e_idx, present = observation.nearest_in(
            dist, valid, idx - jnp.asarray(enemy_first), sizes[1 - team], self.n_obs
        )
        e_idx = e_idx + enemy_first[:, None]
        valid = ally & alive1 & c_alive1 & radar
        a_idx, a_present = observation.nearest_in(
            dist, valid, idx - jnp.asarray(first), sizes[team], self.n_obs_allies
        )
        a_idx = a_idx + first[:, None]

        e = self._slots(kin, e_idx)  # (dx, dy, dist, cos φ_ji, cos φ_ij) of each slot
        lock_observed = present & (e[2] < params.catch_range) & (e[3] > cone)
        return _Pairs(
            removed,
            caught_agent,
            jnp.any(locked_by, axis=0),
            jnp.sum(caught, axis=0),
            jnp.any(lock_observed, axis=-1),
            e[2],
            e[3],
            e[4],
            present,
            self._slot_features(kin, e_idx, e, present, params),
            self._slot_features(kin, a_idx, self._slots(kin, a_idx), a_present, params),
        )

    def _slots(self, kin, idx):
        """The geometry of each observer's slots (idx i32[n, k] of UAVs), by the dense
        tables' formulas: dx, dy, dist, cos φ_ji, cos φ_ij, each f32[n, k]."""
        dx = kin.pos[idx, 0] - kin.pos[:, None, 0]
        dy = kin.pos[idx, 1] - kin.pos[:, None, 1]
        dist = jnp.sqrt(dx * dx + dy * dy)
        d, dt = kin.direction, kin.direction[idx]
        cos_aspect = geometry.cosine(d[:, None, 0] * dx + d[:, None, 1] * dy, dist)
        cos_back = geometry.cosine(dt[..., 0] * -dx + dt[..., 1] * -dy, dist)
        return dx, dy, dist, cos_aspect, cos_back

    def _slot_features(self, kin, idx, slots, present, params) -> chex.Array:
        """`observation.pair_features` of each observer's slots (idx i32[n, k], `_slots`),
        normalised in each camp's frame: f32[n, k * SLOT_DIM]."""
        dx, dy, dist, cos_aspect, _ = slots
        dvx = kin.vel[idx, 0] - kin.vel[:, None, 0]
        dvy = kin.vel[idx, 1] - kin.vel[:, None, 1]
        feats = jnp.stack(
            [
                dx,
                dy,
                kinematics.wrap_angle(kin.heading[idx] - kin.heading[:, None]),
                geometry.safe_arccos(cos_aspect),
                jnp.sqrt(dvx * dvx + dvy * dvy),
                dist,
                jnp.ones_like(dist),
            ],
            axis=-1,
        )
        blocks = [
            observation.normalise_slots(
                feats[c.own], present[c.own], observation.slot_scale(c.sign, params)
            )
            for c in self._camps
        ]
        return jnp.concatenate(blocks).reshape(self.n_agents, -1)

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
