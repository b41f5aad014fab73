"""The exact any-angle shortest path of SPL against hand-computed lengths and the wavefront's bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from holonav_jax import planner, shortest_path

RES = 0.1


def _wavefront(traversable, start_rc, goal_rc):
    return float(np.asarray(planner.cost_to_go(traversable, np.array(goal_rc), RES))[start_rc])


def _centre(rc):
    return ((rc[1] + 0.5) * RES, (rc[0] + 0.5) * RES)


def test_open_grid_gives_the_straight_line_where_the_wavefront_is_8_percent_long():
    free = np.ones((100, 100), bool)
    start, goal = (1.05, 1.05), (8.05, 1.05 + 7.0 * math.tan(math.radians(22.5)))
    straight = math.hypot(goal[0] - start[0], goal[1] - start[1])
    assert shortest_path.any_angle_length(free, start, goal, RES) == pytest.approx(straight, abs=1e-9)
    assert _wavefront(free, (10, 10), (int(goal[1] / RES), 80)) > 1.06 * straight  # what SPL used before


def test_path_round_a_wall_goes_over_its_corners():
    """A wall of cells x in [4, 6) m, y in [0, 7) m between start (2, 2) and goal (8, 2): the shortest
    path is (2, 2) -> (4, 7) -> (6, 7) -> (8, 2), 2 sqrt(29) + 2 m."""
    free = np.ones((100, 100), bool)
    free[0:70, 40:60] = False
    length = shortest_path.any_angle_length(free, (2.0, 2.0), (8.0, 2.0), RES)
    assert length == pytest.approx(2 * math.sqrt(29.0) + 2.0, abs=1e-9)


def test_no_slipping_between_cells_that_meet_at_a_corner():
    """Two blocked columns joined only diagonally at (x, y) = (5, 5) m: the wavefront cannot pass that
    point, so neither may the shortest path; it goes round the top end (5, 9) m instead."""
    free = np.ones((100, 100), bool)
    free[0:50, 49] = False  # x in [4.9, 5.0), y < 5
    free[50:90, 50] = False  # x in [5.0, 5.1), 5 <= y < 9
    start, goal = (4.0, 5.0), (6.0, 5.0)
    length = shortest_path.any_angle_length(free, start, goal, RES)
    assert length == pytest.approx(math.hypot(1.0, 4.0) + math.hypot(0.9, 4.0) + 0.1, abs=1e-9)


def test_no_slipping_through_a_pinch_off_the_samples():
    """The same two columns: a start off the centre line and a slanted pair, whose straight segments
    cross the pinch between samples, go round the top end too; and where the two blocks of free space
    meet only at a pinch, the goal cannot be reached."""
    free = np.ones((100, 100), bool)
    free[0:50, 49] = False
    free[50:90, 50] = False
    top = math.hypot(0.9, 4.0) + 0.1  # from (5.0, 9.0) over the column's top to the goal (6, 5)
    assert shortest_path.any_angle_length(free, (4.03, 5.0), (6.0, 5.0), RES) == pytest.approx(
        math.hypot(0.97, 4.0) + top, abs=1e-9)
    assert shortest_path.any_angle_length(free, (4.0, 5.3), (6.0, 4.7), RES) == pytest.approx(
        math.hypot(1.0, 3.7) + 0.1 + math.hypot(0.9, 4.3), abs=1e-9)
    quadrants = np.ones((100, 100), bool)
    quadrants[0:50, 0:50] = False  # x, y < 5 m
    quadrants[50:100, 50:100] = False  # x, y >= 5 m
    for start, goal in [((2.55, 7.45), (7.45, 2.55)), ((2.55, 7.45), (8.45, 1.55)), ((3.0, 7.0), (7.13, 2.87))]:
        with pytest.raises(ValueError, match="cannot be reached"):
            shortest_path.any_angle_length(quadrants, start, goal, RES)


def _dijkstra_over_every_edge(traversable, start_xy, goal_xy):
    """m: Dijkstra (no heuristic) over the complete visibility graph of the start, the goal and the
    convex corners, every edge tested up front: the optimum the module's A* must find."""
    blocked = ~traversable
    nodes = np.concatenate([np.asarray([start_xy, goal_xy]) / RES, shortest_path.convex_corners(blocked)])
    cost = np.full(len(nodes), np.inf)
    cost[0] = 0.0
    done = np.zeros(len(nodes), bool)
    while not done[1]:
        u = int(np.argmin(np.where(done, np.inf, cost)))
        if not np.isfinite(cost[u]):
            return math.inf
        done[u] = True
        seen = shortest_path.visible_from(blocked, nodes[u], nodes)
        cost = np.minimum(cost, np.where(seen, cost[u] + np.hypot(*(nodes - nodes[u]).T), np.inf))
    return float(cost[1] * RES)


