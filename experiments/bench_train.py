"""End-to-end training throughput: env-steps per second of whole PPO updates (rollout + GAE + epochs +
curriculum + pool refresh), after compilation, for the default config or any `key=value` overrides.

    python experiments/bench_train.py                          # defaults (CPU preset), agent 1
    python experiments/bench_train.py agent=2 --chunks 5
    python experiments/bench_train.py preset=gpu               # on a GPU
    python experiments/bench_train.py --phases                 # also time the rollout alone

Runs `--chunks` timed chunks of `updates_per_chunk` updates (the first, compiling, call is not timed) and
prints the best and the median chunk. Nothing is written to disk.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

from holonav_jax import train

train.use_cpu_cores()  # before JAX starts, as `python -m holonav_jax.train` does

import jax  # noqa: E402 (after use_cpu_cores)
import numpy as np  # noqa: E402 (after use_cpu_cores)

from holonav_jax import cli, ppo, trainer  # noqa: E402 (after use_cpu_cores)
from holonav_jax.train_config import PRESETS, TrainConfig, validate  # noqa: E402 (after use_cpu_cores)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("overrides", nargs="*", help="key=value settings of the trainer")
    ap.add_argument("--chunks", type=int, default=3, help="timed chunks")
    ap.add_argument("--phases", action="store_true", help="also time the rollout alone (no update)")
    args = ap.parse_args()
    preset = next((a.split("=", 1)[1] for a in args.overrides if a.startswith("preset=")), "cpu")
    parsed = cli.parse(TrainConfig, args.overrides, defaults=PRESETS[preset])
    cfg = validate(parsed.with_env_resolved(), jax.device_count())
    prog = trainer.make_program(cfg)
    t0 = time.perf_counter()
    state = jax.block_until_ready(trainer.make_init(prog)(jax.vmap(jax.random.PRNGKey)(np.arange(cfg.num_seeds))))
    init_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    chunk = trainer.make_chunk(prog, state).lower(state).compile()
    compile_s = time.perf_counter() - t0
    steps = cfg.num_seeds * cfg.updates_per_chunk * cfg.steps_per_update
    rates = []
    for _ in range(args.chunks):
        t0 = time.perf_counter()
        state, metrics = jax.block_until_ready(chunk(state))
        rates.append(steps / (time.perf_counter() - t0))
    n = cfg.network
    print(f"# bench_train: jax {jax.__version__} on {jax.devices()[0].platform} "
          f"({platform.processor() or platform.machine()}, {jax.device_count()} device(s), {os.cpu_count()} cores)")
    print(f"# agent {cfg.agent}, stage {int(np.asarray(state.env_params.stage).max())}, {cfg.num_seeds} seed(s) x "
          f"{cfg.num_envs} envs x {cfg.ppo.rollout_steps} steps, {cfg.ppo.epochs} epochs x {cfg.ppo.num_minibatches} "
          f"minibatches, network scan {n.scan_groups}/{n.scan_channels} -> {n.scan_features}, lstm {n.lstm_size}")
    print("| what | env-steps/s (best) | median | compile s | init s |")
    print("|---|---|---|---|---|")
    print(f"| train (rollout + update) | {max(rates):,.0f} | {statistics.median(rates):,.0f} "
          f"| {compile_s:.1f} | {init_s:.1f} |")
    if args.phases:
        print(f"| rollout only | {_rollout_rate(prog, state, args.chunks):,.0f} | | | |")
    sys.stdout.flush()


def _rollout_rate(prog, state, repeats: int) -> float:
    """Env-steps/s of the acting rollouts alone (policy forward + environment), same sharding."""
    from jax.sharding import PartitionSpec as P

    cfg = prog.cfg

    def per_device(ts):
        def one(s):
            ids = trainer._local_env_ids(cfg, jax.lax.axis_index(trainer.ENV_AXIS))
            rs, _, value, _ = ppo.rollout(prog.env, prog.network, s.params, s.hyper.network, s.env_params, s.rollout,
                                          s.key, ids, cfg.ppo, s.hyper.ppo)
            return rs, jax.lax.pmean(value.mean(), trainer.ENV_AXIS)
        return jax.vmap(one)(ts)

    specs = trainer.state_specs(state)
    f = jax.jit(jax.shard_map(per_device, mesh=prog.mesh, in_specs=(specs,), out_specs=(specs.rollout, P())))
    jax.block_until_ready(f(state))
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(state))
        rates.append(cfg.num_seeds * cfg.steps_per_update / (time.perf_counter() - t0))
    return max(rates)


if __name__ == "__main__":
    main()
