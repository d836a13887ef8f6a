"""Environment throughput against team size: the dense pair table against the grid neighbour
search, 5 to 500 UAVs a side, in the default arena and in the density-scaled one.

Each setting is a jitted `lax.scan` of `--steps` steps over `--width` vmapped envs (`VecEnv`:
random actions, automatic reset, observations and rewards summed so nothing is dead code), the
two searches timed in turn (`bench_env.time_interleaved`: best of `--repeats` rounds). The
games:
- `default`: the 2 km arena, formation starts (the game the trainer plays);
- `scaled`: the arena's half-size times sqrt(n / 15) (`jaxswarm.env.density_scaled`),
  formation starts;
- `scaled-scattered`: that arena with scattered starts (UAVs uniform over the arena: its
  density everywhere, which is what the grid search is for).
The grid's figure also gives the share of steps that fell back to the dense table (a row of
three cells held more than `--capacity` UAVs), and the cost per UAV (microseconds per UAV-step).

    python experiments/bench_swarm.py --out docs/bench_swarm.json --plot docs/bench_swarm.png
    python experiments/bench_swarm.py --replot docs/bench_swarm.json
"""

from __future__ import annotations

import dataclasses
import json
import platform

import jax
import jax.numpy as jnp
import tyro
from bench_env import time_interleaved

from jaxswarm.env import EnvParams, PursuitEvasion, VecEnv, density_scaled

GAMES = ("default", "scaled", "scaled-scattered")


@dataclasses.dataclass(frozen=True)
class Args:
    sizes: tuple[int, ...] = (5, 15, 50, 100, 200, 500)
    games: tuple[str, ...] = GAMES
    width: int = 8  # envs
    steps: int = 50
    repeats: int = 3
    capacity: int = 16  # the grid's window capacity (PursuitEvasion)
    out: str | None = None  # optional JSON file for the figures
    plot: str | None = None  # optional PNG of the cost per UAV against team size
    replot: str | None = None  # plot this saved JSON instead of measuring


def game_params(game: str, n: int) -> EnvParams:
    params = EnvParams()
    if game.startswith("scaled"):
        params = density_scaled(params, n)
    return params.replace(spawn_scatter=1.0 if game.endswith("scattered") else 0.0)


def rollout(env: PursuitEvasion, params: EnvParams, width: int, steps: int):
    """A jitted function of a key: (the sum that keeps the work alive, steps on the dense
    table)."""
    venv = VecEnv(env, width)

    def run(key):
        key, key_reset, key_t = jax.random.split(key, 3)
        obs, state = venv.reset(key_reset, params)
        state = state.replace(t=jax.random.randint(key_t, (width,), 0, params.max_steps))

        def body(carry, key):
            state, acc, dense = carry
            key_act, key_step = jax.random.split(key)
            actions = jax.random.uniform(key_act, (width, env.n_agents, 2), minval=-1, maxval=1)
            obs, state, reward, done, info = venv.step(key_step, state, actions, params)
            acc = acc + jnp.sum(obs) + jnp.sum(reward) + jnp.sum(done)
            return (state, acc, dense + jnp.sum(info["dense_pairs"])), None

        init = (state, jnp.sum(obs), jnp.zeros((), jnp.int32))
        (_, acc, dense), _ = jax.lax.scan(body, init, jax.random.split(key, steps))
        return acc, dense

    return jax.jit(run)


def measure(args: Args) -> list[dict]:
    rows = []
    for n in args.sizes:
        for game in args.games:
            params = game_params(game, n)
            envs = {
                "dense": PursuitEvasion(n, n, search="dense"),
                "grid": PursuitEvasion(n, n, search="grid", capacity=args.capacity),
            }
            fns = {k: rollout(e, params, args.width, args.steps) for k, e in envs.items()}
            timed = time_interleaved(fns, args.width, args)
            _, dense_steps = fns["grid"](jax.random.key(0))
            row = {"n": n, "game": game, "half_size": float(params.arena_half_size)}
            for k, res in timed.items():
                row[k] = res["steps_per_s"]
                row[f"{k}_us_per_uav"] = 1e6 / (res["steps_per_s"] * 2 * n)
            row["fallback"] = int(dense_steps) / (args.width * args.steps)
            row["speedup"] = row["grid"] / row["dense"]
            rows.append(row)
            print(
                f"{n:>4} {game:>17} {row['dense']:>11,.0f} {row['grid']:>11,.0f}"
                f" {row['speedup']:>7.2f} {row['fallback']:>8.2f}"
                f" {row['dense_us_per_uav']:>9.3f} {row['grid_us_per_uav']:>9.3f}",
                flush=True,
            )
    return rows


def plot(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for game, style in zip(GAMES, ("o-", "s--", "^:")):
        sub = [r for r in rows if r["game"] == game]
        if not sub:
            continue
        n = [r["n"] for r in sub]
        for search, color in (("dense", "tab:blue"), ("grid", "tab:orange")):
            axes[0].plot(n, [r[search] for r in sub], style, color=color, label=f"{search}, {game}")
            axes[1].plot(n, [r[f"{search}_us_per_uav"] for r in sub], style, color=color)
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    plain = FuncFormatter(lambda value, _: f"{value:,.0f}" if value >= 1 else f"{value:g}")
    sizes = sorted({r["n"] for r in rows})
    for ax, label in zip(axes, ("env-steps/s", "µs per UAV-step")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(sizes)  # the sizes measured, as plain numbers (not 6×10¹)
        ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_formatter(plain)
            axis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("UAVs a side")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("Environment throughput against team size: dense table and grid search")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(args: Args) -> None:
    if args.replot:
        with open(args.replot) as f:
            plot(json.load(f)["rows"], args.plot or args.replot.replace(".json", ".png"))
        return
    print(f"{jax.devices()[0].device_kind}, {platform.processor() or platform.machine()}")
    print(f"{args.width} envs, {args.steps} steps, grid capacity {args.capacity} (env-steps/s)")
    print("   n              game       dense        grid   grid/  fallback  dense µs   grid µs")
    print("                                                 dense           per UAV   per UAV")
    rows = measure(args)
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"args": dataclasses.asdict(args), "rows": rows}, f, indent=1)
    if args.plot:
        plot(rows, args.plot)


if __name__ == "__main__":
    main(tyro.cli(Args))
