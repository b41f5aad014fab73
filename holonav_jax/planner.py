"""Wavefront global planner.

`cost_to_go` is the wavefront (an 8-connected grid Dijkstra, computed as a jittable fixed-point
relaxation): the geodesic distance in metres from the goal cell to every cell. A diagonal step costs
sqrt(2) * res and is allowed only when both orthogonal neighbours it cuts past are traversable, so a
path never squeezes between two diagonal obstacles. `trace` follows such a field down from a start
cell, and `plan` puts both together on the robot-radius-inflated known map (the global plan).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from holonav_jax import maps

# Relaxation sweeps per while-loop iteration: amortises the convergence test.
_SWEEPS_PER_CHECK = 8

_ORTHOGONAL = ((1, 0), (-1, 0), (0, 1), (0, -1))
_DIAGONAL = ((1, 1), (1, -1), (-1, 1), (-1, -1))


def _shift(a: jax.Array, dr: int, dc: int, fill) -> jax.Array:
    """out[r, c] = a[r + dr, c + dc], `fill` outside the array."""
    h, w = a.shape
    padded = jnp.pad(a, 1, constant_values=fill)
    return jax.lax.dynamic_slice(padded, (1 + dr, 1 + dc), (h, w))


def cost_to_go(traversable: jax.Array, goal_rc: jax.Array, resolution: float) -> jax.Array:
    """f32[H, W]: geodesic distance (metres) from every cell to `goal_rc`, `inf` where unreachable.

    Args:
      traversable: bool[H, W], True where the robot's centre may be (typically the occupancy grid
        inflated by the robot radius, negated).
      goal_rc: int[2], (row, col) of the goal cell. A non-traversable goal makes everything `inf`.
      resolution: metres per cell.
    """
    traversable = jnp.asarray(traversable, bool)
    goal_rc = jnp.asarray(goal_rc, jnp.int32)
    h, w = traversable.shape
    inf = jnp.float32(jnp.inf)
    step = jnp.float32(resolution)
    diag = jnp.float32(resolution * math.sqrt(2.0))
    # Diagonal move (dr, dc) from (r, c) needs (r + dr, c) and (r, c + dc) traversable.
    diag_ok = [(_shift(traversable, dr, 0, False) & _shift(traversable, 0, dc, False)) for dr, dc in _DIAGONAL]

    def relax(d):
        best = d
        for dr, dc in _ORTHOGONAL:
            best = jnp.minimum(best, _shift(d, dr, dc, inf) + step)
        for ok, (dr, dc) in zip(diag_ok, _DIAGONAL):
            best = jnp.minimum(best, jnp.where(ok, _shift(d, dr, dc, inf) + diag, inf))
        return jnp.where(traversable, best, inf)

    def sweeps(state):
        d, _ = state
        new = jax.lax.fori_loop(0, _SWEEPS_PER_CHECK, lambda _, x: relax(x), d)
        return new, jnp.any(new != d)

    inside = (goal_rc[0] >= 0) & (goal_rc[0] < h) & (goal_rc[1] >= 0) & (goal_rc[1] < w)
    goal_ok = inside & traversable[jnp.clip(goal_rc[0], 0, h - 1), jnp.clip(goal_rc[1], 0, w - 1)]
    d0 = jnp.full((h, w), inf).at[goal_rc[0], goal_rc[1]].set(jnp.where(goal_ok, 0.0, inf), mode="drop")
    d, _ = jax.lax.while_loop(lambda s: s[1], sweeps, (d0, goal_ok))
    return d


# The 8 moves of the trace, and their lengths in cells.
_MOVES = _ORTHOGONAL + _DIAGONAL
_MOVE_CELLS = (1.0,) * 4 + (math.sqrt(2.0),) * 4


def trace(field: jax.Array, traversable: jax.Array, start_rc: jax.Array, resolution: float,
          max_points: int) -> tuple[jax.Array, jax.Array]:
    """Follow a cost-to-go `field` down from `start_rc` to its goal, one cell per point.

    Each step moves to the neighbour minimising `field[n] + move length` (the Dijkstra predecessor
    relation), under the same move rules as `cost_to_go`, so the traced length equals the geodesic.
    Returns (int32[max_points, 2] (row, col) cells padded with the last one, int32 number of valid
    points; 0 if the start cannot reach the goal). A plan longer than `max_points` is cut there.
    """
    h, w = field.shape
    start_rc = jnp.asarray(start_rc, jnp.int32)
    moves = jnp.asarray(_MOVES, jnp.int32)
    move_len = jnp.asarray(_MOVE_CELLS, jnp.float32) * resolution

    def cost_of(rc):
        nb = rc[None, :] + moves  # [8, 2]
        inside = (nb[:, 0] >= 0) & (nb[:, 0] < h) & (nb[:, 1] >= 0) & (nb[:, 1] < w)
        nbc = jnp.clip(nb, 0, jnp.array([h - 1, w - 1]))
        ok = inside & traversable[nbc[:, 0], nbc[:, 1]]
        # diagonal (dr, dc) needs (r + dr, c) and (r, c + dc) traversable
        side_a = jnp.clip(rc[None, :] + moves * jnp.array([1, 0]), 0, jnp.array([h - 1, w - 1]))
        side_b = jnp.clip(rc[None, :] + moves * jnp.array([0, 1]), 0, jnp.array([h - 1, w - 1]))
        diagonal = jnp.arange(8) >= 4
        ok &= ~diagonal | (traversable[side_a[:, 0], side_a[:, 1]] & traversable[side_b[:, 0], side_b[:, 1]])
        return nb, jnp.where(ok, field[nbc[:, 0], nbc[:, 1]] + move_len, jnp.inf)

    def step(rc, _):
        at_goal = field[rc[0], rc[1]] <= 0.0
        nb, cost = cost_of(rc)
        nxt = jnp.where(at_goal | ~jnp.isfinite(jnp.min(cost)), rc, nb[jnp.argmin(cost)])
        return nxt, rc

    reachable = jnp.isfinite(field[start_rc[0], start_rc[1]])
    last, cells = jax.lax.scan(step, start_rc, None, length=max_points)
    # Valid points: up to and including the first goal cell.
    at_goal = field[cells[:, 0], cells[:, 1]] <= 0.0
    first_goal = jnp.argmax(at_goal)
    length = jnp.where(jnp.any(at_goal), first_goal + 1, max_points)
    length = jnp.where(reachable, length, 0).astype(jnp.int32)
    idx = jnp.minimum(jnp.arange(max_points), jnp.maximum(length - 1, 0))
    return cells[idx], length


def plan(known: jax.Array, resolution: float, start_xy: jax.Array, goal_xy: jax.Array, robot_radius: float,
         max_points: int) -> tuple[jax.Array, jax.Array]:
    """Global plan on the `known` grid inflated by `robot_radius`: the wavefront from the goal, traced
    from the start. Returns (f32[max_points, 2] cell centres in metres, padded with the last one;
    int32 number of valid points, 0 when the start cannot reach the goal). Unknown obstacles are not in
    `known`, exactly as on a real robot.
    """
    known = jnp.asarray(known, bool)
    traversable = maps.distance_transform(known, resolution) > robot_radius
    to_cell = lambda xy: jnp.floor(jnp.asarray(xy, jnp.float32)[::-1] / resolution).astype(jnp.int32)
    field = cost_to_go(traversable, to_cell(goal_xy), resolution)
    cells, length = trace(field, traversable, to_cell(start_xy), resolution, max_points)
    return (cells[:, ::-1].astype(jnp.float32) + 0.5) * resolution, length


# ------------------------------------------------------------------------- features of a stored plan
def arc_lengths(path: jax.Array) -> jax.Array:
    """f32[P]: metres along `path` from its first point (padding repeats the last point, adding 0)."""
    seg = jnp.linalg.norm(jnp.diff(path, axis=0), axis=1)
    return jnp.concatenate([jnp.zeros(1, path.dtype), jnp.cumsum(seg)])


def closest_point(path: jax.Array, length: jax.Array, xy: jax.Array) -> jax.Array:
    """int32 index of the valid plan point nearest to `xy` (0 for an empty plan)."""
    d2 = jnp.sum((path - xy) ** 2, axis=1)
    d2 = jnp.where(jnp.arange(path.shape[0]) < jnp.maximum(length, 1), d2, jnp.inf)
    return jnp.argmin(d2).astype(jnp.int32)


def waypoints(path: jax.Array, length: jax.Array, start: jax.Array, count: int, spacing: int) -> jax.Array:
    """f32[count, 2]: plan points `start, start + spacing, ...`; when the plan runs out, the last point
    taken fills the rest (paper: every 5th point, 50 of them)."""
    last = jnp.maximum(length, 1) - 1
    last_taken = start + spacing * ((last - start) // spacing)
    return path[jnp.minimum(start + spacing * jnp.arange(count), last_taken)]


def subgoal(path: jax.Array, length: jax.Array, start: jax.Array, lookahead: float, goal_xy: jax.Array) -> jax.Array:
    """f32[2]: the first plan point at least `lookahead` metres along the plan after `start`; the goal
    itself when less than that remains."""
    cum = arc_lengths(path)
    idx = jnp.arange(path.shape[0])
    ahead = (idx >= start) & (idx < length) & (cum - cum[start] >= lookahead)
    return jnp.where(jnp.any(ahead), path[jnp.argmax(ahead)], goal_xy)


def remaining_length(path: jax.Array, length: jax.Array, start: jax.Array) -> jax.Array:
    """f32 metres along the plan from point `start` to its last point."""
    cum = arc_lengths(path)
    return cum[jnp.maximum(length, 1) - 1] - cum[start]
