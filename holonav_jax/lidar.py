"""Jittable 2-D laser scan on an occupancy grid plus circles, exact to the grid.

How it is exact and fast: every level carries a small acceleration table (`ray_tables`, built once at
level creation). For each cell and each of the four ray quadrants it stores
  * the side of the largest free square that has this cell as its corner and extends in the quadrant,
  * the free run along the row in the quadrant's x direction, and along the column in its y direction.
A ray standing in a free cell may jump straight to where it leaves the largest of these free regions: no
occupied cell can lie in between. It always leaves through a cell boundary, so when the cell it enters
is occupied, the hit distance is the exact boundary crossing (no sampling, no missed corners). Open space
is crossed in one or two jumps, a ray running along an axis-aligned wall in one; measured on generated
maps no beam needs more than about a dozen jumps. The march stops as soon as every beam is resolved.

Circles (the crowd) are intersected analytically and combined with `min`.
"""

from __future__ import annotations

import math
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

# Bit layout of a packed (uint16) table entry: three 5-bit fields.
_SQUARE_SHIFT, _ROW_SHIFT, _COL_SHIFT = 0, 5, 10
_FIELD = 31
_MIN_DIR = 1e-7  # |cos| / |sin| below this is treated as this (avoids 1/0 along the axes)
# The marcher packs (row, col) into one int32, row << _CELL_BITS | col; negative values mark resolved beams.
_CELL_BITS = 15
_CELL_STRIDE = 1 << _CELL_BITS
_DONE = -1  # resolved: hit, out of range, or started outside the grid
_LEFT_GRID = -2  # left the grid without a hit (reads max range)


def _shift(a: jax.Array, dr: int, dc: int) -> jax.Array:
    """out[r, c] = a[r + dr, c + dc], 0 (= occupied) outside the grid."""
    h, w = a.shape
    padded = jnp.pad(a, 1)
    return jax.lax.dynamic_slice(padded, (1 + dr, 1 + dc), (h, w))


def ray_tables(occupied: jax.Array, cap: int) -> jax.Array:
    """uint16[H, W, 4]: the laser's acceleration table of a grid (see the module docstring).

    Quadrant `q = 2 * (dir_y > 0) + (dir_x > 0)` is the last axis, so the four entries of a cell share a
    cache line (a small table matters: the march is bound by memory traffic). Entry bits 0-4: free-square
    side (cells; 0 marks an occupied cell), bits 5-9: free run along the row, bits 10-14: free run along
    the column, all counted from the cell itself and capped at `cap` (<= 31; a capped value is still a
    safe bound, it only costs an extra jump). Cells outside the grid count as occupied.
    """
    if not 1 <= cap <= _FIELD:
        raise ValueError(f"cap must be in 1..{_FIELD}, got {cap}")
    free = (~jnp.asarray(occupied, bool)).astype(jnp.int32)

    def grow(neighbours):
        def body(_, v):
            nb = neighbours(v)
            return free * (1 + jnp.minimum(nb, cap - 1))
        return jax.lax.fori_loop(0, cap, body, free)

    tables = []
    for sy in (-1, 1):
        for sx in (-1, 1):
            square = grow(lambda v: jnp.minimum(jnp.minimum(_shift(v, 0, sx), _shift(v, sy, 0)), _shift(v, sy, sx)))
            row_run = grow(lambda v: _shift(v, 0, sx))
            col_run = grow(lambda v: _shift(v, sy, 0))
            packed = (square << _SQUARE_SHIFT) | (row_run << _ROW_SHIFT) | (col_run << _COL_SHIFT)
            tables.append(packed.astype(jnp.uint16))
    return jnp.stack(tables, axis=-1)


Lookup = Callable[[jax.Array, jax.Array, jax.Array], jax.Array]


