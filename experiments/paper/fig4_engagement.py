"""Fig. 4: one engagement of trained SMFMARL (red) against a trained baseline (blue, QMIX by
default), snapshots at t = 0, 10, ..., 80 and the whole episode as an animation.

    python experiments/paper/fig4_engagement.py --profile quick   # reuses fig2's runs

Writes fig4_engagement.png (the snapshots), fig4_engagement.gif and fig4_engagement.csv (every
UAV's position, heading and state at each snapshot step) into the results folder.
"""

from __future__ import annotations

import os

from common import ALGORITHMS, OUTCOME, done, engagement, parse, train, trajectory_rows, write_csv

from jaxswarm.env.render import save_animation, save_snapshots

BASELINE = "qmix"


def main() -> None:
    args = parse(__doc__)
    dirs = train(args, {name: ALGORITHMS[name] for name in ("smfmarl", BASELINE)})
    env, params, traj = engagement(args, dirs["smfmarl"], dirs[BASELINE])
    length = int(traj.length)
    times = [t for t in range(0, 81, 10) if t <= length]
    print(
        f"smfmarl (red) against {BASELINE} (blue): {OUTCOME[int(traj.winner)]} after {length} steps"
    )
    png = os.path.join(args.folder, "fig4_engagement.png")
    gif = os.path.join(args.folder, "fig4_engagement.gif")
    csv_path = os.path.join(args.folder, "fig4_engagement.csv")
    save_snapshots(
        png, traj.states, params, env.n_red, times,
        title=f"Fig. 4: smfmarl (red) against {BASELINE} (blue), {OUTCOME[int(traj.winner)]} "
        f"after {length} steps",
    )  # fmt: skip
    save_animation(gif, traj.states, params, env.n_red, length=length, every=2)
    write_csv(csv_path, trajectory_rows(env, traj, times))
    done([png, gif, csv_path])


if __name__ == "__main__":
    main()
