"""Fig. 5: three consecutive steps of a coordinated manoeuvre, zoomed: in the Fig. 4 engagement
(SMFMARL red against QMIX blue, the same episode seed), the step at which the most red UAVs
hold one blue UAV in their pursuit cones at once (the earliest such step; one with a catch
first), with the step before and after.

    python experiments/paper/fig5_manoeuvre.py --profile quick   # reuses fig2's runs

Writes fig5_manoeuvre.png and fig5_manoeuvre.csv (the involved UAVs at the three steps) into
the results folder.
"""

from __future__ import annotations

import os

import numpy as np
from common import ALGORITHMS, done, engagement, parse, train, trajectory_rows, write_csv
from fig4_engagement import BASELINE

from jaxswarm.env.render import draw_state


def coordinated_step(locks: np.ndarray, n_red: int, length: int) -> tuple[int, int, np.ndarray]:
    """(step t >= 1, blue target j, bool[n_red] the red UAVs locking j at t) maximising the
    number of red UAVs locking one target, a catch breaking ties, then the earliest step."""
    best = (-1, -1, 0, 0)  # (lockers, caught, -t, j)
    for t in range(1, length + 1):
        red_on_blue = locks[t - 1, :n_red, n_red:]  # Γ of step t
        for j in range(red_on_blue.shape[1]):
            key = (int((red_on_blue[:, j] >= 1).sum()), int((red_on_blue[:, j] == 2).any()), -t, j)
            best = max(best, key)
    lockers, _, minus_t, j = best
    t = -minus_t
    return t, n_red + j, locks[t - 1, :n_red, n_red + j] >= 1


def main() -> None:
    args = parse(__doc__)
    dirs = train(args, {name: ALGORITHMS[name] for name in ("smfmarl", BASELINE)})
    env, params, traj = engagement(args, dirs["smfmarl"], dirs[BASELINE])
    locks = np.asarray(traj.locks)
    t, target, lockers = coordinated_step(locks, env.n_red, int(traj.length))
    steps = [s for s in (t - 1, t, t + 1) if 0 <= s <= int(traj.length)]
    involved = [*np.flatnonzero(lockers), target]
    if lockers.any():
        print(f"step {t}: {lockers.sum()} red UAVs lock blue UAV {target}")
    else:
        print("no red UAV held a blue one in its cone in this episode: showing its first steps")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pos = np.asarray(traj.states.pos)
    box = pos[steps][:, involved].reshape(-1, 2)
    pad = float(params.catch_range) * 1.5
    (x0, y0), (x1, y1) = box.min(0) - pad, box.max(0) + pad
    half = max(x1 - x0, y1 - y0) / 2
    centre = ((x0 + x1) / 2, (y0 + y1) / 2)
    fig, axes = plt.subplots(1, len(steps), figsize=(4.2 * len(steps), 4.4), squeeze=False)
    for ax, s in zip(axes[0], steps):
        draw_state(ax, traj.states, params, env.n_red, t=s, show_radar=False,
                   trails=pos[max(0, s - 10) : s + 1])  # fmt: skip
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        held = int((locks[s - 1, : env.n_red, target] >= 1).sum()) if s >= 1 else 0
        caught = s >= 1 and bool((locks[s - 1, : env.n_red, target] == 2).any())
        ax.set_title(
            f"t = {s}: {held} red lock blue {target}" + (", caught" if caught else ""), fontsize=9
        )
    what = "zoomed" if lockers.any() else "zoomed (no red lock in this episode)"
    fig.suptitle(
        f"Fig. 5: smfmarl (red) against {BASELINE} (blue), steps {steps[0]}-{steps[-1]} {what}",
        fontsize=11,
    )
    fig.tight_layout()
    png = os.path.join(args.folder, "fig5_manoeuvre.png")
    fig.savefig(png, dpi=120)
    plt.close(fig)
    rows = [r for r in trajectory_rows(env, traj, steps) if r["uav"] in involved]
    csv_path = os.path.join(args.folder, "fig5_manoeuvre.csv")
    write_csv(csv_path, rows)
    done([png, csv_path])


if __name__ == "__main__":
    main()