def march(lookup: Lookup, shape: tuple[int, int], x0: jax.Array, y0: jax.Array, dx: jax.Array,
          dy: jax.Array, max_cells: float, max_iters: int) -> tuple[jax.Array, jax.Array]:
    """Distance (in cells) along each ray to the first occupied cell, at most `max_cells`.

    Args:
      lookup: `(quadrant, row, col) -> uint16` entries of `ray_tables` (vectorised over beams).
      shape: (H, W) of the grid.
      x0, y0: ray origin in cell units (scalars: all beams share it).
      dx, dy: f32[B] unit directions.
      max_cells: range limit in cells, a scalar or f32[B] (e.g. the distance to a circle already hit).
      max_iters: safety cap of jumps; see `LaserConfig.max_march_iters`.
    Returns:
      (f32[B] distances in cells, int32 number of jumps the slowest beam needed).
    A ray that leaves the grid reads `max_cells`; an origin inside an occupied cell reads 0.
    """
    h, w = shape
    dx = jnp.where(jnp.abs(dx) < _MIN_DIR, _MIN_DIR, dx)
    dy = jnp.where(jnp.abs(dy) < _MIN_DIR, _MIN_DIR, dy)
    east, north = dx > 0, dy > 0
    sx = jnp.where(east, 1, -1)
    sy = jnp.where(north, 1, -1)
    inv_dx, inv_dy = 1.0 / dx, 1.0 / dy
    # The vertical boundary n cells ahead of column c is at x = c + n (east) or c + 1 - n (west); the ray
    # reaches it at t = c * inv_dx + off_x + n * |inv_dx|. Same for rows.
    off_x = (jnp.where(east, 0.0, 1.0) - x0) * inv_dx
    off_y = (jnp.where(north, 0.0, 1.0) - y0) * inv_dy
    step_x, step_y = jnp.abs(inv_dx), jnp.abs(inv_dy)
    quadrant = 2 * north.astype(jnp.int32) + east.astype(jnp.int32)
    n_beams = dx.shape[0]
    c0 = jnp.floor(x0).astype(jnp.int32)
    r0 = jnp.floor(y0).astype(jnp.int32)
    outside0 = (r0 < 0) | (r0 >= h) | (c0 < 0) | (c0 >= w)
    max_cells = jnp.broadcast_to(jnp.asarray(max_cells, jnp.float32), (n_beams,))
    # State: t (cells travelled) and the packed cell the ray stands in, negative once resolved. Two
    # arrays only: XLA duplicates the body's arithmetic into every output's fusion.
    t = jnp.where(outside0, max_cells, jnp.zeros(n_beams))
    cell = jnp.full(n_beams, jnp.where(outside0, _DONE, r0 * _CELL_STRIDE + c0))
    # Materialise the loop invariants once: without the barrier XLA may fuse (and so recompute) them
    # inside every iteration of the loop body.
    dy, dx, inv_dx, inv_dy, off_x, off_y, step_x, step_y, sx, sy, quadrant, max_cells = jax.lax.optimization_barrier(
        (dy, dx, inv_dx, inv_dy, off_x, off_y, step_x, step_y, sx, sy, quadrant, max_cells))

    def body(state):
        t, cell, it = state
        active = cell >= 0
        r = jnp.clip(cell >> _CELL_BITS, 0, h - 1)
        c = jnp.clip(cell & (_CELL_STRIDE - 1), 0, w - 1)
        v = lookup(quadrant, r, c).astype(jnp.int32)
        k = (v >> _SQUARE_SHIFT) & _FIELD
        a = (v >> _ROW_SHIFT) & _FIELD
        b = (v >> _COL_SHIFT) & _FIELD
        stop = ~active | (k == 0) | (t >= max_cells)  # resolved, hit (occupied cell), or out of range
        # Exits of the three free regions: the square, the row strip, the column strip.
        tx = c.astype(jnp.float32) * inv_dx + off_x
        ty = r.astype(jnp.float32) * inv_dy + off_y
        sq_x, sq_y = tx + k * step_x, ty + k * step_y
        row_x, row_y = tx + a * step_x, ty + step_y
        col_x, col_y = tx + step_x, ty + b * step_y
        sq_t, row_t, col_t = jnp.minimum(sq_x, sq_y), jnp.minimum(row_x, row_y), jnp.minimum(col_x, col_y)
        use_sq = (sq_t >= row_t) & (sq_t >= col_t)
        use_row = ~use_sq & (row_t >= col_t)
        t_new = jnp.where(use_sq, sq_t, jnp.where(use_row, row_t, col_t))
        via_x = jnp.where(use_sq, sq_x <= sq_y, jnp.where(use_row, row_x <= row_y, col_x <= col_y))
        cells = jnp.where(use_sq, k, jnp.where(use_row, jnp.where(via_x, a, 1), jnp.where(via_x, 1, b)))
        # The coordinate along the exit side comes from a floor at the crossing point; near a corner,
        # rounding could put it outside the region just crossed and make the ray step back and forth.
        # Clamping it into the region keeps (sx * col, sy * row) strictly advancing: the march ends.
        rows_spanned = jnp.where(use_sq, k - 1, jnp.where(use_row, 0, b - 1))
        cols_spanned = jnp.where(use_sq, k - 1, jnp.where(use_row, a - 1, 0))
        r_cross = _clamp_ahead(jnp.floor(y0 + t_new * dy).astype(jnp.int32), r, sy, rows_spanned)
        c_cross = _clamp_ahead(jnp.floor(x0 + t_new * dx).astype(jnp.int32), c, sx, cols_spanned)
        r_new = jnp.where(via_x, r_cross, r + sy * cells)
        c_new = jnp.where(via_x, c + sx * cells, c_cross)
        left_grid = (r_new < 0) | (r_new >= h) | (c_new < 0) | (c_new >= w)
        cell_next = jnp.where(left_grid, _LEFT_GRID, r_new * _CELL_STRIDE + c_new)
        # t's update does not depend on the new cell (a ray leaving the grid is marked in `cell` and set
        # to max range at the end), which keeps the floors and clamps out of t's fusion.
        cell_out = jnp.where(stop, jnp.where(active, _DONE, cell), cell_next)  # keeps _LEFT_GRID marks
        return jnp.where(stop, t, jnp.maximum(t_new, t)), cell_out, it + 1

    def cond(state):
        return jnp.any(state[1] >= 0) & (state[2] < max_iters)

    t, cell, iters = jax.lax.while_loop(cond, body, (t, cell, jnp.int32(0)))
    return jnp.where(cell == _LEFT_GRID, max_cells, jnp.minimum(t, max_cells)), iters


