"""Shared fixtures. Building a level pool compiles for a few seconds, so environments are shared.

Compiling dominates the suite's time, and many tests compile the same program again (a new environment
object, a CLI subprocess): a persistent XLA cache for the session (a temporary folder, inherited by the
subprocesses through JAX_COMPILATION_CACHE_DIR) compiles each distinct program once. Set
JAX_COMPILATION_CACHE_DIR yourself to keep the cache between runs.
"""

from __future__ import annotations

import os
import shutil
import tempfile

import jax
import numpy as np
import pytest

import holonav_jax

_OWN_CACHE: list[str] = []


def pytest_configure(config):
    if not os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        _OWN_CACHE.append(tempfile.mkdtemp(prefix="holonav-jax-cache-"))
        os.environ["JAX_COMPILATION_CACHE_DIR"] = _OWN_CACHE[0]
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
    jax.config.update("jax_persistent_cache_min_compile_time_secs",
                      float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))
    # Start JAX's backend now, with the environment's XLA_FLAGS, in each process that runs tests:
    # `train.main` (called in-process by tests of bad input) sets a device count for the cores before it
    # fails, and a backend first started then would give this process several CPU devices, so the
    # in-process reference runs would no longer match the 1-device CLI runs (seen with
    # `-n 0 -k "bad_cli_input or same_numbers"`). Not in pytest-xdist's controller, which runs no test (on
    # a GPU it would hold the memory the workers need).
    if os.environ.get("PYTEST_XDIST_WORKER") or not config.getoption("numprocesses", default=None):
        jax.devices()


# Tests that share one of these costly module-scoped fixtures run in the same group, on one pytest-xdist
# worker (`--dist loadgroup`), so each fixture is built once; the other tests are spread over the workers.
# The trainer's fixtures and CLI runs form one group: they compile the same training chunk, and run one
# after another the first compile fills the XLA cache for the rest (side by side, both would compile).
SHARED_FIXTURES = {"cli_runs": "trainer", "two_devices": "trainer", "tiny_program": "trainer",
                   "cli_out": "evaluation", "network": "network", "pools": "pools", "tiny_rollout": "tiny_rollout"}


def pytest_collection_modifyitems(config, items):
    if not config.pluginmanager.hasplugin("xdist"):  # e.g. `-p no:xdist` on the GPU check
        return
    for item in items:
        if item.get_closest_marker("xdist_group"):  # a test's own group
            continue
        for name, group in SHARED_FIXTURES.items():  # one group per test: its first shared fixture's
            if name in item.fixturenames:
                item.add_marker(pytest.mark.xdist_group(group))
                break


def pytest_unconfigure(config):
    for path in _OWN_CACHE:
        shutil.rmtree(path, ignore_errors=True)


# The environments of the tests have pools of 8 levels and the default laser, so one compiled pool
# builder (from the XLA cache) serves them all, whatever their agent, stage or reward settings.
@pytest.fixture(scope="session")
def env7():
    """Stage 7 (outdoor, known + unknown static, 16 dynamic), a small pool."""
    return holonav_jax.make(agent=2, stage=7, pool_size=8)


@pytest.fixture(scope="session")
def env1():
    """Agent 1 (plan, subgoal, waypoints) on stage 4 (indoor, known + unknown static), a small pool."""
    return holonav_jax.make(agent=1, stage=4, pool_size=8)


@pytest.fixture(scope="session")
def env6():
    """Stage 6 (indoor, all three obstacle kinds), a small pool."""
    return holonav_jax.make(agent=2, stage=6, pool_size=8)


def random_grid(rng: np.random.Generator, size: int, density: float, blobs: int = 0) -> np.ndarray:
    """A random occupancy grid: scattered cells plus a few rectangles, with a border wall."""
    g = rng.random((size, size)) < density
    for _ in range(blobs):
        r, c = rng.integers(0, size - 2, 2)
        hh, ww = rng.integers(1, max(2, size // 5), 2)
        g[r:r + hh, c:c + ww] = True
    g[0, :] = g[-1, :] = g[:, 0] = g[:, -1] = True
    return g


def free_pose(rng: np.random.Generator, grid: np.ndarray, resolution: float) -> np.ndarray:
    size = grid.shape[0]
    while True:
        x, y = rng.uniform(0.0, size * resolution, 2)
        if not grid[int(y / resolution), int(x / resolution)]:
            return np.array([x, y, rng.uniform(-np.pi, np.pi)], np.float32)


def tree_allclose(a, b, atol=1e-5) -> bool:
    leaves_a, leaves_b = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(leaves_a) == len(leaves_b) and all(
        np.allclose(np.asarray(x), np.asarray(y), atol=atol, equal_nan=True) for x, y in zip(leaves_a, leaves_b))


def tree_equal(a, b) -> bool:
    """Same structure and bit-identical leaves (NaN equal to NaN)."""
    leaves_a, leaves_b = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(leaves_a) == len(leaves_b) and all(
        np.array_equal(np.asarray(x), np.asarray(y), equal_nan=np.asarray(x).dtype.kind == "f")
        for x, y in zip(leaves_a, leaves_b))
