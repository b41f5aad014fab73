"""Exact any-angle shortest-path length on an occupancy grid, for the evaluation's SPL (numpy, outside jit).

The wavefront's cost-to-go (`planner.cost_to_go`) is an 8-connected distance: it overestimates a
straight line by up to 8.2 % (at 22.5 degrees off the grid axes), and as SPL's shortest path that lets a
driven path up to that much longer than the optimum score 1. Here the blocked cells are taken as what
they are, a union of squares, and the shortest path among them is found on their visibility graph: a
shortest path among polygons is straight between the obstacles' convex corners, so A* over the start,
the goal and those corners (an edge wherever a straight segment stays in free cells) gives its exact
length, up to the sampling of the segments through blocked cells (`spacing` cells between samples).

Free space follows the wavefront's rules: a path may run along a blocked cell's edge or touch its
corner, but not slip between two blocked cells that meet only at a corner (the wavefront's diagonal
move needs both orthogonal neighbours traversable). Such a pinch is a single point, which samples would
almost always miss, so a segment is checked against every pinch exactly. The map's border is blocked.
"""

from __future__ import annotations

import heapq

import numpy as np

_EPS = 1e-6  # cells: the offsets that tell which cells a sample point touches


def _corner_cells(blocked: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """bool[H + 1, W + 1] each: whether the cell below-left, below-right, above-left and above-right of
    each cell corner (row y, column x of the corner lattice) is blocked (the map's outside is)."""
    b = np.pad(blocked, 1, constant_values=True)
    return b[:-1, :-1], b[:-1, 1:], b[1:, :-1], b[1:, 1:]


def convex_corners(blocked: np.ndarray) -> np.ndarray:
    """f64[K, 2] (x, y) in cells of every cell corner with exactly one of its four cells blocked
    (the map's outside counts as blocked): the only points where a shortest path can bend."""
    count = sum(c.astype(int) for c in _corner_cells(blocked))
    rows, cols = np.nonzero(count == 1)  # corner (x = col, y = row) of the unpadded grid
    return np.stack([cols, rows], axis=1).astype(np.float64)


def pinch_corners(blocked: np.ndarray) -> np.ndarray:
    """bool[H + 1, W + 1] (row y, column x of the corner lattice): the corners where two blocked cells
    meet diagonally and the other two of the four are free, which no path may pass through."""
    low_left, low_right, high_left, high_right = _corner_cells(blocked)
    return ((low_left & high_right & ~low_right & ~high_left)
            | (low_right & high_left & ~low_left & ~high_right))


def visible_from(blocked: np.ndarray, a: np.ndarray, targets: np.ndarray, spacing: float = 0.25) -> np.ndarray:
    """bool[N]: whether the straight segment from point `a` to each of `targets` [N, 2] (x, y in cells)
    stays in free space: blocked cells checked at samples at most `spacing` cells apart, pinches
    (`pinch_corners`) exactly, away from the segment's ends (`spacing` < 1 keeps a sample within half a
    cell of every corner the segment passes)."""
    if not 0 < spacing < 1:
        raise ValueError(f"spacing must be in (0, 1) cells, got {spacing}")
    h, w = blocked.shape
    padded = np.pad(blocked, 1, constant_values=True)
    delta = targets - a
    samples = np.maximum(2, np.ceil(np.hypot(delta[:, 0], delta[:, 1]) / spacing).astype(int) + 1)
    segment = np.repeat(np.arange(len(targets)), samples)
    first = np.repeat(np.cumsum(samples) - samples, samples)
    t = (np.arange(segment.size) - first) / np.repeat(samples - 1, samples)
    points = a + t[:, None] * delta[segment]
    touched = {}
    for sx in (-_EPS, _EPS):
        for sy in (-_EPS, _EPS):
            col = np.clip(np.floor(points[:, 0] + sx).astype(int) + 1, 0, w + 1)
            row = np.clip(np.floor(points[:, 1] + sy).astype(int) + 1, 0, h + 1)
            touched[sx > 0, sy > 0] = padded[row, col]
    count = sum(v.astype(int) for v in touched.values())
    # Three or four blocked around a point: inside an obstacle (or at its concave corner).
    bad = count >= 3
    # A pinch on the segment: the corner nearest to one of its samples, on its line, between its ends.
    corner = np.rint(points)
    cx = np.clip(corner[:, 0].astype(int), 0, w)
    cy = np.clip(corner[:, 1].astype(int), 0, h)
    d = delta[segment]
    rel = corner - a
    cross = d[:, 0] * rel[:, 1] - d[:, 1] * rel[:, 0]
    along = d[:, 0] * rel[:, 0] + d[:, 1] * rel[:, 1]
    length = np.hypot(d[:, 0], d[:, 1])
    on_segment = ((np.abs(cross) <= _EPS * length) & (along > _EPS * length)
                  & (along < length * length - _EPS * length))
    bad |= pinch_corners(blocked)[cy, cx] & on_segment
    ok = np.ones(len(targets), bool)
    np.logical_and.at(ok, segment, ~bad)
    return ok


def any_angle_length(traversable: np.ndarray, start_xy, goal_xy, resolution: float) -> float:
    """Metres of the shortest path from `start_xy` to `goal_xy` (x, y in metres) through `traversable`
    cells (bool[H, W]: where the robot's centre may be, i.e. the grid inflated by its radius).

    Raises ValueError if the goal cannot be reached.
    """
    blocked = ~np.asarray(traversable, bool)
    start = np.asarray(start_xy, np.float64)[:2] / resolution
    goal = np.asarray(goal_xy, np.float64)[:2] / resolution
    nodes = np.concatenate([start[None], goal[None], convex_corners(blocked)])
    to_goal = np.hypot(*(nodes - goal).T)  # the A* heuristic: admissible, a straight line
    cost = np.full(len(nodes), np.inf)
    cost[0] = 0.0
    closed = np.zeros(len(nodes), bool)
    heap = [(to_goal[0], 0)]
    while heap:
        _, u = heapq.heappop(heap)
        if closed[u]:
            continue
        if u == 1:
            return float(cost[1] * resolution)
        closed[u] = True
        candidates = np.nonzero(~closed)[0]
        through_u = cost[u] + np.hypot(*(nodes[candidates] - nodes[u]).T)
        better = through_u < cost[candidates]
        candidates, through_u = candidates[better], through_u[better]
        seen = visible_from(blocked, nodes[u], nodes[candidates])
        for v, c in zip(candidates[seen], through_u[seen]):
            cost[v] = c
            heapq.heappush(heap, (c + to_goal[v], int(v)))
    raise ValueError(f"goal {tuple(goal_xy)} cannot be reached from start {tuple(start_xy[:2])}")