def _clamp_ahead(value: jax.Array, start: jax.Array, sign: jax.Array, span: jax.Array) -> jax.Array:
    """`value` clamped to the cells from `start` to `start + sign * span`."""
    end = start + sign * span
    return jnp.clip(value, jnp.minimum(start, end), jnp.maximum(start, end))


def beam_offsets(num_beams: int) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of the beam angles relative to the heading (beam i at i * 2 pi / num_beams)."""
    angles = np.arange(num_beams) * (2.0 * math.pi / num_beams)
    return np.cos(angles).astype(np.float32), np.sin(angles).astype(np.float32)


def beam_directions(theta: jax.Array, num_beams: int) -> tuple[jax.Array, jax.Array]:
    """World-frame unit directions f32[num_beams] of the beams for heading `theta` (2 trig calls)."""
    cos_off, sin_off = beam_offsets(num_beams)
    ct, st = jnp.cos(theta), jnp.sin(theta)
    return ct * cos_off - st * sin_off, st * cos_off + ct * sin_off


def circle_ranges(px: jax.Array, py: jax.Array, dx: jax.Array, dy: jax.Array, circles: jax.Array) -> jax.Array:
    """f32[B]: distance (m) along each beam to the nearest circle, `inf` if none is hit.

    `circles` is f32[K, 3] of (x, y, radius); radius <= 0 marks an absent circle. An origin inside a
    circle reads 0.
    """
    ox = circles[:, 0] - px
    oy = circles[:, 1] - py
    rad = circles[:, 2]
    c = ox * ox + oy * oy - rad * rad  # [K]; < 0 inside
    # [K, B] with the reduction over the leading axis: elementwise mins, which vectorise well on CPU.
    b = ox[:, None] * dx[None, :] + oy[:, None] * dy[None, :]
    disc = b * b - c[:, None]
    t = b - jnp.sqrt(jnp.maximum(disc, 0.0))
    hit = (disc >= 0.0) & (b > 0.0) & (rad[:, None] > 0.0)
    t = jnp.where(hit, t, jnp.inf)
    t = jnp.where((c <= 0.0)[:, None] & (rad > 0.0)[:, None], 0.0, t)
    return jnp.min(t, axis=0, initial=jnp.inf)


def cast(lookup: Lookup, shape: tuple[int, int], resolution: float, pose: jax.Array, num_beams: int,
         max_range: float, max_iters: int, circles: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """Scan (f32[num_beams], metres in [0, max_range]) and jumps needed, from a table `lookup`.

    This is the one ray-casting routine: the environment calls it with its level pool's tables,
    `scan` with tables built on the spot.
    """
    dx, dy = beam_directions(pose[2], num_beams)
    limit = jnp.full(num_beams, max_range, jnp.float32)
    if circles is not None:  # circles first: a beam stops marching where it meets one
        limit = jnp.minimum(limit, circle_ranges(pose[0], pose[1], dx, dy, circles))
        dx, dy, limit = jax.lax.optimization_barrier((dx, dy, limit))
    cells, iters = march(lookup, shape, pose[0] / resolution, pose[1] / resolution, dx, dy,
                         limit / resolution, max_iters)
    return jnp.clip(cells * resolution, 0.0, max_range), iters


def table_lookup(tables: jax.Array) -> Lookup:
    """A `lookup` reading a single grid's `ray_tables` output (through a flat index: faster on CPU)."""
    _, w, quadrants = tables.shape
    flat = tables.reshape(-1)
    return lambda q, r, c: flat[(r * w + c) * quadrants + q]


def scan(occupied: jax.Array, resolution: float, pose: jax.Array, num_beams: int, max_range: float,
         circles: jax.Array | None = None, max_iters: int = 64) -> jax.Array:
    """f32[num_beams]: laser ranges (metres) from `pose = (x, y, theta)` on `occupied` plus `circles`.

    Beam i points at `theta + i * 2 pi / num_beams`; a beam that hits nothing reads `max_range`. The pose
    must lie inside the grid (origin at (0, 0), `resolution` metres per cell). `circles` is f32[K, 3] of
    (x, y, radius), radius 0 = absent. Builds the acceleration table first; the environment keeps one per
    level instead.
    """
    occupied = jnp.asarray(occupied, bool)
    cap = min(_FIELD, int(math.ceil(max_range / resolution)) + 2)
    tables = ray_tables(occupied, cap)
    pose = jnp.asarray(pose, jnp.float32)
    if circles is not None:
        circles = jnp.asarray(circles, jnp.float32).reshape(-1, 3)
    ranges, _ = cast(table_lookup(tables), occupied.shape, resolution, pose, num_beams, max_range, max_iters, circles)
    return ranges
