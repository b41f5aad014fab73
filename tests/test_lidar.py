"""The laser against a brute-force ray/box + ray/circle oracle, and its invariants."""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from holonav_jax import lidar
from tests import jitted, oracles
from tests.conftest import free_pose, random_grid

RES = 0.1
TOL = 1e-3  # 1 mm, the bound


def _scan_fn(num_beams: int, max_range: float, with_circles: bool):
    return jitted.scan(RES, num_beams, max_range, with_circles)


def test_matches_oracle_on_random_maps():
    rng = np.random.default_rng(0)
    worst = 0.0
    for trial in range(12):
        grid = random_grid(rng, 64, density=0.03 + 0.02 * (trial % 3), blobs=6)
        for _ in range(3):
            pose = free_pose(rng, grid, RES)
            got = np.asarray(_scan_fn(360, 3.5, False)(grid, pose))
            want = oracles.laser(grid, RES, pose.astype(np.float64), 360, 3.5)
            worst = max(worst, float(np.max(np.abs(got - want))))
    assert worst < TOL, f"largest deviation from the oracle: {worst:.6f} m"


def test_matches_oracle_with_circles():
    rng = np.random.default_rng(1)
    for _ in range(8):
        grid = random_grid(rng, 64, density=0.02, blobs=4)
        pose = free_pose(rng, grid, RES)
        circles = np.concatenate([pose[:2] + rng.uniform(-3, 3, (10, 2)), rng.uniform(0.2, 0.4, (10, 1))], 1)
        circles[::4, 2] = 0.0  # some absent
        # keep the pose outside every present circle
        d = np.hypot(*(circles[:, :2] - pose[:2]).T)
        circles[d < circles[:, 2] + 0.05, 2] = 0.0
        circles = circles.astype(np.float32)
        got = np.asarray(_scan_fn(360, 3.5, True)(grid, pose, circles))
        want = oracles.laser(grid, RES, pose.astype(np.float64), 360, 3.5, circles.astype(np.float64))
        np.testing.assert_allclose(got, want, atol=TOL)


def test_corner_grazing_checkerboard():
    """Diagonal beams through a checkerboard pass cell corners exactly where sampling lasers miss."""
    grid = np.zeros((40, 40), bool)
    grid[::2, ::2] = True
    grid[1::2, 1::2] = True
    grid[18:22, 18:22] = False  # a free pocket to stand in
    rng = np.random.default_rng(2)
    for _ in range(5):
        pose = np.array([2.0 + rng.uniform(0, 0.2), 2.0 + rng.uniform(0, 0.2), rng.uniform(-np.pi, np.pi)], np.float32)
        got = np.asarray(_scan_fn(360, 3.5, False)(grid, pose))
        want = oracles.laser(grid, RES, pose.astype(np.float64), 360, 3.5)
        np.testing.assert_allclose(got, want, atol=TOL)


def test_hand_computed_walls():
    """Robot at (1.05, 1.05) facing +x in a 2 m box with one-cell walls: beam 0 hits x = 1.9."""
    grid = np.zeros((20, 20), bool)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = True
    pose = np.array([1.05, 1.05, 0.0], np.float32)
    ranges = np.asarray(_scan_fn(4, 3.5, False)(grid, pose))
    # beams at 0, 90, 180, 270 degrees: walls at x = 1.9, y = 1.9, x = 0.1, y = 0.1
    np.testing.assert_allclose(ranges, [0.85, 0.85, 0.95, 0.95], atol=1e-5)


def test_nothing_hit_reads_max_range_and_ranges_are_bounded():
    grid = np.zeros((100, 100), bool)
    pose = np.array([5.0, 5.0, 0.3], np.float32)
    ranges = np.asarray(_scan_fn(360, 3.5, False)(grid, pose))
    np.testing.assert_allclose(ranges, 3.5)
    rng = np.random.default_rng(3)
    grid = random_grid(rng, 64, 0.05, 5)
    for _ in range(5):
        r = np.asarray(_scan_fn(360, 3.5, False)(grid, free_pose(rng, grid, RES)))
        assert np.all(r >= 0.0) and np.all(r <= 3.5)


