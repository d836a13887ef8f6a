"""Cost of one update against team size: every registered algorithm at 5, 15, 50 and 100 UAVs a
side, with its default settings and the trainer's batch, and two SMFMARL variants beside its
default agent view: the team view (docs/model.md §2.3) and the agent view's every-member critic. An
off-policy update is one gradient step on `replay.batch_size` team transitions (the trainer
makes `replay.updates_per_rollout` of them per collection phase); an on-policy update is the
whole learning of one phase: its epochs and minibatches over `collect.rollout_len` x
`collect.num_envs` team transitions.

Each (algorithm, team size) update is compiled (its compile time reported), run once, then timed
`--repeats` times (best taken). Memory is XLA's figure for the compiled update: the temporary
buffers plus its arguments and outputs (parameters, optimiser state, batch). Mean field exists
so that the critic's cost need not grow with the team as the joint-action critics' (MADDPG,
SQDDPG) do; the ratio of the update time at the largest to the smallest-but-one size, against
the ratio of team sizes, says whether an algorithm's cost grows faster than linearly.

    python experiments/bench_scaling.py                          # every algorithm, 5 15 50 100
    python experiments/bench_scaling.py --algos smfmarl maddpg --out docs/bench_scaling.json \
        --plot docs/bench_scaling.png
    python experiments/bench_scaling.py --replot docs/bench_scaling.json   # its plot, again
"""

from __future__ import annotations

import dataclasses
import json
import platform
import time

import jax
import jax.numpy as jnp
import tyro

from jaxswarm.algos import TeamBatch
from jaxswarm.algos.onpolicy import OnPolicyConfig
from jaxswarm.env import GLOBAL_DIM, PursuitEvasion
from jaxswarm.training.config import ALGORITHMS, TrainConfig

# variants beside the registered algorithms: name -> (algorithm, its section's overrides)
VARIANTS = {
    "smfmarl-team": ("smfmarl", {"critic_view": "team"}),
    "smfmarl-all": ("smfmarl", {"critic_members": "all"}),
}


@dataclasses.dataclass(frozen=True)
class Args:
    algos: tuple[str, ...] = (*sorted(ALGORITHMS), *VARIANTS)
    sizes: tuple[int, ...] = (5, 15, 50, 100)
    repeats: int = 5
    out: str | None = None  # optional JSON file for the figures
    plot: str | None = None  # optional PNG of update time against team size
    replot: str | None = None  # plot every algorithm of this saved JSON instead of measuring


def random_batch(key, lead: tuple[int, ...], n: int, obs_dim: int, state_dim: int) -> TeamBatch:
    """Random team transitions of leading shape `lead`, every UAV alive (the most work per
    update)."""
    keys = jax.random.split(key, 5)
    alive = jnp.ones((*lead, n), bool)
    return TeamBatch(
        obs=jax.random.normal(keys[0], (*lead, n, obs_dim)),
        state=jax.random.normal(keys[1], (*lead, state_dim)),
        actions=jax.random.uniform(keys[2], (*lead, n, 2), minval=-1, maxval=1),
        alive=alive,
        reward=jnp.ones(lead),
        agent_reward=jnp.ones((*lead, n)) / n,
        terminated=jnp.zeros(lead),
        next_obs=jax.random.normal(keys[3], (*lead, n, obs_dim)),
        next_state=jax.random.normal(keys[4], (*lead, state_dim)),
        next_alive=alive,
        clock=jnp.full(lead, 0.5),
        next_clock=jnp.full(lead, 0.49),
        weights=jnp.ones(lead),
        last_actions=jnp.zeros((*lead, n, 3)) if len(lead) == 2 else None,
    )


