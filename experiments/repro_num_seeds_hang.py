"""Reproduce the known `num_seeds` > 1 hang (the reason validation refuses it), for whoever debugs it.

    XLA_FLAGS=--xla_force_host_platform_device_count=1 python experiments/repro_num_seeds_hang.py --seeds 2

Builds the seed-stacked training state of a tiny configuration, then runs one PPO rollout per seed
with the seeds one after another (`jax.lax.map`, no vmap, no shard_map). Measured on the 2-core CPU VM
with jax 0.10.2: `--seeds 1` compiles and runs in ~5 s; with `--seeds 2` `compile()` never returns
and the process sits at 0 % CPU (also with `JAX_CPU_ENABLE_ASYNC_DISPATCH=false`, with
`--xla_cpu_parallel_codegen_split_count=1`, and with the env params shared across the seeds).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from holonav_jax import cli, ppo, trainer
from holonav_jax.train_config import TrainConfig

TINY = ["agent=1", "num_envs=16", "ppo.rollout_steps=16", "ppo.num_minibatches=2", "updates_per_chunk=1",
        "env.pool_size=8", "env.episode_steps=64", "curriculum.refresh_levels=0"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=2)
    seeds = ap.parse_args().seeds
    # Bypasses `validate`, which refuses num_seeds > 1.
    cfg = dataclasses.replace(cli.parse(TrainConfig, TINY).with_env_resolved(), num_seeds=seeds)
    prog = trainer.make_program(cfg)
    state = trainer.make_init(prog)(jax.vmap(jax.random.PRNGKey)(np.arange(seeds)))
    ids = jnp.arange(cfg.num_envs)

    def one(s):
        rs, _, value, _ = ppo.rollout(prog.env, prog.network, s.params, s.env_params, s.rollout, s.key, ids,
                                      cfg.ppo, s.hyper.ppo)
        return rs, value.mean()

    fn = jax.jit(lambda ts: jax.lax.map(one, ts))
    t = time.time()
    compiled = fn.lower(state).compile()
    print(f"compiled in {time.time() - t:.1f} s; running...", flush=True)
    jax.block_until_ready(compiled(state))
    print(f"ran {seeds} seed(s) in {time.time() - t:.1f} s", flush=True)


if __name__ == "__main__":
    main()