@pytest.mark.parametrize("seed", range(4))
def test_random_maps_lie_between_the_wavefront_bounds(seed):
    """The A* length is the optimum over the whole visibility graph, and between the wavefront's
    bounds: any path's 8-connected length is at most 1.0824 (= 1 / cos 22.5 deg) times its Euclidean length
    (plus a cell of discretisation), and the wavefront is an upper bound of the shortest path. The start
    is the cell whose wavefront most exceeds 1.0824 x the straight line (obstacles in the way), so a path
    through them, or the straight line, breaks the second bound; one start on each map is unreachable."""
    rng = np.random.default_rng(seed)
    free = np.ones((60, 60), bool)
    for _ in range(12):
        r, c = rng.integers(0, 55, 2)
        free[r:r + rng.integers(1, 8), c:c + rng.integers(1, 8)] = False
    cells = np.argwhere(free)
    goal_rc = tuple(cells[rng.integers(len(cells))])
    field = np.asarray(planner.cost_to_go(free, np.array(goal_rc), RES))
    rows, cols = np.indices(free.shape)
    straight = RES * np.hypot(rows - goal_rc[0], cols - goal_rc[1])
    excess = np.where(np.isfinite(field), field - 1.0824 * straight, -np.inf)
    start_rc = np.unravel_index(np.argmax(excess), free.shape)
    assert excess[start_rc] > 2 * RES  # obstacles in the way: the straight line would break the bound below
    blocked = free.copy()
    blocked[max(start_rc[0] - 1, 0):start_rc[0] + 2, max(start_rc[1] - 1, 0):start_rc[1] + 2] = False
    blocked[start_rc] = True  # walled in: unreachable
    with pytest.raises(ValueError, match="cannot be reached"):
        shortest_path.any_angle_length(blocked, _centre(start_rc), _centre(goal_rc), RES)
    wavefront = float(field[start_rc])
    length = shortest_path.any_angle_length(free, _centre(start_rc), _centre(goal_rc), RES)
    assert length == pytest.approx(_dijkstra_over_every_edge(free, _centre(start_rc), _centre(goal_rc)), abs=1e-9)
    assert length <= wavefront + 1e-6
    assert wavefront <= 1.0824 * length + 2 * RES


def test_segments_through_blocked_cells_are_not_visible():
    blocked = np.zeros((20, 20), bool)
    blocked[:, 10] = True
    a = np.array([5.0, 10.0])
    assert list(shortest_path.visible_from(blocked, a, np.array([[15.0, 10.0], [9.5, 19.0], [10.0, 3.0]]))) == [
        False, True, True]  # through the column; beside it; ending on its edge
    pinched = np.zeros((10, 10), bool)
    pinched[4, 4] = pinched[5, 5] = True  # meeting at the corner (x, y) = (5, 5) cells
    a = np.array([4.5, 5.5])  # in the free cell above-left of the pinch
    assert list(shortest_path.visible_from(pinched, a, np.array([[5.0, 5.0], [5.5, 4.5], [5.6, 4.5]]))) == [
        True, False, True]  # ending at the pinch; through it; past it
    assert shortest_path.visible_from(pinched, np.array([5.0, 5.0]), a[None])[0]  # starting there
    with pytest.raises(ValueError, match="spacing"):
        shortest_path.visible_from(pinched, a, np.array([[5.5, 4.5]]), spacing=1.0)
