"""What the classic planners see, and helpers they share.

`LocalView` is one environment's view at one step: the scan's hit points in the world frame (the local
obstacle layer), a lookup of the known map's distance field, the global plan window ahead of the robot
and the local goal on it. `obstacle_distance` gives the clearance of any set of points against both.

Every planner reads the robot's limits, radius and control period from `env.config.robot` when it is
made, not from the params the environment steps with: an evaluation builds its params from that config,
so the two agree; params with other robot numbers need planners made from a config that holds them.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from holonav_jax import lidar, maps, planner, robot
from holonav_jax.env import EnvParams, EnvState, NavEnv

PLAN_WINDOW = 64  # plan points ahead of the closest one that path costs look at (6.4 m at one per cell)


class Context(NamedTuple):
    """Per-scenario data a classic planner may use: the known maps' distance fields."""

    known_distance: jax.Array  # f32[P, H, W] m from each cell centre to the nearest *known* obstacle
    # (NO_KNOWN_OBSTACLE_M where a level has none)


# Known-map distance (m) of a level without known obstacles, where the transform reads inf: finite, so that
# gradients through the field (TEB's) stay finite; far beyond any sensor or planning distance.
NO_KNOWN_OBSTACLE_M = 1e3


@functools.partial(jax.jit, static_argnums=1)
def _known_distances(known: jax.Array, resolution: float) -> jax.Array:
    field = jax.lax.map(lambda k: maps.distance_transform(k, resolution), known)
    return jnp.minimum(field, NO_KNOWN_OBSTACLE_M)


def prepare(env: NavEnv, params: EnvParams) -> Context:
    """Once per scenario: the distance transform of every level's known grid (one compiled program per
    pool shape, shared by the planners)."""
    return Context(known_distance=_known_distances(params.pool.levels.known, env.config.map.resolution))


class LocalView(NamedTuple):
    hits: jax.Array  # f32[B, 2] scan end points in the world frame (far away where the beam hit nothing)
    plan: jax.Array  # f32[PLAN_WINDOW, 2] plan points from the closest one on (padded with the last)
    local_goal: jax.Array  # f32[2] plan point `lookahead` m ahead (the goal when closer; the last point
    # traced while a re-plan is still being traced)
    goal: jax.Array  # f32[2]


def local_view(env: NavEnv, params: EnvParams, state: EnvState, scan: jax.Array, lookahead: float) -> LocalView:
    """What a classic planner sees at `state`: the scan's end points in the world frame, the next
    PLAN_WINDOW plan points, the local goal `lookahead` m (plan arc length) ahead and the goal (all m)."""
    cfg = env.config
    pose = state.pose
    dx, dy = lidar.beam_directions(pose[2], cfg.laser.num_beams)
    hit = scan < cfg.laser.max_range - 1e-3
    r = jnp.where(hit, scan, 1e6)  # misses: no obstacle (pushed far away)
    hits = jnp.stack([pose[0] + r * dx, pose[1] + r * dy], axis=-1)
    p = state.plan
    last = jnp.maximum(p.length, 1) - 1
    idx = jnp.minimum(state.plan_index + jnp.arange(PLAN_WINDOW), last)
    goal = params.pool.levels.goal[state.level_id]
    sub = planner.subgoal(p.points, p.length, state.plan_index, lookahead, goal)
    # While a re-plan is still being traced (its first step traces plan.replan_cells_per_step cells, 2.3 m
    # along a row) less than `lookahead` may lie ahead: head for the last traced point, not the goal,
    # which can be far away behind walls.
    sub = jnp.where(p.tracing & jnp.all(sub == goal), p.points[last], sub)
    return LocalView(hits=hits, plan=p.points[idx], local_goal=sub, goal=goal)


def squared_distances(points: jax.Array, targets: jax.Array) -> jax.Array:
    """f32[P, M]: squared metres from each of `points` (P, 2) to each of `targets` (M, 2).

    x and y are taken apart on purpose: the same sum over a trailing axis of 2 of a [P, M, 2] difference
    gives the very same numbers but compiles on CPU to a loop ~25x slower (79 ms against 3 ms for DWA's
    6400 arc points against 360 scan hits, two environments; 6,888 with the zero samples added since),
    which made the classic planners' run time.
    """
    dx = points[:, 0, None] - targets[None, :, 0]
    dy = points[:, 1, None] - targets[None, :, 1]
    return dx * dx + dy * dy


def obstacle_distance(ctx: Context, env: NavEnv, level_id: jax.Array, view: LocalView, points: jax.Array) -> jax.Array:
    """f32[...]: metres from each point (..., 2) to the nearest scan hit or known obstacle.

    The known map's distance is read at the cell holding the point, exact from its centre, so up to half a
    cell diagonal (0.07 m) high elsewhere in the cell, as ROS costmaps read a cell's cost wherever in it a
    footprint point falls (a helper measured 13 of 20,000 random points read clear of the 0.3 m radius
    while in contact, the closest at 0.287 m); scan hits on the surfaces the robot sees bound it anyway.
    The environment's own collision check is exact."""
    cfg = env.config
    res, size = cfg.map.resolution, cfg.map.size
    flat = points.reshape(-1, 2)
    d_scan = jnp.sqrt(jnp.min(squared_distances(flat, view.hits), axis=1))
    r = jnp.floor(flat[:, 1] / res).astype(jnp.int32)
    c = jnp.floor(flat[:, 0] / res).astype(jnp.int32)
    inside = (r >= 0) & (r < size) & (c >= 0) & (c < size)
    field = ctx.known_distance.reshape(-1)
    d_known = jnp.where(inside, field[level_id * size * size + jnp.clip(r, 0, size - 1) * size
                                      + jnp.clip(c, 0, size - 1)], 0.0)
    return jnp.minimum(d_scan, d_known).reshape(points.shape[:-1])


def path_distance(view: LocalView, points: jax.Array) -> jax.Array:
    """f32[...]: metres from each point (..., 2) to the nearest plan point of the window."""
    flat = points.reshape(-1, 2)
    return jnp.sqrt(jnp.min(squared_distances(flat, view.plan), axis=1)).reshape(points.shape[:-1])


def arcs(pose: jax.Array, v: jax.Array, w: jax.Array, times: jax.Array) -> jax.Array:
    """f32[..., T, 2]: positions after driving constant (v, w) (shape [...]) for each of `times` (s)."""
    th0 = pose[2]
    t = times
    v, w = v[..., None], w[..., None]
    turning = jnp.abs(w * t) > robot.STRAIGHT_TURN_RAD  # the chord below: no float32 cancellation near straight
    w_safe = jnp.where(turning, w, 1.0)
    th = th0 + w * t
    x = jnp.where(turning, v / w_safe * (jnp.sin(th) - jnp.sin(th0)), v * t * jnp.cos(th0 + 0.5 * w * t))
    y = jnp.where(turning, -v / w_safe * (jnp.cos(th) - jnp.cos(th0)), v * t * jnp.sin(th0 + 0.5 * w * t))
    return jnp.stack([pose[0] + x, pose[1] + y], axis=-1)