def test_origin_inside_obstacle_reads_zero():
    grid = np.zeros((20, 20), bool)
    grid[10, 10] = True
    np.testing.assert_allclose(_scan_fn(8, 3.5, False)(grid, np.array([1.05, 1.05, 0.0])), 0.0)
    circles = np.array([[0.5, 0.5, 0.3]], np.float32)
    ranges = _scan_fn(8, 3.5, True)(np.zeros((20, 20), bool), np.array([0.5, 0.6, 0.0]), circles)
    np.testing.assert_allclose(ranges, 0.0)


def test_beam_order_is_counter_clockwise_from_heading():
    """A single obstacle to the robot's left shows up in the beam at +90 degrees only."""
    grid = np.zeros((40, 40), bool)
    grid[30, 20] = True  # cell centre (2.05, 3.05): straight "up" from (2.05, 2.05)
    pose = np.array([2.05, 2.05, 0.0], np.float32)
    ranges = np.asarray(_scan_fn(4, 3.5, False)(grid, pose))
    assert ranges[1] == pytest.approx(0.95, abs=1e-5)
    assert np.all(ranges[[0, 2, 3]] == 3.5)
    turned = np.asarray(_scan_fn(4, 3.5, False)(grid, np.array([2.05, 2.05, math.pi / 2])))
    assert turned[0] == pytest.approx(0.95, abs=1e-5)


def test_jit_and_no_jit_agree():
    rng = np.random.default_rng(4)
    grid = random_grid(rng, 32, 0.05, 3)
    pose = free_pose(rng, grid, RES)
    jitted = np.asarray(_scan_fn(64, 2.0, False)(grid, pose))
    with jax.disable_jit():
        eager = np.asarray(lidar.scan(grid, RES, pose, 64, 2.0))
    np.testing.assert_allclose(jitted, eager, atol=1e-6)


def test_vmap_and_loop_agree():
    rng = np.random.default_rng(5)
    grid = random_grid(rng, 48, 0.04, 4)
    poses = np.stack([free_pose(rng, grid, RES) for _ in range(6)])
    batched = np.asarray(jax.jit(jax.vmap(lambda p: lidar.scan(grid, RES, p, 90, 3.5)))(poses))
    looped = np.stack([np.asarray(_scan_fn(90, 3.5, False)(grid, p)) for p in poses])
    np.testing.assert_allclose(batched, looped, atol=1e-6)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), density=st.floats(0.0, 0.25), theta=st.floats(-math.pi, math.pi),
       fx=st.floats(0.0, 1.0), fy=st.floats(0.0, 1.0))
def test_property_matches_oracle(seed, density, theta, fx, fy):
    rng = np.random.default_rng(seed)
    grid = rng.random((24, 24)) < density
    x, y = 0.1 + fx * 2.2, 0.1 + fy * 2.2
    pose = np.array([x, y, theta], np.float32)
    # An origin exactly on an obstacle's boundary is ambiguous (touching or not); keep 1 mm off it.
    assume(oracles.point_clearance(grid, RES, float(pose[0]), float(pose[1])) > 1e-3)
    got = np.asarray(_scan_fn(48, 3.5, False)(grid, pose))
    want = oracles.laser(grid, RES, pose.astype(np.float64), 48, 3.5)
    # A beam exactly tangent to a cell corner (hypothesis likes x = 0.1, theta = 0: beam 18 then runs
    # through the lattice point (0, 0.2)) is ill-posed: its range jumps under any rotation. Compare the
    # beams whose oracle range is stable under a 1e-5 rad turn either way.
    turned = [oracles.laser(grid, RES, pose.astype(np.float64) + [0, 0, d], 48, 3.5) for d in (-1e-5, 1e-5)]
    stable = (np.abs(turned[0] - want) < TOL) & (np.abs(turned[1] - want) < TOL)
    assert stable.sum() >= 36  # at a lattice point, the 8 beams at multiples of 45 degrees are tangent
    assert np.max(np.abs(got - want)[stable]) < TOL
