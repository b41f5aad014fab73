#!/usr/bin/env bash
# The one GPU check of issue 4, prepared for the device machine (NOT YET RUN: no GPU has been lent to
# this project so far). It writes everything under $OUT (default gpu_check/):
#   gpu.txt        the card, the driver, jax's version and devices
#   tests.log      the GPU-relevant tests (the in-process ones run on the GPU; the CLI tests force CPU)
#   bench_gpu.md   bench_train.py with preset=gpu (target >= 1,000,000 env-steps/s on one H100)
#   bench_cpu.md   bench_train.py with the default (CPU) preset on the same GPU, for scale
#
# The device image has jax (CUDA), flax, optax, chex, orbax, matplotlib, tqdm, pytest and hypothesis,
# but no omegaconf, and it cannot reach the network. Once, here:
#   echo /.whl/ >> .git/info/exclude
#   python3 -m pip download --no-deps --only-binary=:all: -d .whl omegaconf==2.4.0   # needs only PyYAML
# then run with the device tool, carry [".whl"], timeout_s 580:
#   bash experiments/gpu_check.sh
set -uo pipefail
OUT=${OUT:-gpu_check}
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
if compgen -G ".whl/*.whl" >/dev/null; then
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl || exit 1
    export PYTHONPATH=/tmp/site
fi
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"

{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
  python3 -c "import jax; print('jax', jax.__version__, jax.devices())"; } 2>&1 | tee "$OUT/gpu.txt"

# Correctness on the GPU first: laser, planner, environment, PPO maths, learning (in-process tests),
# in one process (pyproject's addopts ask for pytest-xdist workers, which would share the one GPU);
# 71 tests, 236 s on the 2-core CPU VM of 2026-12-21 with the precision below.
# Without -x: one failure should not hide the others, the device time being minutes per session.
# The oracles' tolerances are float32's; on an H100 XLA multiplies float32 matrices in TF32 by default
# (a 10-bit mantissa), so the tests ask for full float32 products. The benchmarks keep the default.
JAX_DEFAULT_MATMUL_PRECISION=highest timeout 300 python3 -m pytest -q -p no:xdist -o addopts=-ra \
    tests/test_lidar.py tests/test_planner.py tests/test_env.py tests/test_ppo.py tests/test_learning.py \
    2>&1 | tee "$OUT/tests.log"

# The timeouts sum to 540 s, under the device's 600 s per command; what a cut step wrote stays in $OUT.
timeout 180 python3 experiments/bench_train.py preset=gpu --chunks 3 2>&1 | tee "$OUT/bench_gpu.md"
timeout 60 python3 experiments/bench_train.py --chunks 3 2>&1 | tee "$OUT/bench_cpu.md"
