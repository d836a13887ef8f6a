"""The pairs of UAVs a step reads: which UAVs lock and catch which (eq. 15), and each UAV's
radar slots (eq. 9), from the dense table of every pair or from a grid search.

`PairSearch(n_red, n_blue, n_obs, n_obs_allies, grid)` is built once by `PursuitEvasion`;
calling it on a step's kinematics gives the step's `Pairs`. Dense: the observer-by-target
tables of every pair (O(n²)). With the grid (`grid` = (cells a side, capacity)): each UAV's
candidates (`neighbours.candidates`), and the dense tables only in a step where a window
overflows. Both give the same results (floats to rounding; docs/design.md, "Large swarms").
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax.numpy as jnp
import numpy as np

from jaxswarm.env import engagement, geometry, kinematics, neighbours, observation


class Camp(NamedTuple):
    """Static description of one camp: its rows, its enemies' rows and its frame sign."""

    team: int
    own: slice
    enemy: slice
    sign: float


class Kinematics(NamedTuple):
    """Per-UAV kinematic quantities shared by every camp view of one step."""

    pos: chex.Array  # f32[n, 2]
    heading: chex.Array  # f32[n]
    direction: chex.Array  # f32[n, 2] unit heading
    vel: chex.Array  # f32[n, 2]
    roll: chex.Array
    speed: chex.Array


class Pairs(NamedTuple):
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


def state_kinematics(pos, heading, roll, speed) -> Kinematics:
    """The per-UAV quantities of positions f32[n, 2], headings, rolls and speeds f32[n]."""
    direction = jnp.stack([jnp.cos(heading), jnp.sin(heading)], axis=-1)
    return Kinematics(pos, heading, direction, speed[:, None] * direction, roll, speed)


class PairSearch:
    """The pair search of one game's shape (static ints): red rows first, then blue.

    search(kin, alive0, outside, seed, params) -> (Pairs, dense bool[]): what the step reads
    of the pairs, with `alive0` the UAVs alive before it, `outside` those that left the arena
    and `seed` the step's capture seed (None: no captures, as `observe` needs); `dense` says
    whether the dense table gave them. lock_table(...) -> Γ i8[n, n] (info["locks"]).
    """

    def __init__(self, n_red: int, n_blue: int, n_obs: int, n_obs_allies: int, grid):
        self.n_red, self.n_blue, self.n_obs, self.n_obs_allies = n_red, n_blue, n_obs, n_obs_allies
        self.n_agents = n_red + n_blue
        self.team_ids = np.array([0] * n_red + [1] * n_blue, np.int32)
        red, blue = slice(0, n_red), slice(n_red, self.n_agents)
        self.camps = (Camp(0, red, blue, 1.0), Camp(1, blue, red, -1.0))
        self.grid = grid

    def team_size(self, team: int) -> int:
        return self.n_red if team == 0 else self.n_blue

    def __call__(self, kin, alive0, outside, seed, params) -> tuple[Pairs, chex.Array]:
        """What the step reads of the pairs of UAVs, and whether they came from the dense
        table (bool[]). `seed` None: no captures (`observe`).

        Dense: the observer-by-target tables of every pair (O(n²)). With the grid search:
        each UAV's candidates (`neighbours.candidates`), and the dense tables only in a step
        where a window overflows. Both give the same results (floats to rounding).
        """
        if self.grid is None:
            return self._dense(kin, alive0, outside, seed, params), jnp.array(True)
        grid, capacity = self.grid
        cand = neighbours.candidates(kin.pos, alive0, params.radar_range, grid, capacity)
        found = self._near(kin, alive0, outside, seed, params, cand)
        dense = lambda ops: self._dense(*ops)
        operands = (kin, alive0, outside, seed, params)
        return neighbours.unless(cand.overflow, dense, found, operands), cand.overflow

    def _engage(self, kin, alive0, seed, params):
        """The dense tables [red observing blue, blue observing red], with each camp's locks
        and captures (eq. 15) over them."""
        red, blue = self.camps[0].own, self.camps[1].own
        tables = geometry.cross_tables(
            kin.pos[red], kin.direction[red], kin.pos[blue], kin.direction[blue]
        )
        rows = np.arange(self.n_agents)
        locked, caught = [], []
        for camp, table in zip(self.camps, tables):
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

    def lock_table(self, kin, alive0, seed, params) -> chex.Array:
        """info["locks"]: Γ i8[n, n], row = pursuer. Dense whatever the search (computed only
        when used: XLA drops it otherwise)."""
        _, locked, caught = self._engage(kin, alive0, seed, params)
        gamma = [(lk.astype(jnp.int8) + ct.astype(jnp.int8)) for lk, ct in zip(locked, caught)]
        zr = jnp.zeros((self.n_red, self.n_red), jnp.int8)
        zb = jnp.zeros((self.n_blue, self.n_blue), jnp.int8)
        return jnp.block([[zr, gamma[0]], [gamma[1], zb]])

    def _dense(self, kin, alive0, outside, seed, params) -> Pairs:
        tables, locked, caught = self._engage(kin, alive0, seed, params)
        # caught[0][j, i]: red j catches blue i; a camp's losses are the other camp's columns.
        caught_agent = jnp.concatenate([jnp.any(caught[1], axis=0), jnp.any(caught[0], axis=0)])
        locked_agent = jnp.concatenate([jnp.any(locked[1], axis=0), jnp.any(locked[0], axis=0)])
        removed = (caught_agent | outside) & alive0
        alive1 = alive0 & ~removed

        per_camp = []
        for camp, table, other, lk in zip(self.camps, tables, tables[::-1], locked):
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
        return Pairs(
            removed,
            caught_agent & alive0,
            locked_agent,
            jnp.concatenate([jnp.sum(ct, axis=-1) for ct in caught]),
            *(jnp.concatenate(parts) for parts in zip(*per_camp)),
        )

    def _near(self, kin, alive0, outside, seed, params, cand) -> Pairs:
        """`_dense` over each observer's candidates (columns: observers, rows: their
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
        return Pairs(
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
            for c in self.camps
        ]
        return jnp.concatenate(blocks).reshape(self.n_agents, -1)
