"""The credit view: each UAV's Shapley credit over one episode, from a trained run's critic.

SMFMARL learns a value v(C) for any coalition C of a camp at a step (`Algorithm.
coalition_value`: in the agent view the sum of the members' own values, in the team view the
team critic at the coalition's mean field). A UAV's Shapley credit at a step is its average
marginal contribution v(C ∪ {i}) − v(C) over random orders of the camp's alive UAVs (eq. 6),
estimated here with many more orders than training draws (`shapley.sampled_shapley`). Along
an episode this shows which UAVs the critic holds responsible for the camp's value, step by
step: the attribution the paper's method computes and never shows.

    from jaxswarm.analysis import credit
    view = credit.run_credit("runs/smfmarl", opponent="pursuit")
    credit.plot_credit(view, "credit.png")

The critic is the learner's at the run's last checkpoint; the actions are those the run's
output policy plays in the episode (`jaxswarm.load_learner` reads both).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.algos import shapley
from jaxswarm.evaluation.rollout import play_episode
from jaxswarm.training.views import read_clock


class CreditView(NamedTuple):
    """One episode of a camp, time on the leading axis (T steps played).

    Attributes:
        credit: f32[T, N] each UAV's Shapley credit at each step (0 once it is removed).
        value: f32[T] v(all alive UAVs) − v(∅), what the credits of a step sum to.
        alive: bool[T, N] before each step.
        catches: bool[T, N] the UAV caught an enemy at that step.
        losses: bool[T, N] the UAV was removed at that step (caught or out of the arena).
        winner: 0 red, 1 blue, -1 draw, -2 not over. team: the camp (0 red, 1 blue).
        title: what played against what.
    """

    credit: np.ndarray
    value: np.ndarray
    alive: np.ndarray
    catches: np.ndarray
    losses: np.ndarray
    winner: int
    team: int
    title: str


def episode_credit(
    env,
    params,
    coalition_value,
    algo_state: Any,
    policy: tuple,
    opponent: tuple,
    key: jax.Array,
    team: int = 0,
    num_samples: int = 256,
    clock: bool = False,
) -> dict[str, jax.Array]:
    """One episode of `policy` (policy_fn, params) as camp `team` against `opponent`, and the
    credit of each of the camp's UAVs at each step under `coalition_value` (as
    `Algorithm.coalition_value`) of `algo_state`. Pure and jittable; returns arrays for
    `CreditView` (T = params.max_steps, steps after the end have no UAV alive). `clock` is
    the run's `AlgorithmConfig.clock`: whether its critic read the episode clock."""
    red, blue = (policy, opponent) if team == 0 else (opponent, policy)
    traj = play_episode(env, params, red, blue, key)
    own = slice(0, env.n_red) if team == 0 else slice(env.n_red, env.n_agents)
    states = jax.tree.map(lambda x: x[:-1], traj.states)  # the state before each step
    ended = jnp.arange(traj.actions.shape[0]) >= traj.length
    alive = states.alive[:, own] & ~ended[:, None]
    obs = jax.vmap(env.observe, in_axes=(0, None))(states, params)[:, own]
    global_state = jax.vmap(env.global_state, in_axes=(0, None, None))(states, team, params)
    global_state = global_state.reshape(global_state.shape[0], -1)
    actions = traj.actions[:, own]
    clock = read_clock(states.t, params, clock)

    def step_credit(obs_t, state_t, clock_t, actions_t, alive_t, key_t):
        value = coalition_value(algo_state, obs_t, state_t, clock_t, actions_t)
        phi = shapley.sampled_shapley(value, key_t, alive_t, num_samples)
        return phi, value(alive_t) - value(jnp.zeros_like(alive_t))

    keys = jax.random.split(jax.random.fold_in(key, 1), alive.shape[0])
    phi, total = jax.vmap(step_credit)(obs, global_state, clock, actions, alive, keys)
    after = traj.states.alive[1:, own]
    return {
        "credit": phi,
        "value": jnp.where(ended, 0.0, total),
        "alive": alive,
        "catches": jnp.any(traj.locks[:, own] == 2, axis=-1),
        "losses": alive & ~after,
        "winner": traj.winner,
    }


