"""A training run's configuration: one frozen dataclass per concern, nested in `TrainConfig`.

`TrainConfig()` is what `jaxswarm train` runs: the settings under which SMFMARL learns the
15v15 game by self-play (docs/design.md, "Defaults"). `jaxswarm.training.presets` holds the paper's
own settings. The CLI is generated from these dataclasses (tyro): a field `x` of a section `s`
is the flag `--s.x`, e.g. `--replay.batch-size 64` or `--smfmarl.num-coalitions 5`.

    config = TrainConfig(total_env_steps=1_000_000, env=EnvConfig(team_size=5))
    config = override(config, {"collect.num_envs": 16, "smfmarl.head_width": 64})

Every algorithm section is a field of `TrainConfig` named after the algorithm; that field is
the registry (`ALGORITHMS`): adding an algorithm is its own module and one line here.
"""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace
from typing import Any, Literal

from jaxswarm.algos import (
    COMAConfig,
    IPPOConfig,
    MADDPGConfig,
    MAPPOConfig,
    MFACConfig,
    MFQConfig,
    QMIXConfig,
    SMFMARLConfig,
    SQDDPGConfig,
)
from jaxswarm.algos.base import INT32, AlgorithmConfig, check_config, check_types
from jaxswarm.env import N_OBS, N_OBS_ALLIES, TEAM_SIZE, EnvParams

