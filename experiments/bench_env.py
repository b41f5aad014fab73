"""Environment throughput: env-steps per second of the vmapped NavEnv under `lax.scan`.

    python experiments/bench_env.py                      # N = 256, 1024, 4096 at stages 1, 4, 7
    python experiments/bench_env.py --num-envs 1024 --stages 7 --steps 200 --repeats 5

Random actions uniform over the action space, auto-reset on, after compilation. Each cell of the table
is the best of `--repeats` timed runs of `--steps` steps (the median is printed beside it: this VM's
timings are noisy). Compile time is that of the first call of the scanned rollout.
"""

from __future__ import annotations

import os
import sys

# One XLA CPU device per core (set before JAX starts): the environments are split across them, which is
# how this package uses more than one core (XLA runs these kernels single-threaded).
if "--cpu-devices" in sys.argv:
    _n = sys.argv[sys.argv.index("--cpu-devices") + 1]
else:
    _n = str(os.cpu_count() or 1)
if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    _flags = os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={_n}"
    os.environ["XLA_FLAGS"] = _flags.strip()

import argparse
import json
import platform
import statistics
import time

import jax
import jax.numpy as jnp
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

import holonav_jax


def rollout_fn(env, params, num_envs: int, steps: int):
    space = env.action_space(params)
    low, high = jnp.asarray(space.low), jnp.asarray(space.high)

    def one_step(state, key):
        k_act, k_env = jax.random.split(key)
        action = jax.random.uniform(k_act, (num_envs, 2), minval=low, maxval=high)
        _, state, reward, terminated, truncated, info = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
            jax.random.split(k_env, num_envs), state, action, params)
        return state, (info["laser_iterations"].max(), terminated | truncated)

    def local_rollout(state, key):
        key = jax.random.fold_in(key, jax.lax.axis_index("env"))
        state, (iters, done) = jax.lax.scan(one_step, state, jax.random.split(key, steps))
        return state, iters.max()[None], done.sum()[None]

    # Each device steps its own slice of the environments (no communication inside the rollout).
    mesh = Mesh(jax.devices(), ("env",))
    sharded = jax.shard_map(local_rollout, mesh=mesh, in_specs=(P("env"), P()),
                            out_specs=(P("env"), P("env"), P("env")))

    @jax.jit
    def rollout(state, key):
        state, iters, done = sharded(state, key)
        return state, iters.max(), done.sum()

    return rollout, NamedSharding(mesh, P("env"))


def bench(agent: int, stage: int, num_envs: int, steps: int, repeats: int, env_cache: dict) -> dict:
    if stage not in env_cache:
        env_cache[stage] = holonav_jax.make(agent=agent, stage=stage)
    env, params = env_cache[stage]
    devices = jax.device_count()
    if num_envs % devices:
        raise SystemExit(f"--num-envs {num_envs} must be divisible by the device count {devices}")
    rollout, sharding = rollout_fn(env, params, num_envs // devices, steps)
    state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.PRNGKey(0), num_envs), params)[1]
    state = jax.device_put(state, sharding)
    t0 = time.perf_counter()
    state, iters, _ = jax.block_until_ready(rollout(state, jax.random.PRNGKey(1)))
    compile_s = time.perf_counter() - t0
    rates, max_iters, episodes = [], int(iters), 0
    for r in range(repeats):
        t0 = time.perf_counter()
        state, iters, done = jax.block_until_ready(rollout(state, jax.random.PRNGKey(2 + r)))
        rates.append(num_envs * steps / (time.perf_counter() - t0))
        max_iters, episodes = max(max_iters, int(iters)), episodes + int(done)
    return {"agent": agent, "stage": stage, "num_envs": num_envs, "best": max(rates),
            "median": statistics.median(rates), "compile_s": compile_s, "max_laser_jumps": max_iters,
            "episodes_ended": episodes}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--num-envs", type=int, nargs="+", default=[256, 1024, 4096])
    ap.add_argument("--stages", type=int, nargs="+", default=[1, 4, 7])
    ap.add_argument("--agents", type=int, nargs="+", default=[2])
    ap.add_argument("--steps", type=int, default=100, help="steps per timed run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", help="also write the rows to this file")
    ap.add_argument("--cpu-devices", type=int, help="XLA CPU devices (default: one per core)")
    args = ap.parse_args()
    cpu = platform.processor() or platform.machine()
    print(f"# bench_env: jax {jax.__version__} on {jax.devices()[0].platform} ({cpu}, "
          f"{jax.device_count()} device(s), {os.cpu_count()} cores); {args.steps} steps x {args.repeats} repeats")
    print("| agent | stage | N | env-steps/s (best) | median | compile s | max laser jumps |")
    print("|---|---|---|---|---|---|---|")
    rows = []
    for agent in args.agents:
        cache: dict = {}
        for stage in args.stages:
            for n in args.num_envs:
                row = bench(agent, stage, n, args.steps, args.repeats, cache)
                rows.append(row)
                print(f"| {agent} | {stage} | {n} | {row['best']:,.0f} | {row['median']:,.0f} | {row['compile_s']:.1f} "
                      f"| {row['max_laser_jumps']} |", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