def run_credit(
    run_dir: str,
    opponent: str = "pursuit",
    seed: int = 0,
    team: int = 0,
    num_samples: int = 256,
    seed_index: int = 0,
) -> CreditView:
    """The credit view of one episode of a trained run's output policy (camp `team`) against
    a reference policy or another run directory (`opponent`).

    Raises ValueError when the run's algorithm has no coalition critic (only SMFMARL has).
    """
    import os

    from jaxswarm.evaluation.policies import REFERENCE_POLICIES
    from jaxswarm.runs.load import load_learner, load_policy

    trainer, algo_state, policy_params = load_learner(run_dir, seed_index)
    if trainer.algo.coalition_value is None:
        raise ValueError(
            f"{run_dir} trained {trainer.config.algo}, which has no coalition critic: "
            "the credit view needs an smfmarl run"
        )
    policy = (trainer.algo.policy, policy_params)
    if opponent in REFERENCE_POLICIES:
        rival = (REFERENCE_POLICIES[opponent], None)
    else:
        rival = load_policy(opponent)
    fn = jax.jit(
        lambda state, mine, theirs, key: episode_credit(
            trainer.env,
            trainer.params,
            trainer.algo.coalition_value,
            state,
            (policy[0], mine),
            (rival[0], theirs),
            key,
            team,
            num_samples,
            trainer.config.algo_config.clock,
        )
    )
    out = jax.device_get(fn(algo_state, policy[1], rival[1], jax.random.key(seed)))
    name = os.path.basename(os.path.normpath(run_dir))
    camp = ("red", "blue")[team]
    rival_name = os.path.basename(os.path.normpath(opponent))
    return CreditView(
        credit=np.asarray(out["credit"]),
        value=np.asarray(out["value"]),
        alive=np.asarray(out["alive"]),
        catches=np.asarray(out["catches"]),
        losses=np.asarray(out["losses"]),
        winner=int(out["winner"]),
        team=team,
        title=f"{name} ({camp}) against {rival_name}, episode seed {seed}",
    )


def plot_credit(view: CreditView, path: str) -> None:
    """The credit heatmap (UAV × step, diverging around 0; grey once removed) with catches
    (black dots) and losses (crosses) marked, above the camp's total v(all) − v(∅)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = int(view.alive.any(axis=1).sum())
    credit = np.where(view.alive, view.credit, np.nan)[:steps].T  # [N, T]
    n = credit.shape[0]
    fig, (top, bottom) = plt.subplots(
        2, 1, figsize=(9, 0.28 * n + 3), sharex=True, height_ratios=[3, 1]
    )
    scale = float(np.nanmax(np.abs(credit))) if np.isfinite(credit).any() else 1.0
    cmap = plt.get_cmap("RdBu").with_extremes(bad="0.85")
    image = top.imshow(
        credit, aspect="auto", cmap=cmap, vmin=-scale, vmax=scale, interpolation="nearest"
    )
    t_catch, i_catch = np.nonzero(view.catches[:steps])
    t_loss, i_loss = np.nonzero(view.losses[:steps])
    top.scatter(t_catch, i_catch, s=18, c="black", marker="o", label="caught an enemy")
    top.scatter(t_loss, i_loss, s=30, c="black", marker="x", label="removed")
    top.set_ylabel("UAV")
    top.set_yticks(range(n))
    top.tick_params(labelsize=7)
    outcome = {0: "red won", 1: "blue won", -1: "draw", -2: "not over"}[view.winner]
    top.set_title(f"Shapley credit per UAV: {view.title} ({outcome})", fontsize=9)
    top.legend(loc="upper right", fontsize=7)
    fig.colorbar(image, ax=[top, bottom], fraction=0.03, label="credit (critic's value units)")
    bottom.plot(np.arange(steps), view.value[:steps], color="k", lw=1)
    bottom.set_ylabel("v(all) − v(∅)", fontsize=8)
    bottom.set_xlabel("step")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