SELECTION_RIVALS = ("random", "pursuit")  # the reference policies a policy is selected on
# seed offsets of a run's evaluation episodes, each chunk's and the end-of-run ones; its keys
# are jax.random.key(seed + offset) of int32 seeds, so the seeds that give distinct runs end
# below the largest int32 less the largest offset
EVAL_STREAM, FINAL_STREAM, RESELECT_STREAM = 10_000, 20_000, 30_000
MAX_SEED = INT32[1] - RESELECT_STREAM
PER_ALPHA, PER_BETA = 0.6, 0.4  # prioritised replay: priority exponent, initial IS exponent


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The game and the training reward. The defaults are the env's own (`jaxswarm.env`:
    `TEAM_SIZE`, `N_OBS`, `N_OBS_ALLIES` and `EnvParams`), whose other constants a run keeps.

    Attributes:
        team_size: UAVs a side.
        max_steps: decision steps per episode (EnvParams.max_steps).
        n_obs: nearest enemies in an observation.
        n_obs_allies: nearest allies in an observation.
        advantage_weight: weight of eq. 18's advantage term in the reward (EnvParams).
        advantage_range: R > 0 puts R in place of D_catch in eq. 18's last factor
            (D_catch - dr) / D_catch, so that the term is positive within radar range; 0 keeps
            it as written (EnvParams; docs/design.md). Win / loss / draw do not depend on it.
        reward_scale: multiplies the team reward (sum over a camp's agents) before learning.
        arena: fixed (EnvParams' 2 km square) or density_scaled (grown with team_size to
            15v15's UAVs per unit area, `jaxswarm.env.density_scaled`; large swarms then
            search their neighbours on a grid, `PursuitEvasion`).
    """

    team_size: int = TEAM_SIZE
    max_steps: int = EnvParams.max_steps
    n_obs: int = N_OBS
    n_obs_allies: int = N_OBS_ALLIES
    advantage_weight: float = EnvParams.advantage_weight
    advantage_range: float = EnvParams.advantage_range
    reward_scale: float = 0.1
    arena: Literal["fixed", "density_scaled"] = "fixed"

    def __post_init__(self):
        check_config(
            self,
            "env",
            [
                (self.team_size >= 1, "team_size must be >= 1"),
                (self.max_steps >= 1, "max_steps must be >= 1"),
                (
                    1 <= self.n_obs <= self.team_size,
                    f"n_obs must be in [1, team_size = {self.team_size}]",
                ),
                (
                    0 <= self.n_obs_allies <= self.team_size - 1,
                    f"n_obs_allies must be in [0, team_size - 1 = {self.team_size - 1}]",
                ),
                (self.advantage_range >= 0, "advantage_range must be >= 0 (0: eq. 18 as written)"),
                (self.reward_scale > 0, "reward_scale must be > 0"),
            ],
        )


@dataclasses.dataclass(frozen=True)
class CollectConfig:
    """Collection: vmapped envs stepped by a `lax.scan` between learning phases.

    Attributes:
        num_envs: parallel envs (even: the learner plays red in half, blue in the other half).
        rollout_len: steps per env collected between learning phases of an off-policy
            algorithm (an on-policy algorithm's phase is its own `rollout_len`: whole
            episodes).
        warmup_env_steps: env steps of uniform random learner actions (the algorithm's
            `random_act`) before learning starts.
    """

    num_envs: int = 64
    rollout_len: int = 8
    warmup_env_steps: int = 10_000

    def __post_init__(self):
        check_config(
            self,
            "collect",
            [
                (self.num_envs >= 2 and self.num_envs % 2 == 0, "num_envs must be even and >= 2"),
                (self.rollout_len >= 1, "rollout_len must be >= 1"),
                (self.warmup_env_steps >= 0, "warmup_env_steps must be >= 0"),
            ],
        )


@dataclasses.dataclass(frozen=True)
class ReplayConfig:
    """The one replay buffer of both camps (flashbax).

    Attributes:
        buffer_size: capacity in team transitions.
        batch_size: team transitions per update (even: each sampled env step gives two).
        updates_per_rollout: gradient updates after each collection phase.
        prioritised: prioritised replay (α 0.6, β annealed from 0.4 to 1: docs/model.md §2.4).
    """

    buffer_size: int = 500_000
    batch_size: int = 64
    updates_per_rollout: int = 16
    prioritised: bool = False

    def __post_init__(self):
        check_config(
            self,
            "replay",
            [
                (self.buffer_size >= 2, "buffer_size must be >= 2"),
                (
                    self.batch_size >= 2 and self.batch_size % 2 == 0,
                    "batch_size must be even, >= 2",
                ),
                (self.batch_size <= self.buffer_size, "batch_size must be <= buffer_size"),
                (self.updates_per_rollout >= 0, "updates_per_rollout must be >= 0"),
            ],
        )


@dataclasses.dataclass(frozen=True)
class SelfPlayConfig:
    """Self-play: the learner plays both camps against frozen copies of itself.

    Attributes:
        interval: env steps between replacements of a frozen opponent.
        pool: frozen snapshots played at once; the envs of each side assignment are split
            into that many groups, one snapshot each. With 2 or more, snapshot 0 stays the
            initial policy and replacements cycle through the others (1: the paper's single
            frozen copy).
        exploring_starts: the fraction of training episodes (drawn per episode) that start
            scattered over the arena (EnvParams.spawn_scatter) instead of in the two facing
            formations, so that the policy also meets the arena edge and empty radar.
            Evaluation always plays the formation start.
    """

    interval: int = 100_000
    pool: int = 4
    exploring_starts: float = 0.5

    def __post_init__(self):
        check_config(
            self,
            "selfplay",
            [
                (self.interval >= 1, "interval must be >= 1"),
                (self.pool >= 1, "pool must be >= 1"),
                (0.0 <= self.exploring_starts <= 1.0, "exploring_starts must be in [0, 1]"),
            ],
        )


@dataclasses.dataclass(frozen=True)
class SelectConfig:
    """Evaluation during and after training, and the choice of the run's output policy.

    After every chunk the latest policy plays `eval_episodes` episodes (both sides) against the
    frozen opponent and the reference policies `random` and `pursuit`. The run keeps the
    policies of the `candidates` best-scoring chunks; at the end each candidate plays
    `final_eval_episodes` fresh episodes per reference policy, and the best there is the output
    (what checkpoints keep as "policy" and `load_policy` returns); `final.json` scores it on
    episodes of its own.

    Attributes:
        eval_episodes: episodes per opponent of a chunk's evaluation (even).
        final_eval_episodes: episodes per opponent of the re-selection and of the final
            evaluation (even).
        candidates: chunks' policies kept for the re-selection (1: the best-evaluated chunk's,
            no re-selection; 0: no selection, the output is the last chunk's policy).
        score: how the win rates against `random` and `pursuit` make one score: min_win_rate
            (the worse of the two: a policy must beat both) or mean_win_rate.
    """

    eval_episodes: int = 32
    final_eval_episodes: int = 200
    candidates: int = 8
    score: Literal["min_win_rate", "mean_win_rate"] = "min_win_rate"

    def __post_init__(self):
        even = lambda x: x >= 2 and x % 2 == 0
        check_config(
            self,
            "select",
            [
                (even(self.eval_episodes), "eval_episodes must be even and >= 2"),
                (even(self.final_eval_episodes), "final_eval_episodes must be even and >= 2"),
                (self.candidates >= 0, "candidates must be >= 0"),
            ],
        )


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """A training run (`jaxswarm.run`, `jaxswarm train`).

    Attributes:
        algo: the algorithm (smfmarl, mfac, maddpg, sqddpg, qmix, mfq, coma, mappo or ippo); its
            section below holds its hyper-parameters.
        total_env_steps: env steps to collect, rounded up to whole chunks when the config is
            built (4,000,000 becomes 4,014,080 at the defaults): the config, and config.json,
            hold the count the run makes, so no two values give one run.
        chunk_env_steps: env steps per compiled chunk (then evaluation, metrics, checkpoint),
            rounded up to whole collection phases the same way (50,000 becomes 50,176).
        checkpoint_every: chunks between checkpoints (the last chunk is always saved).
        seed: the first seed; the run covers `seed .. seed + num_seeds - 1`.
        num_seeds: seeds run at once, vmapped.
        out: the run directory.
        resume: continue the run in `out` from its last checkpoint.
        devices: devices the run is spread over (0: every device there): whole seeds a
            device when they divide num_seeds, else data parallel over envs, replay items and
            each batch (`jaxswarm.training.sharding`); a run may resume on another count.
        env, collect, replay, selfplay, select: the run's sections (below).
        smfmarl, mfac, maddpg, sqddpg, qmix, mfq, coma, mappo, ippo: the algorithms' sections, one
            each: the registry (ALGORITHMS).
    """

    algo: str = "smfmarl"
    total_env_steps: int = 4_000_000
    chunk_env_steps: int = 50_000
    checkpoint_every: int = 5
    seed: int = 0
    num_seeds: int = 1
    out: str = "runs/train"
    resume: bool = False
    devices: int = 0
    env: EnvConfig = dataclasses.field(default_factory=EnvConfig)
    collect: CollectConfig = dataclasses.field(default_factory=CollectConfig)
    replay: ReplayConfig = dataclasses.field(default_factory=ReplayConfig)
    selfplay: SelfPlayConfig = dataclasses.field(default_factory=SelfPlayConfig)
    select: SelectConfig = dataclasses.field(default_factory=SelectConfig)
    smfmarl: SMFMARLConfig = dataclasses.field(default_factory=SMFMARLConfig)
    mfac: MFACConfig = dataclasses.field(default_factory=MFACConfig)
    maddpg: MADDPGConfig = dataclasses.field(default_factory=MADDPGConfig)
    sqddpg: SQDDPGConfig = dataclasses.field(default_factory=SQDDPGConfig)
    qmix: QMIXConfig = dataclasses.field(default_factory=QMIXConfig)
    mfq: MFQConfig = dataclasses.field(default_factory=MFQConfig)
    coma: COMAConfig = dataclasses.field(default_factory=COMAConfig)
    mappo: MAPPOConfig = dataclasses.field(default_factory=MAPPOConfig)
    ippo: IPPOConfig = dataclasses.field(default_factory=IPPOConfig)

    def __post_init__(self):
        half = self.collect.num_envs // 2
        replayed = self.collect.num_envs * self.collect.rollout_len  # an off-policy phase
        check_config(
            self,
            "",
            [
                (self.algo in ALGORITHMS, f"algo must be one of {sorted(ALGORITHMS)}"),
                (self.total_env_steps >= 1, "total_env_steps must be >= 1"),
                (
                    0 <= self.seed <= MAX_SEED - self.num_seeds,
                    f"seed must be in [0, {MAX_SEED} - num_seeds = {MAX_SEED - self.num_seeds}]",
                ),
                (self.chunk_env_steps >= 1, "chunk_env_steps must be >= 1"),
                (self.checkpoint_every >= 1, "checkpoint_every must be >= 1"),
                (self.num_seeds >= 1, "num_seeds must be >= 1"),
                (self.devices >= 0, "devices must be >= 0 (0: every device)"),
                (
                    self.replay.buffer_size >= 2 * replayed,
                    "replay.buffer_size must hold one collection phase, 2 * collect.num_envs "
                    f"* collect.rollout_len = {2 * replayed} team transitions",
                ),
            ],
        )
        check_config(
            self,
            "",
            [
                (
                    self.num_chunks * self.steps_per_chunk <= INT32[1],
                    f"total_env_steps must be <= {INT32[1]} - chunk_env_steps once rounded up "
                    "to whole chunks (the env-step counter is an int32)",
                )
            ],
        )
        # the counts the run makes, as its programs round them (see the fields' docs)
        object.__setattr__(self, "chunk_env_steps", self.steps_per_chunk)
        object.__setattr__(self, "total_env_steps", self.num_chunks * self.steps_per_chunk)
        algo = self.algo_config
        checks = algo.run_checks(self.steps_per_iteration, self.env.max_steps)
        check_config(algo, self.algo, checks)
        check_config(
            self,
            "",
            [
                (
                    half % self.selfplay.pool == 0,
                    f"selfplay.pool must divide collect.num_envs / 2 = {half}",
                )
            ],
        )

    @property
    def algo_config(self) -> Any:
        return getattr(self, self.algo)

    @property
    def rollout_len(self) -> int:
        """Steps per env of a collection phase (`AlgorithmConfig.rollout_steps`)."""
        return self.algo_config.rollout_steps(self.collect.rollout_len, self.env.max_steps)

    @property
    def steps_per_iteration(self) -> int:
        return self.collect.num_envs * self.rollout_len

    @property
    def iterations_per_chunk(self) -> int:
        return max(1, math.ceil(self.chunk_env_steps / self.steps_per_iteration))

    @property
    def steps_per_chunk(self) -> int:
        return self.iterations_per_chunk * self.steps_per_iteration

    @property
    def num_chunks(self) -> int:
        return max(1, math.ceil(self.total_env_steps / self.steps_per_chunk))

    @property
    def num_iterations(self) -> int:
        """Collection-and-learning iterations in the whole run."""
        return self.num_chunks * self.iterations_per_chunk

    @property
    def num_updates(self) -> int:
        """Updates in the whole run of an off-policy algorithm: every iteration after the
        warm-up makes replay.updates_per_rollout (an on-policy one makes one update call per
        iteration)."""
        warm = math.ceil(self.collect.warmup_env_steps / self.steps_per_iteration)
        return max(self.num_iterations - warm, 0) * self.replay.updates_per_rollout


# name -> config class: the algorithm sections of TrainConfig
ALGORITHMS: dict[str, type[AlgorithmConfig]] = {
    f.name: f.default_factory
    for f in dataclasses.fields(TrainConfig)
    if isinstance(f.default_factory, type) and issubclass(f.default_factory, AlgorithmConfig)
}


def config_to_dict(config: TrainConfig) -> dict[str, Any]:
    """A JSON-able nested dict of a config (what a run directory's config.json holds)."""
    return dataclasses.asdict(config)


def _from_dict(cls: type, data: dict[str, Any], where: str) -> Any:
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ValueError(f"unknown config fields {[where + u for u in unknown]}")
    values = {}
    for name, value in data.items():
        default = names[name].default_factory
        if dataclasses.is_dataclass(default) and isinstance(value, dict):
            value = _from_dict(default, value, f"{where}{name}.")
        elif isinstance(value, list):  # JSON has no tuples
            value = tuple(value)
        values[name] = value
    # the types first: a config.json may hold anything, and the rules compare values
    check_types(SimpleNamespace(**values), where.rstrip("."), cls)
    return cls(**values)


def config_from_dict(data: dict[str, Any]) -> TrainConfig:
    """Inverse of `config_to_dict`; ValueError naming an unknown or invalid field. Missing
    fields take their defaults."""
    return _from_dict(TrainConfig, dict(data), "")


def override(config: TrainConfig, changes: dict[str, Any]) -> TrainConfig:
    """`config` with fields replaced by dotted name, e.g. {"replay.batch_size": 32}."""
    data = config_to_dict(config)
    for name, value in changes.items():
        *path, last = name.split(".")
        node = data
        for part in path:
            if not isinstance(node.get(part), dict):
                raise ValueError(f"unknown config field {name!r}")
            node = node[part]
        if last not in node:
            raise ValueError(f"unknown config field {name!r}")
        node[last] = value
    return config_from_dict(data)
