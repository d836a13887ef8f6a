"""How a trained policy wins and loses: for each side assignment against an opponent, win /
loss / draw counts, episode length, UAVs alive at the end and how each camp's UAVs were lost
(caught, or out of the arena), how many of the catches were trades (the caught UAV had its
catcher locked in the same step: head-on, each in the other's pursuit cone), and how close the
camps came: the nearest pair of enemies over the episode, and the episodes in which no UAV
ever had an enemy within radar range. The policy and its opponent are each a run directory,
zoo:NAME, a policy file or (the opponent) a reference policy.

    python experiments/outcomes.py runs/train --opponent random --episodes 200
    python experiments/outcomes.py zoo:smfmarl-seed0 --opponent zoo:maddpg-seed0
"""

from __future__ import annotations

import dataclasses
import sys

import jax
import jax.numpy as jnp
import tyro


@dataclasses.dataclass(frozen=True)
class Args:
    policy: tyro.conf.Positional[str]  # a run directory, zoo:NAME or a policy file
    opponent: str = "random"  # random, pursuit, evade, or a trained policy as `policy`
    episodes: int = 200  # per side assignment
    seed: int = 7


def outcomes(env, params, red, blue, keys, learner_team: int) -> dict[str, float]:
    """Means over episodes, from the learner's side (team `learner_team`); the "not won" entries
    are over the episodes the learner did not win."""
    from jaxswarm.evaluation.rollout import play_episode

    mine = env.team_ids == learner_team

    def one(key):
        traj = play_episode(env, params, red, blue, key)
        last = jax.tree.map(lambda x: x[-1], traj.states)
        gone = ~last.alive
        outside = jnp.any(jnp.abs(last.pos) > params.arena_half_size, axis=-1)  # dead stay put
        # opponents alive at the end beyond radar range of every alive learner UAV
        dist = jnp.linalg.norm(last.pos[:, None] - last.pos[None], axis=-1)
        near = (dist < params.radar_range) & (last.alive & mine)[None, :]
        unseen = last.alive & ~mine & ~jnp.any(near, axis=-1)
        # the closest two alive enemies came over the episode
        pos, alive = traj.states.pos, traj.states.alive  # [T + 1, n, ...]
        gap = jnp.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)
        enemies = (mine[:, None] != mine[None, :]) & alive[:, :, None] & alive[:, None, :]
        closest = jnp.min(jnp.where(enemies, gap, jnp.inf))
        # caught in a step in which the caught UAV also locked one of its catchers
        catchers = traj.locks == 2  # [T, catcher, caught]
        traded = jnp.any(catchers & (jnp.swapaxes(traj.locks, 1, 2) >= 1), axis=(0, 1))
        met = closest < params.radar_range
        ends = (traj.winner, traj.length, last.alive, gone & outside, gone & ~outside)
        return *ends, unseen, traded, closest, met

    played = jax.jit(jax.vmap(one))(keys)
    winner, length, alive, out, caught, unseen, traded, closest, met = played
    mean = lambda x, rows, eps=slice(None): round(float(jnp.mean(jnp.sum(x[eps][:, rows], -1))), 2)
    lost = winner != learner_team
    some_lost = bool(lost.any())
    return {
        "wins": int(jnp.sum(winner == learner_team)),
        "losses": int(jnp.sum(winner == 1 - learner_team)),
        "draws": int(jnp.sum(winner == -1)),
        "length": round(float(jnp.mean(length)), 1),
        "alive at the end (learner, opponent)": (mean(alive, mine), mean(alive, ~mine)),
        "caught (learner, opponent)": (mean(caught, mine), mean(caught, ~mine)),
        "left the arena (learner, opponent)": (mean(out, mine), mean(out, ~mine)),
        "caught while locking a catcher (learner, opponent)": (
            mean(traded, mine),
            mean(traded, ~mine),
        ),
        "closest enemies (m, mean)": round(float(jnp.mean(closest)), 1),
        "never within radar range (episodes)": int(jnp.sum(~met)),
        "never within radar range, drawn (episodes)": int(jnp.sum(~met & (winner == -1))),
        "not won: alive at the end (learner, opponent)": (
            (mean(alive, mine, lost), mean(alive, ~mine, lost)) if some_lost else None
        ),
        "not won: opponents alive out of every learner UAV's radar range": (
            mean(unseen, ~mine, lost) if some_lost else None
        ),
    }


def main(args: Args) -> dict:
    from jaxswarm.cli import RenderConfig, render_game

    # the trained policies' game, and clear errors for a bad source
    env, env_params, learner, rival = render_game(RenderConfig(args.policy, args.opponent))
    keys = jax.random.split(jax.random.key(args.seed), args.episodes)
    result = {
        "learner red": outcomes(env, env_params, learner, rival, keys, 0),
        "learner blue": outcomes(env, env_params, rival, learner, keys, 1),
    }
    for side, r in result.items():
        print(f"{side} vs {args.opponent}: " + ", ".join(f"{k} {v}" for k, v in r.items()))
    return result


if __name__ == "__main__":
    try:
        main(tyro.cli(Args))
    except (ValueError, FileNotFoundError) as err:
        print(f"outcomes: error: {err}", file=sys.stderr)
        sys.exit(2)