def measure(name: str, n: int, repeats: int) -> dict:
    """Compile, memory and best update time of algorithm `name` at `n` UAVs a side."""
    config = TrainConfig()
    env = PursuitEvasion(n, n, config.env.n_obs, config.env.n_obs_allies)
    state_dim = env.n_agents * GLOBAL_DIM
    section, changes = VARIANTS.get(name, (name, {}))
    algo_config = dataclasses.replace(getattr(config, section), **changes)
    algo = algo_config.build(env.obs_dim, state_dim, n)
    algo_state = algo.init(jax.random.key(0))
    steps = algo_config.rollout_steps(config.collect.rollout_len, config.env.max_steps)
    phase = (steps, config.collect.num_envs)
    lead = phase if algo.on_policy else (config.replay.batch_size,)
    batch = random_batch(jax.random.key(1), lead, n, env.obs_dim, state_dim)
    key = jax.random.key(2)
    t0 = time.perf_counter()
    progress = jnp.float32(0.5)
    compiled = jax.jit(algo.update).lower(algo_state, batch, key, progress).compile()
    compile_s = time.perf_counter() - t0
    memory = compiled.memory_analysis()
    mib = None
    if memory is not None:
        total = memory.temp_size_in_bytes + memory.argument_size_in_bytes
        mib = (total + memory.output_size_in_bytes - memory.alias_size_in_bytes) / 2**20
    jax.block_until_ready(compiled(algo_state, batch, key, progress))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(algo_state, batch, key, progress))
        best = min(best, time.perf_counter() - t0)
    return {"ms_per_update": 1000 * best, "compile_s": compile_s, "memory_mib": mib}


def main(args: Args) -> dict:
    if args.replot:
        with open(args.replot) as f:
            results = json.load(f)["results"]
        plot(results, args.plot or args.replot.removesuffix(".json") + ".png")
        return results
    print(f"devices: {jax.devices()}; {platform.processor() or platform.machine()}")
    config = TrainConfig()
    phase = config.collect.rollout_len * config.collect.num_envs
    print(
        f"one update, each algorithm's default settings: off policy a step on "
        f"{config.replay.batch_size} team transitions, on policy a phase's epochs on {phase}"
    )
    results = {}
    for name in args.algos:
        results[name] = {}
        for n in args.sizes:
            r = measure(name, n, args.repeats)
            results[name][n] = r
            memory = f"{r['memory_mib']:.0f} MiB" if r["memory_mib"] is not None else "n/a"
            print(
                f"{name:12s} {n:4d} a side: {r['ms_per_update']:8.1f} ms/update, {memory}, "
                f"compiled in {r['compile_s']:.1f} s",
                flush=True,
            )
    if len(args.sizes) >= 2:
        low, high = (args.sizes[1], args.sizes[-1]) if len(args.sizes) > 2 else args.sizes
        print(f"\nupdate time {high} / {low} a side (team sizes: x{high / low:.2f}):")
        for name in args.algos:
            ratio = results[name][high]["ms_per_update"] / results[name][low]["ms_per_update"]
            verdict = "at most linear" if ratio <= high / low else "faster than linear"
            results[name]["ratio"] = {"sizes": [low, high], "time_ratio": ratio}
            print(f"{name:12s} x{ratio:.2f} ({verdict})")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"args": dataclasses.asdict(args), "results": results}, f, indent=2)
    if args.plot:
        plot(results, args.plot)
    return results


def plot(results: dict, path: str) -> None:
    """Update time against team size, one line per algorithm (on policy dashed: one phase)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, by_size in results.items():
        by_size = {str(n): r for n, r in by_size.items()}  # sizes are str keys in JSON
        sizes = sorted(int(n) for n in by_size if n.isdigit())
        ms = [by_size[str(n)]["ms_per_update"] for n in sizes]
        on_policy = issubclass(ALGORITHMS[VARIANTS.get(name, (name,))[0]], OnPolicyConfig)
        ax.plot(sizes, ms, "o--" if on_policy else "o-", label=name)
    ax.set(xscale="log", yscale="log", xlabel="UAVs a side", ylabel="ms per update")
    ax.set_title("one update (solid, off policy: one step; dashed, on policy: one phase)")
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main(tyro.cli(Args))
