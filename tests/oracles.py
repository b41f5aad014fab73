"""Brute-force numpy references the tests compare against (float64, no cleverness)."""

from __future__ import annotations

import heapq
import math

import numpy as np


def laser(occupied: np.ndarray, resolution: float, pose, num_beams: int, max_range: float,
          circles: np.ndarray | None = None) -> np.ndarray:
    """Ranges by intersecting every beam with every occupied cell (slab test) and every circle."""
    x0, y0, th = (float(v) for v in pose)
    rows, cols = np.nonzero(occupied)
    xmin, ymin = cols * resolution, rows * resolution
    xmax, ymax = xmin + resolution, ymin + resolution
    out = np.full(num_beams, float(max_range))
    for i in range(num_beams):
        a = th + i * 2.0 * math.pi / num_beams
        dx, dy = math.cos(a), math.sin(a)
        best = float(max_range)
        if rows.size:
            with np.errstate(divide="ignore", invalid="ignore"):
                tx1, tx2 = (xmin - x0) / dx, (xmax - x0) / dx
                ty1, ty2 = (ymin - y0) / dy, (ymax - y0) / dy
            if dx == 0.0:
                tx1 = np.where((x0 >= xmin) & (x0 <= xmax), -np.inf, np.inf)
                tx2 = np.where((x0 >= xmin) & (x0 <= xmax), np.inf, -np.inf)
            if dy == 0.0:
                ty1 = np.where((y0 >= ymin) & (y0 <= ymax), -np.inf, np.inf)
                ty2 = np.where((y0 >= ymin) & (y0 <= ymax), np.inf, -np.inf)
            t_near = np.maximum(np.minimum(tx1, tx2), np.minimum(ty1, ty2))
            t_far = np.minimum(np.maximum(tx1, tx2), np.maximum(ty1, ty2))
            hit = t_far >= np.maximum(t_near, 0.0)
            if hit.any():
                best = min(best, float(np.min(np.maximum(t_near[hit], 0.0))))
        if circles is not None:
            for cx, cy, r in circles:
                if r <= 0:
                    continue
                ox, oy = cx - x0, cy - y0
                c = ox * ox + oy * oy - r * r
                if c <= 0:
                    best = 0.0
                    continue
                b = ox * dx + oy * dy
                disc = b * b - c
                if disc >= 0 and b > 0:
                    best = min(best, b - math.sqrt(disc))
        out[i] = best
    return out


def dijkstra(traversable: np.ndarray, goal_rc, resolution: float) -> np.ndarray:
    """8-connected Dijkstra with the wavefront's rules (diagonal only past two free orthogonals)."""
    h, w = traversable.shape
    free = traversable.tolist()  # Python lists: element access is several times faster than numpy's
    dist = [[math.inf] * w for _ in range(h)]
    gr, gc = goal_rc
    if not free[gr][gc]:
        return np.asarray(dist)
    dist[gr][gc] = 0.0
    heap = [(0.0, gr, gc)]
    diagonal = resolution * math.sqrt(2.0)
    moves = [(1, 0, resolution), (-1, 0, resolution), (0, 1, resolution), (0, -1, resolution),
             (1, 1, diagonal), (1, -1, diagonal), (-1, 1, diagonal), (-1, -1, diagonal)]
    while heap:
        d, r, c = heapq.heappop(heap)
        if d > dist[r][c]:
            continue
        for dr, dc, step in moves:
            nr, nc = r + dr, c + dc
            if not (0 <= nr < h and 0 <= nc < w and free[nr][nc]):
                continue
            if dr and dc and not (free[r + dr][c] and free[r][c + dc]):
                continue
            nd = d + step
            if nd < dist[nr][nc]:
                dist[nr][nc] = nd
                heapq.heappush(heap, (nd, nr, nc))
    return np.asarray(dist)


def point_clearance(occupied: np.ndarray, resolution: float, x: float, y: float) -> float:
    """Exact distance from (x, y) to the nearest occupied cell (as a box); inf if none."""
    rows, cols = np.nonzero(occupied)
    if rows.size == 0:
        return math.inf
    gx = np.maximum(np.maximum(cols * resolution - x, x - (cols + 1) * resolution), 0.0)
    gy = np.maximum(np.maximum(rows * resolution - y, y - (rows + 1) * resolution), 0.0)
    return float(np.sqrt(np.min(gx * gx + gy * gy)))


def distance_transform(occupied: np.ndarray, resolution: float) -> np.ndarray:
    """Distance from every cell centre to the nearest occupied box (brute force)."""
    h, w = occupied.shape
    out = np.empty((h, w))
    for r in range(h):
        for c in range(w):
            out[r, c] = point_clearance(occupied, resolution, (c + 0.5) * resolution, (r + 0.5) * resolution)
    return out
