"""Multi-host training, checked on one machine: two trainer processes joined by `jax.distributed` (CPU
collectives over gloo), one CPU device each, against one process with two CPU devices.

    python experiments/multihost_cpu.py                 # a tiny run, then a resume of it, ~5 min on 2 cores
    python experiments/multihost_cpu.py --no-resume

Both layouts split the same environments over two devices, so their metrics must agree (to rounding:
rtol 1e-3, as the trainer's two-device test). Also checked: only process 0 writes the run folder's CSV
files (one row per update, not two), every process saves and restores the orbax checkpoints, and a
resume of the two-process run continues like a resume of the one-process run. Exit status 0 when every
check holds, 1 otherwise; the processes' output is kept under `--out` (a temporary folder by default).
"""

from __future__ import annotations

import argparse
import csv
import os
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TINY = ["agent=1", "num_envs=16", "ppo.rollout_steps=16", "ppo.num_minibatches=2", "updates_per_chunk=2",
        "env.pool_size=8", "env.episode_steps=64", "curriculum.refresh_levels=1", "curriculum.min_episodes=50",
        "progress=log"]
STEPS_PER_UPDATE = 16 * 16
COMPARED = ("success_rate", "collision_rate", "mean_return", "loss", "entropy", "reward_approach", "grad_norm")
RTOL = 1e-3


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def base_env(cache: Path, devices: int) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}
    env.update(JAX_PLATFORMS="cpu", JAX_COMPILATION_CACHE_DIR=str(cache),
               XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    return env


def train(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
    with log.open("w") as f:
        return subprocess.Popen([sys.executable, "-m", "holonav_jax.train", *args], cwd=ROOT, env=env,
                                stdout=f, stderr=subprocess.STDOUT)


def two_processes(args: list[str], out: Path, cache: Path, tag: str) -> list[int]:
    """The trainer as processes 0 and 1 of a 2-process job: their exit statuses."""
    port = free_port()
    procs = []
    for rank in (0, 1):
        env = base_env(cache, devices=1)
        env.update(JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}", JAX_NUM_PROCESSES="2", JAX_PROCESS_ID=str(rank))
        procs.append(train(args, env, out / f"{tag}_process{rank}.log"))
    return [p.wait(timeout=1200) for p in procs]


def one_process(args: list[str], out: Path, cache: Path, tag: str) -> int:
    return train(args, base_env(cache, devices=2), out / f"{tag}.log").wait(timeout=1200)


def rows(run: Path) -> list[dict]:
    with (run / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


def agree(a: list[dict], b: list[dict]) -> list[str]:
    """The differences between two metrics files (empty if they agree)."""
    problems = [] if len(a) == len(b) else [f"{len(a)} rows against {len(b)}"]
    for x, y in zip(a, b):
        for key in ("update", "env_steps", "episodes", "stage"):
            if x[key] != y[key]:
                problems.append(f"update {x['update']}: {key} {x[key]} != {y[key]}")
        for key in COMPARED:
            u, v = float(x[key] or "nan"), float(y[key] or "nan")
            if not (u != u and v != v) and abs(u - v) > RTOL * max(1.0, abs(u)):
                problems.append(f"update {x['update']}: {key} {u} != {v}")
    return problems


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=None, help="folder for the runs and logs (default: a temporary one)")
    ap.add_argument("--no-resume", action="store_true", help="skip the resume check")
    opts = ap.parse_args()
    out = opts.out or Path(tempfile.mkdtemp(prefix="holonav-multihost-"))
    out.mkdir(parents=True, exist_ok=True)
    cache = out / "xla_cache"
    first, second = 4, 6  # updates before and after the resume
    failures: list[str] = []

    def check(ok: bool, what: str) -> None:
        print(f"[{'ok' if ok else 'FAIL'}] {what}", flush=True)
        if not ok:
            failures.append(what)

    runs = out / "runs"
    common = [*TINY, f"runs_dir={runs}", f"total_steps={first * STEPS_PER_UPDATE}"]
    status = two_processes([*common, "name=two_processes"], out, cache, "two_processes")
    check(status == [0, 0], f"two processes, one device each: exit statuses {status}")
    check(one_process([*common, "name=one_process"], out, cache, "one_process") == 0,
          "one process, two devices: exit status 0")
    if failures:
        print(f"see the logs in {out}")
        return 1
    multi, single = rows(runs / "two_processes"), rows(runs / "one_process")
    check([int(r["update"]) for r in multi] == list(range(1, first + 1)),
          f"only process 0 wrote metrics.csv: one row per update ({len(multi)} rows)")
    check((runs / "two_processes" / "checkpoints" / str(first)).is_dir(), f"checkpoint {first} saved")
    problems = agree(multi, single)
    check(not problems, "two processes give the metrics of one process with two devices"
          + "".join(f"\n    {p}" for p in problems[:10]))
    if not opts.no_resume:
        more = f"total_steps={second * STEPS_PER_UPDATE}"
        status = two_processes([f"resume={runs / 'two_processes'}", more], out, cache, "two_processes_resumed")
        check(status == [0, 0], f"two processes resume: exit statuses {status}")
        check(one_process([f"resume={runs / 'one_process'}", more], out, cache, "one_process_resumed") == 0,
              "one process resumes: exit status 0")
        if not failures:
            multi, single = rows(runs / "two_processes"), rows(runs / "one_process")
            problems = agree(multi, single)
            check([int(r["update"]) for r in multi] == list(range(1, second + 1)) and not problems,
                  f"resumed to update {second}: the same metrics" + "".join(f"\n    {p}" for p in problems[:10]))
    print(f"{'all checks hold' if not failures else f'{len(failures)} check(s) failed'}; logs and runs in {out}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
