"""Wavefront global planner.

`cost_to_go` is the wavefront (an 8-connected grid Dijkstra, computed as a jittable fixed-point
relaxation): the geodesic distance in metres from the goal cell to every cell. A diagonal step costs
sqrt(2) * res and is allowed only when both orthogonal neighbours it cuts past are traversable, so a
path never squeezes between two diagonal obstacles. `trace` follows such a field down from a start
cell, and `plan` puts both together on the robot-radius-inflated known map (the global plan).
`PlanBuffer` / `extend_plan` re-trace a plan a few cells per step after the robot strayed from it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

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


def field_lookup(field: jax.Array):
    """`field_at(rows, cols)` for an in-memory field (indices already clipped by the caller)."""
    return lambda r, c: field[r, c]


def descend(field_at, shape: tuple[int, int], rc: jax.Array, resolution: float) -> jax.Array:
    """int32[2]: the cell after `rc` on the way down a cost-to-go field (`rc` itself at the goal or
    when no neighbour is reachable).

    `field_at(rows, cols)` reads the field (f32, metres) at in-range cells of a grid of `shape`: an
    array lookup (`field_lookup`) or a flat-index gather into a level pool. The next cell minimises
    `field[n] + move length` (the Dijkstra predecessor relation) under the move rules of `cost_to_go`,
    read off the field alone: a neighbour must be finite, and a diagonal move needs both orthogonal
    cells it cuts past finite. From a reachable cell that is exactly "traversable", so the traced length
    equals the geodesic; from an unreachable cell (a robot that strayed into the inflation margin) it
    steps onto the cheapest neighbour those rules allow, and stays when only a diagonal neighbour is
    reachable (a re-plan is then the robot's cell alone, and the subgoal the goal).
    """
    h, w = shape
    rc = jnp.asarray(rc, jnp.int32)
    moves = jnp.asarray(_MOVES, jnp.int32)
    move_len = jnp.asarray(_MOVE_CELLS, jnp.float32) * resolution
    nb = rc[None, :] + moves  # [8, 2]
    inside = (nb[:, 0] >= 0) & (nb[:, 0] < h) & (nb[:, 1] >= 0) & (nb[:, 1] < w)
    value = jnp.where(inside, field_at(jnp.clip(nb[:, 0], 0, h - 1), jnp.clip(nb[:, 1], 0, w - 1)), jnp.inf)
    finite = jnp.isfinite(value)
    # Orthogonal moves are _MOVES[0:4] = (+r, -r, +c, -c); diagonal (dr, dc) cuts past (r+dr, c) and (r, c+dc).
    side_ok = jnp.stack([finite[0] & finite[2], finite[0] & finite[3], finite[1] & finite[2], finite[1] & finite[3]])
    ok = finite & jnp.concatenate([jnp.ones(4, bool), side_ok])
    cost = jnp.where(ok, value + move_len, jnp.inf)
    at_goal = field_at(jnp.clip(rc[0], 0, h - 1), jnp.clip(rc[1], 0, w - 1)) <= 0.0
    return jnp.where(at_goal | ~jnp.any(ok), rc, nb[jnp.argmin(cost)])


def trace(field: jax.Array, start_rc: jax.Array, resolution: float, max_points: int) -> tuple[jax.Array, jax.Array]:
    """Follow a cost-to-go `field` down from `start_rc` to its goal, one cell per point (see `descend`).

    Returns (int32[max_points, 2] (row, col) cells padded with the last one, int32 number of valid
    points; 0 if the start cannot reach the goal). A plan longer than `max_points` is cut there.
    """
    start_rc = jnp.asarray(start_rc, jnp.int32)

    field_at = field_lookup(field)

    def step(rc, _):
        return descend(field_at, field.shape, rc, resolution), rc

    reachable = jnp.isfinite(field[start_rc[0], start_rc[1]])
    _, cells = jax.lax.scan(step, start_rc, None, length=max_points)
    # Valid points: up to and including the first goal cell.
    at_goal = field[cells[:, 0], cells[:, 1]] <= 0.0
    first_goal = jnp.argmax(at_goal)
    length = jnp.where(jnp.any(at_goal), first_goal + 1, max_points)
    length = jnp.where(reachable, length, 0).astype(jnp.int32)
    idx = jnp.minimum(jnp.arange(max_points), jnp.maximum(length - 1, 0))
    return cells[idx], length


def cell_of(xy: jax.Array, resolution: float) -> jax.Array:
    """int32[2] (row, col) of the cell holding point `xy` (metres)."""
    return jnp.floor(jnp.asarray(xy, jnp.float32)[::-1] / resolution).astype(jnp.int32)


def centre_of(rc: jax.Array, resolution: float) -> jax.Array:
    """f32[..., 2] (x, y) centre of cells `rc` (..., 2) (row, col)."""
    return (jnp.asarray(rc)[..., ::-1].astype(jnp.float32) + 0.5) * resolution


def field_distance(field_at, shape: tuple[int, int], xy: jax.Array, resolution: float) -> jax.Array:
    """f32 metres from point `xy` to the field's goal along a cost-to-go field (`field_at(r, c)` gives a
    cell's value): the least, over the 3x3 cells around `xy`'s cell, of the cell's value plus the straight
    distance from `xy` to its centre. Continuous in `xy` (a per-cell lookup would move in 0.1 m steps);
    `inf` when all nine cells are `inf`."""
    rc = cell_of(xy, resolution)
    offsets = jnp.stack(jnp.meshgrid(jnp.arange(-1, 2), jnp.arange(-1, 2), indexing="ij"), -1).reshape(-1, 2)
    cells = rc + offsets
    inside = jnp.all((cells >= 0) & (cells < jnp.asarray(shape)), axis=-1)
    cells = jnp.clip(cells, 0, jnp.asarray(shape) - 1)
    values = jax.vmap(lambda c: field_at(c[0], c[1]))(cells)
    hop = jnp.linalg.norm(centre_of(cells, resolution) - jnp.asarray(xy, jnp.float32), axis=-1)
    return jnp.min(jnp.where(inside, values + hop, jnp.inf))


def plan_field(known: jax.Array, resolution: float, goal_xy: jax.Array, robot_radius: float) -> jax.Array:
    """f32[H, W]: the global planner's cost-to-go (metres to `goal_xy`) on the `known` grid inflated by
    `robot_radius`; `inf` where the robot's centre cannot be or cannot reach the goal."""
    traversable = maps.distance_transform(jnp.asarray(known, bool), resolution) > robot_radius
    return cost_to_go(traversable, cell_of(goal_xy, resolution), resolution)


def plan(known: jax.Array, resolution: float, start_xy: jax.Array, goal_xy: jax.Array, robot_radius: float,
         max_points: int) -> tuple[jax.Array, jax.Array]:
    """Global plan on the `known` grid inflated by `robot_radius`: the wavefront from the goal, traced
    from the start. Returns (f32[max_points, 2] cell centres in metres, padded with the last one;
    int32 number of valid points, 0 when the start cannot reach the goal). Unknown obstacles are not in
    `known`, exactly as on a real robot.
    """
    field = plan_field(known, resolution, goal_xy, robot_radius)
    cells, length = trace(field, cell_of(start_xy, resolution), resolution, max_points)
    return centre_of(cells, resolution), length


# ------------------------------------------------------------------------- re-planning, a few cells per step
class PlanBuffer(NamedTuple):
    """The plan an environment currently follows; re-traced incrementally after the robot strays.

    Points at and past `length` are stale (every reader masks by `length`)."""

    points: jax.Array  # f32[max_points, 2] plan points (cell centres, metres)
    length: jax.Array  # int32 valid points
    head: jax.Array  # int32[2] (row, col): next cell to append while `tracing`
    tracing: jax.Array  # bool: the trace has not reached the goal yet


def full_plan(points: jax.Array, length: jax.Array) -> PlanBuffer:
    """A finished plan (the level's) as a buffer."""
    return PlanBuffer(points=points, length=jnp.asarray(length, jnp.int32), head=jnp.zeros(2, jnp.int32),
                      tracing=jnp.asarray(False))


def start_replan(buffer: PlanBuffer, xy: jax.Array, resolution: float) -> PlanBuffer:
    """An empty plan whose trace starts at the cell holding `xy`; `extend_plan` fills it."""
    return buffer._replace(length=jnp.int32(0), head=cell_of(xy, resolution), tracing=jnp.asarray(True))


def extend_plan(buffer: PlanBuffer, field_at, shape: tuple[int, int], resolution: float, cells: int) -> PlanBuffer:
    """Append up to `cells` cells traced down the cost-to-go field (read through `field_at`, see
    `descend`) to a buffer that is `tracing` (a no-op otherwise).

    A fixed, small number of cells per step means no step pays a full trace (`cells` is static; the
    environment uses `plan.replan_cells_per_step`). Tracing stops at the goal, when no neighbour is
    reachable, or when the buffer is full (the plan is then cut there, like `trace`).
    """
    max_points = buffer.points.shape[0]

    def step(carry, _):
        head, tracing, count = carry
        write = tracing & (buffer.length + count < max_points)
        nxt = descend(field_at, shape, head, resolution)
        at_goal = field_at(head[0], head[1]) <= 0.0
        done = at_goal | jnp.all(nxt == head) | (buffer.length + count + 1 >= max_points)
        return (jnp.where(write, nxt, head), tracing & ~done, count + write), (head, write)

    (head, tracing, count), (new_cells, written) = jax.lax.scan(
        step, (buffer.head, buffer.tracing, jnp.zeros_like(buffer.length)), None, length=cells)
    slots = jnp.where(written, buffer.length + jnp.arange(cells), max_points)  # out of range: dropped
    points = buffer.points.at[slots].set(centre_of(new_cells, resolution), mode="drop")
    return PlanBuffer(points=points, length=buffer.length + count, head=head, tracing=tracing)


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


def way_left(buffer: PlanBuffer, start: jax.Array, field_at, resolution: float, map_size: int,
             goal_xy: jax.Array) -> jax.Array:
    """f32 metres from plan point `start` to the goal: along the plan to its last point, then from there
    on the cost-to-go field (read through `field_at`, see `descend`): 0 past a plan that ends at the goal,
    the geodesic past a re-plan still being traced or one cut at the buffer's end (before 2026-12-21 a
    cut plan counted alone). Where the field
    has no way from the last point (a robot cut off from the goal on the known map: a one-point plan),
    the straight line from it to the goal stands in, a lower bound, instead of 0, which reads "at the goal".
    """
    last_xy = buffer.points[jnp.maximum(buffer.length, 1) - 1]
    last = jnp.clip(cell_of(last_xy, resolution), 0, map_size - 1)
    beyond = field_at(last[0], last[1])
    beyond = jnp.where(jnp.isfinite(beyond), jnp.maximum(beyond, 0.0), jnp.hypot(*(goal_xy - last_xy)))
    return remaining_length(buffer.points, buffer.length, start) + beyond
