"""Reproduce the deadlock that made `num_seeds` > 1 hang, and show the workaround `trainer.make_init` uses.

    python experiments/repro_batched_qr_deadlock.py --init vmap   # hangs (killed after --timeout s)
    python experiments/repro_batched_qr_deadlock.py --init map    # what make_init does: completes

Builds the initial training state of 2 seeds of a tiny configuration. With `jax.vmap` over the seeds,
the orthogonal initialiser's QR (flax `orthogonal`, actor and critic heads) becomes a batched LAPACK
`sgeqrf` custom call. On jaxlib 0.10.2's CPU backend (2-core VM) the two batched QRs of the program run
at the same time on the two intra-op pool threads, and each blocks in `jax::ParallelBatchMap` waiting
for its batch work, which sits in the queue of that same, now fully blocked, pool: the process stops at
0 % CPU (gdb: both `tf_XLAEigen` threads in `QrFactorization::Kernel -> ParallelBatchMap ->
BlockingCounter::Wait`). With `jax.lax.map` over the seeds every QR is unbatched and the program runs.

Small programs with only the two QRs do not deadlock: there the thunk executor runs them one after the
other. Earlier sessions blamed `compile()` for the hang; the gdb stacks show it was the init's execution.
"""

from __future__ import annotations

import argparse
import dataclasses
import faulthandler
import sys
import time

import jax
import numpy as np

from holonav_jax import cli, trainer
from holonav_jax.train_config import TrainConfig

TINY = ["agent=1", "num_envs=16", "ppo.rollout_steps=16", "ppo.num_minibatches=2", "updates_per_chunk=1",
        "env.pool_size=8", "env.episode_steps=64", "curriculum.refresh_levels=0"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--init", choices=("vmap", "map"), default="vmap", help="how the seeds are mapped")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds before the process is declared hung")
    args = ap.parse_args()
    cfg = dataclasses.replace(cli.parse(TrainConfig, TINY).with_env_resolved(), num_seeds=args.seeds)
    prog = trainer.make_program(cfg)
    numbers = trainer.init_numbers(prog)

    def init(keys, pools):
        def one(seed):
            return trainer.init_seed(prog, seed[0], seed[1], numbers)
        return jax.vmap(one)((keys, pools)) if args.init == "vmap" else jax.lax.map(one, (keys, pools))

    keys = jax.vmap(jax.random.PRNGKey)(np.arange(args.seeds))
    pools = trainer.build_pools(prog, keys)  # as `trainer.make_init` does, outside the jitted init
    # Dumps the Python stacks and exits if the init never returns.
    faulthandler.dump_traceback_later(args.timeout, exit=True)
    t = time.time()
    compiled = jax.jit(init).lower(keys, pools).compile()
    print(f"{args.init}: compiled in {time.time() - t:.1f} s; running...", flush=True)
    jax.block_until_ready(compiled(keys, pools))
    faulthandler.cancel_dump_traceback_later()
    print(f"{args.init}: initialised {args.seeds} seed(s) in {time.time() - t:.1f} s", flush=True)
    sys.exit(0)


if __name__ == "__main__":
    main()
