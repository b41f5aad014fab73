"""Wavefront cost-to-go against Dijkstra, and its rules."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from holonav_jax import planner
from tests import oracles

RES = 0.1
_cost_to_go = jax.jit(planner.cost_to_go, static_argnums=2)


def test_matches_dijkstra_on_random_masks():
    rng = np.random.default_rng(0)
    for trial in range(12):
        size = 40
        free = rng.random((size, size)) > 0.15 + 0.05 * (trial % 4)
        free_cells = np.argwhere(free)
        goal = free_cells[rng.integers(len(free_cells))]
        got = np.asarray(_cost_to_go(free, goal, RES))
        want = oracles.dijkstra(free, tuple(goal), RES)
        np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
        finite = np.isfinite(want)
        np.testing.assert_allclose(got[finite], want[finite], rtol=1e-5, atol=1e-5)


def test_straight_and_diagonal_costs():
    free = np.ones((10, 10), bool)
    d = np.asarray(_cost_to_go(free, np.array([0, 0]), RES))
    assert math.isclose(float(d[0, 7]), 0.7, rel_tol=1e-6)
    assert math.isclose(float(d[5, 5]), 5 * math.sqrt(2) * RES, rel_tol=1e-6)
    assert math.isclose(float(d[2, 5]), (2 * math.sqrt(2) + 3) * RES, rel_tol=1e-6)


def test_no_corner_cutting_between_diagonal_obstacles():
    """From (0,0) to (1,1) past occupied (0,1) and (1,0): the diagonal is forbidden -> unreachable."""
    free = np.ones((2, 2), bool)
    free[0, 1] = free[1, 0] = False
    d = np.asarray(_cost_to_go(free, np.array([0, 0]), RES))
    assert np.isinf(d[1, 1])
    free[0, 1] = True  # one orthogonal neighbour free is still not enough for the diagonal
    d = np.asarray(_cost_to_go(free, np.array([0, 0]), RES))
    assert math.isclose(float(d[1, 1]), 2 * RES, rel_tol=1e-6)


def test_unreachable_and_blocked_goal():
    free = np.ones((8, 8), bool)
    free[:, 4] = False  # a wall splits the map
    d = np.asarray(_cost_to_go(free, np.array([3, 1]), RES))
    assert np.all(np.isinf(d[:, 4:])) and np.all(np.isfinite(d[:, :4]))
    d = np.asarray(_cost_to_go(free, np.array([3, 4]), RES))  # goal on the wall
    assert np.all(np.isinf(d))


# --------------------------------------------------------------------------------- global plan (trace)
_plan = jax.jit(planner.plan, static_argnums=(1, 4, 5))


def _inflated(known, radius):
    from holonav_jax import maps
    return np.asarray(maps.distance_transform(known, RES)) > radius


def test_plan_length_matches_the_geodesic_and_stays_traversable():
    rng = np.random.default_rng(3)
    checked = 0
    for trial in range(10):
        known = np.zeros((60, 60), bool)
        known[0, :] = known[-1, :] = known[:, 0] = known[:, -1] = True
        for _ in range(12):
            r, c = rng.integers(2, 50, 2)
            known[r:r + rng.integers(2, 10), c:c + rng.integers(2, 10)] = True
        trav = _inflated(known, 0.3)
        cells = np.argwhere(trav)
        start_rc, goal_rc = cells[rng.integers(len(cells))], cells[rng.integers(len(cells))]
        geo = oracles.dijkstra(trav, tuple(goal_rc), RES)
        if not np.isfinite(geo[tuple(start_rc)]) or geo[tuple(start_rc)] < 1.0:
            continue
        start_xy = (start_rc[::-1] + 0.5) * RES
        goal_xy = (goal_rc[::-1] + 0.5) * RES
        path, length = _plan(known, RES, start_xy, goal_xy, 0.3, 512)
        path, length = np.asarray(path), int(length)
        assert 2 <= length < 512
        np.testing.assert_allclose(path[0], start_xy, atol=1e-5)
        np.testing.assert_allclose(path[length - 1], goal_xy, atol=1e-5)
        np.testing.assert_allclose(path[length:], np.broadcast_to(goal_xy, path[length:].shape), atol=1e-5)
        traced = np.sum(np.linalg.norm(np.diff(path[:length], axis=0), axis=1))
        # Steepest descent on the wavefront's field walks the geodesic itself (measured: within 1e-7).
        assert traced == pytest.approx(geo[tuple(start_rc)], rel=1e-5)
        rc = np.floor(path[:length, ::-1] / RES).astype(int)
        assert trav[rc[:, 0], rc[:, 1]].all()
        assert np.all(np.abs(np.diff(rc, axis=0)) <= 1)  # one cell per point, 8-connected
        checked += 1
    assert checked >= 5


def test_plan_without_a_path_has_length_zero():
    known = np.zeros((30, 30), bool)
    known[:, 15] = True
    _, length = _plan(known, RES, np.array([0.5, 1.5]), np.array([2.5, 1.5]), 0.3, 128)
    assert int(length) == 0


# --------------------------------------------------------------------------------- plan features
def _line_plan(points=12, pad=20):
    """A straight plan along x with 0.1 m spacing, padded with its last point."""
    xs = np.arange(points) * 0.1
    path = np.stack([xs, np.zeros(points)], 1)
    path = np.concatenate([path, np.repeat(path[-1:], pad, 0)]).astype(np.float32)
    return jnp.asarray(path), jnp.int32(points)


def test_closest_point_ignores_padding():
    path, length = _line_plan()
    assert int(planner.closest_point(path, length, jnp.array([0.31, 0.2]))) == 3
    assert int(planner.closest_point(path, length, jnp.array([5.0, 0.0]))) == 11


def test_waypoints_every_fifth_point_padded_with_the_last_taken():
    path, length = _line_plan()
    wp = np.asarray(planner.waypoints(path, length, jnp.int32(0), 4, 5))
    np.testing.assert_allclose(wp[:, 0], [0.0, 0.5, 1.0, 1.0], atol=1e-6)
    wp = np.asarray(planner.waypoints(path, length, jnp.int32(3), 4, 5))
    np.testing.assert_allclose(wp[:, 0], [0.3, 0.8, 0.8, 0.8], atol=1e-6)


def test_subgoal_lookahead_and_goal_when_closer():
    path, length = _line_plan()
    goal = jnp.array([1.15, 0.0])
    assert float(planner.subgoal(path, length, jnp.int32(0), 0.25, goal)[0]) == pytest.approx(0.3, abs=1e-6)
    assert float(planner.subgoal(path, length, jnp.int32(4), 0.55, goal)[0]) == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(planner.subgoal(path, length, jnp.int32(8), 0.5, goal), goal)
    # Points past the plan's length (an older, longer plan's, left in the buffer by a re-plan) are not
    # the plan: less than the look-ahead left, the subgoal is the goal.
    stale = path.at[int(length):].set(jnp.array([3.0, 0.0]))
    np.testing.assert_allclose(planner.subgoal(stale, length, jnp.int32(8), 0.5, goal), goal)


def test_remaining_length():
    path, length = _line_plan()
    assert float(planner.remaining_length(path, length, jnp.int32(3))) == pytest.approx(0.8, abs=1e-5)
    assert float(planner.remaining_length(path, length, jnp.int32(11))) == pytest.approx(0.0, abs=1e-6)


def _field_distance_oracle(field: np.ndarray, xy, resolution: float) -> float:
    """Least value + straight hop to the centre over the 3x3 cells around `xy`'s cell (numpy)."""
    r0, c0 = int(xy[1] // resolution), int(xy[0] // resolution)
    best = math.inf
    for r in range(r0 - 1, r0 + 2):
        for c in range(c0 - 1, c0 + 2):
            if 0 <= r < field.shape[0] and 0 <= c < field.shape[1]:
                hop = math.hypot((c + 0.5) * resolution - xy[0], (r + 0.5) * resolution - xy[1])
                best = min(best, field[r, c] + hop)
    return best


def test_field_distance_matches_the_oracle_and_the_field_at_free_cell_centres():
    rng = np.random.default_rng(3)
    free = rng.random((30, 30)) > 0.2
    goal = np.argwhere(free)[0]
    field = oracles.dijkstra(free, tuple(goal), RES)
    field_j = jnp.asarray(field, jnp.float32)
    distance = jax.jit(lambda xy: planner.field_distance(lambda r, c: field_j[r, c], field.shape, xy, RES))
    for xy in rng.uniform(0.0, 30 * RES, size=(200, 2)):
        want = _field_distance_oracle(field, xy, RES)
        got = float(distance(jnp.asarray(xy, jnp.float32)))
        assert (math.isinf(got) and math.isinf(want)) or got == pytest.approx(want, abs=1e-5)
    # On an open grid every cell's value is already the least over its neighbours plus the move.
    open_field = oracles.dijkstra(np.ones((12, 12), bool), (2, 3), RES)
    open_j = jnp.asarray(open_field, jnp.float32)
    for r, c in [(2, 3), (7, 9), (11, 0)]:
        centre = jnp.array([(c + 0.5) * RES, (r + 0.5) * RES])
        got = float(planner.field_distance(lambda i, j: open_j[i, j], open_field.shape, centre, RES))
        assert got == pytest.approx(open_field[r, c], abs=1e-5)


def test_field_distance_is_inf_far_from_the_field():
    field = np.full((10, 10), np.inf)
    field[0, 0] = 0.0
    field_j = jnp.asarray(field, jnp.float32)
    unreachable = planner.field_distance(lambda r, c: field_j[r, c], field.shape, jnp.array([0.55, 0.55]), RES)
    assert math.isinf(float(unreachable))
    assert float(planner.field_distance(lambda r, c: field_j[r, c], field.shape, jnp.array([0.15, 0.15]), RES)) \
        == pytest.approx(math.hypot(0.1, 0.1), abs=1e-6)
