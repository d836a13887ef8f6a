"""Environment throughput: jaxswarm 15v15 against JaxMARL's and mpe2's 15v15 simple_tag.

Each JAX rollout is one jitted `lax.scan` of `--steps` steps over `width` vmapped envs with
random actions and auto-reset, its observations and rewards summed so nothing is dead code.
Compile time is measured apart from run time. mpe2 (PettingZoo, NumPy) runs one env in Python.

    python experiments/bench_env.py                      # all widths, all peers
    python experiments/bench_env.py --widths 1024 --no-mpe2
"""

from __future__ import annotations

import dataclasses
import json
import platform
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import tyro

from jaxswarm.env import AutoReset, PursuitEvasion, VecEnv


@dataclasses.dataclass(frozen=True)
class Args:
    widths: tuple[int, ...] = (1, 16, 64, 256, 1024, 4096)
    steps: int = 100
    repeats: int = 5
    n_per_side: int = 15
    jaxmarl: bool = True
    mpe2: bool = True
    mpe2_steps: int = 300
    out: str | None = None  # optional JSON file for the figures


def jaxswarm_rollout(n: int, width: int, steps: int, batched: bool = True) -> Callable:
    """`VecEnv` (batched reset; what the trainer uses) or `vmap(AutoReset)` (per-env reset).

    Episode clocks start staggered (t uniform in [0, max_steps)), so about 1% of the envs
    finish on every step, as in steady-state training; nothing is spared by aligned episodes.
    """
    env = PursuitEvasion(n_red=n, n_blue=n)
    params = env.default_params
    if batched:
        venv = VecEnv(env, width)
        step = venv.step
    else:
        step = lambda key, state, actions, params: jax.vmap(
            AutoReset(env).step, in_axes=(0, 0, 0, None)
        )(jax.random.split(key, width), state, actions, params)

    def run(key):
        key, key_reset, key_t = jax.random.split(key, 3)
        obs, state = VecEnv(env, width).reset(key_reset, params)
        state = state.replace(t=jax.random.randint(key_t, (width,), 0, params.max_steps))

        def body(carry, key):
            state, acc = carry
            key_act, key_step = jax.random.split(key)
            actions = jax.random.uniform(key_act, (width, env.n_agents, 2), minval=-1, maxval=1)
            obs, state, reward, done, info = step(key_step, state, actions, params)
            acc = acc + jnp.sum(obs) + jnp.sum(reward) + jnp.sum(done)
            return (state, acc), None

        (state, acc), _ = jax.lax.scan(body, (state, jnp.sum(obs)), jax.random.split(key, steps))
        return acc

    return jax.jit(run)


def jaxmarl_rollout(n: int, width: int, steps: int) -> Callable:
    import jaxmarl

    env = jaxmarl.make(
        "MPE_simple_tag_v3", num_good_agents=n, num_adversaries=n, action_type="Continuous"
    )
    agents = env.agents

    def run(key):
        key, key_reset = jax.random.split(key)
        obs, state = jax.vmap(env.reset)(jax.random.split(key_reset, width))

        def body(carry, key):
            state, acc = carry
            key_act, key_step = jax.random.split(key)
            keys = jax.random.split(key_act, len(agents))
            actions = {
                a: jax.random.uniform(k, (width,) + env.action_space(a).shape)
                for a, k in zip(agents, keys)
            }
            obs, state, reward, done, info = jax.vmap(env.step)(
                jax.random.split(key_step, width), state, actions
            )
            acc = acc + sum(jnp.sum(o) for o in obs.values())
            acc = acc + sum(jnp.sum(r) for r in reward.values()) + jnp.sum(done["__all__"])
            return (state, acc), None

        acc0 = sum(jnp.sum(o) for o in obs.values())
        (state, acc), _ = jax.lax.scan(body, (state, acc0), jax.random.split(key, steps))
        return acc

    return jax.jit(run)


def time_interleaved(fns: dict[str, Callable], width: int, args: Args) -> dict[str, dict]:
    """Compiles each rollout, then times them in turn, `repeats` rounds, best round each: peers
    see the same machine conditions (shared CPUs drift by 10-20% over a minute)."""
    out = {}
    for name, fn in fns.items():
        t0 = time.perf_counter()
        jax.block_until_ready(fn(jax.random.key(0)))
        out[name] = {"compile_s": time.perf_counter() - t0, "best_s": float("inf")}
    for r in range(args.repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(jax.random.key(r + 1)))
            out[name]["best_s"] = min(out[name]["best_s"], time.perf_counter() - t0)
    for res in out.values():
        res["steps_per_s"] = width * args.steps / res.pop("best_s")
    return out


def time_mpe2(n: int, args: Args) -> float:
    from mpe2 import simple_tag_v3

    env = simple_tag_v3.parallel_env(
        num_good=n, num_adversaries=n, max_cycles=args.steps, continuous_actions=True
    )
    env.reset(seed=0)
    done_steps, t0 = 0, time.perf_counter()
    while done_steps < args.mpe2_steps:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        _, _, term, trunc, _ = env.step(actions)
        done_steps += 1
        if not env.agents or all(term.values()) or all(trunc.values()):
            env.reset()
    return done_steps / (time.perf_counter() - t0)


def main(args: Args) -> None:
    n = args.n_per_side
    print(
        f"# {platform.processor() or platform.machine()}, {jax.device_count()} x "
        f"{jax.devices()[0].device_kind}, jax {jax.__version__}; {n}v{n}, "
        f"{args.steps}-step rollouts, best of {args.repeats} interleaved rounds"
    )
    results = {"jaxswarm": {}, "jaxmarl": {}, "mpe2": None}
    print(
        f"{'width':>6} {'jaxswarm VecEnv':>16} {'compile s':>9} {'vmap(AutoReset)':>16} "
        f"{'jaxmarl':>10} {'compile s':>9} {'ratio':>6} {'ratio vmap':>10}   (env-steps/s)"
    )
    for width in args.widths:
        fns = {
            "jaxswarm": jaxswarm_rollout(n, width, args.steps),
            "jaxswarm_vmap_autoreset": jaxswarm_rollout(n, width, args.steps, batched=False),
        }
        if args.jaxmarl:
            fns["jaxmarl"] = jaxmarl_rollout(n, width, args.steps)
        res = time_interleaved(fns, width, args)
        for name, r in res.items():
            results.setdefault(name, {})[width] = r
        ours, vm = res["jaxswarm"], res["jaxswarm_vmap_autoreset"]
        line = (
            f"{width:>6} {ours['steps_per_s']:>16,.0f} {ours['compile_s']:>9.1f} "
            f"{vm['steps_per_s']:>16,.0f}"
        )
        if args.jaxmarl:
            peer = res["jaxmarl"]
            line += (
                f" {peer['steps_per_s']:>10,.0f} {peer['compile_s']:>9.1f}"
                f" {ours['steps_per_s'] / peer['steps_per_s']:>6.2f}"
                f" {vm['steps_per_s'] / peer['steps_per_s']:>10.2f}"
            )
        print(line, flush=True)
    if args.mpe2:
        mpe2 = time_mpe2(n, args)
        results["mpe2"] = mpe2
        best = max(r["steps_per_s"] for r in results["jaxswarm"].values())
        print(
            f"mpe2 (1 env, Python): {mpe2:,.1f} steps/s; jaxswarm best / mpe2 = {best / mpe2:,.0f}x"
        )
        if 1024 in results["jaxswarm"]:
            print(
                f"jaxswarm @1024 / mpe2 = {results['jaxswarm'][1024]['steps_per_s'] / mpe2:,.0f}x"
            )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main(tyro.cli(Args))
