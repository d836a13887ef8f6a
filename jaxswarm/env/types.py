"""State and parameter structs of the pursuit-evasion environment (docs/model.md §1.1), and
the default game's sizes: every layer (training, render, tournament) reads its defaults here."""

from __future__ import annotations

import math

import chex
import jax.numpy as jnp
from flax import struct

# The default game's static sizes: UAVs a side, enemy and ally slots of an observation.
TEAM_SIZE, N_OBS, N_OBS_ALLIES = 15, 5, 4


@struct.dataclass
class EnvState:
    """Compact state of one engagement; agents on the leading axis, red rows first.

    Attributes:
        pos: f32[n, 2] positions, m (world frame, arena centred on the origin).
        heading: f32[n] heading ψ, rad, counter-clockwise from +x, in (-π, π].
        roll: f32[n] roll φ, rad.
        speed: f32[n] airspeed v, m/s.
        alive: bool[n] whether the UAV still takes part.
        t: i32[] decision steps taken in this episode.
    """

    pos: chex.Array
    heading: chex.Array
    roll: chex.Array
    speed: chex.Array
    alive: chex.Array
    t: chex.Array


@struct.dataclass
class EnvParams:
    """Continuous constants of the environment (vmappable; changing values never retraces).

    Names and defaults are docs/model.md §1.1's; equation numbers are the paper's. `substeps`
    is the only static field because it sets a loop length. `advantage_range` 400 (the radar
    range) in place of D_catch keeps eq. 18 positive for every observed enemy in a good
    position; 0 is the paper's formula as written (docs/design.md, "Defaults").
    """

    dt: float = 0.5
    substeps: int = struct.field(pytree_node=False, default=5)
    gravity: float = 9.81
    speed_min: float = 15.0
    speed_max: float = 25.0
    speed_init: float = 20.0
    speed_rate: float = 2.0
    roll_max: float = math.pi / 6
    roll_rate: float = math.pi / 6
    radar_range: float = 400.0
    catch_range: float = 100.0
    catch_angle: float = math.pi / 6
    catch_threshold: float = 0.8
    noise_pos_std: float = 0.5
    noise_heading_std: float = 0.02
    arena_half_size: float = 1000.0
    max_steps: int = 100
    spawn_separation: float = 700.0
    spawn_spacing: float = 60.0
    spawn_jitter: float = 15.0
    spawn_heading_jitter: float = 0.2
    spawn_scatter: float = 0.0
    catch_reward: float = 5.0
    lock_reward: float = 0.2
    idle_penalty: float = -0.05
    caught_penalty: float = -5.0
    locked_penalty: float = -0.2
    safe_reward: float = 0.05
    win_reward: float = 20.0
    lose_penalty: float = -20.0
    draw_reward: float = 0.0
    advantage_weight: float = 1.0
    advantage_range: float = 400.0


def density_scaled(params: EnvParams, team_size: int, reference: int = 15) -> EnvParams:
    """`params` with the arena's half-size times sqrt(team_size / reference): `team_size` a
    side at the density (UAVs per unit area) of `reference` a side in `params`' arena. Radar,
    catch and spawn distances stay as they are. 15v15's 2 km square becomes 3.65 km at 50v50,
    5.16 km at 100v100 and 11.5 km at 500v500."""
    return params.replace(arena_half_size=params.arena_half_size * math.sqrt(team_size / reference))


# Rules a params struct must satisfy; checked eagerly (outside jit) by `validate_params`.
_POSITIVE = ("dt", "gravity", "speed_min", "radar_range", "catch_range", "roll_max", "max_steps")
_NON_NEGATIVE = (
    "speed_rate",
    "roll_rate",
    "noise_pos_std",
    "noise_heading_std",
    "arena_half_size",
    "spawn_separation",
    "spawn_spacing",
    "spawn_jitter",
    "spawn_heading_jitter",
    "spawn_scatter",
    "advantage_range",
)


def validate_params(params: EnvParams) -> EnvParams:
    """Raises ``ValueError`` with a one-line message if a concrete params struct is out of range.

    Call it at the edge (CLI, notebook); inside jit the values are traced and cannot be checked.
    """
    values = {name: getattr(params, name) for name in params.__dataclass_fields__}
    for name, value in values.items():
        if not bool(jnp.all(jnp.isfinite(jnp.asarray(value)))):
            raise ValueError(f"EnvParams.{name} must be finite, got {value}")
    for name in _POSITIVE:
        if not float(jnp.min(jnp.asarray(values[name]))) > 0:
            raise ValueError(f"EnvParams.{name} must be > 0, got {values[name]}")
    for name in _NON_NEGATIVE:
        if not float(jnp.min(jnp.asarray(values[name]))) >= 0:
            raise ValueError(f"EnvParams.{name} must be >= 0, got {values[name]}")
    if not isinstance(params.substeps, int) or params.substeps < 1:
        raise ValueError(f"EnvParams.substeps must be a positive int, got {params.substeps!r}")
    v = {name: jnp.asarray(value, jnp.float32) for name, value in values.items()}
    checks = [  # (ok, the rule, the fields it reads)
        (
            (v["speed_min"] <= v["speed_init"]) & (v["speed_init"] <= v["speed_max"]),
            "speed_min <= speed_init <= speed_max",
            ("speed_min", "speed_init", "speed_max"),
        ),
        (
            v["catch_range"] < v["radar_range"],
            "catch_range < radar_range",
            ("catch_range", "radar_range"),
        ),
        (
            (v["catch_angle"] > 0) & (v["catch_angle"] <= math.pi),
            "0 < catch_angle <= pi",
            ("catch_angle",),
        ),
        (v["roll_max"] < math.pi / 2, "roll_max < pi/2", ("roll_max",)),
        (v["spawn_scatter"] <= 1, "spawn_scatter <= 1", ("spawn_scatter",)),
    ]
    for ok, rule, names in checks:
        if not bool(jnp.all(ok)):
            got = ", ".join(f"{name} {values[name]}" for name in names)
            raise ValueError(f"EnvParams violates {rule}: got {got}")
    return params
