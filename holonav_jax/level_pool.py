"""Levels and the level pool.

A `Level` is everything fixed for one episode that is expensive to compute: both grid layers, the
distance transform, the laser's acceleration table, the geodesic distance to the goal, start and goal,
the static part of the scan at the start pose, free points for the crowd, and the global plan. Levels are generated in
bulk into a `LevelPool` (DESIGN.md, performance principle 1); a reset only picks one, so resets never
generate a map, a distance transform or a wavefront.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from holonav_jax import draws, lidar, maps, planner
from holonav_jax.config import EnvConfig
from holonav_jax.maps import MapNumbers


class Level(NamedTuple):
    """One level (fields without a leading axis); a `LevelPool` holds them stacked."""

    known: jax.Array  # bool[H, W]: what the global planner is given (walls + known obstacles)
    occupied: jax.Array  # bool[H, W]: known + unknown static obstacles, what the laser sees
    distance: jax.Array  # f32[H, W]: metres from each cell centre to the nearest occupied cell
    ray_table: jax.Array  # uint16[H, W, 4]: the laser's acceleration table of `occupied`
    goal_geodesic: jax.Array  # f32[H, W]: metres to the goal for the robot's centre, inf = unreachable
    start: jax.Array  # f32[3]: start pose (x, y, theta)
    goal: jax.Array  # f32[2]: goal position (x, y)
    start_scan: jax.Array  # f32[num_beams]: scan of the static obstacles from `start`
    spawn_points: jax.Array  # f32[P, 2]: free points >= crowd.robot_clearance from start (crowd spawns, targets)
    plan: jax.Array  # f32[max_points, 2]: global plan on the inflated known map, start to goal, padded
    plan_length: jax.Array  # int32: valid points of `plan`
    plan_field: jax.Array  # f32[H, W]: the planner's cost-to-go on the inflated known map (re-planning)
    stage: jax.Array  # int32: curriculum stage 1..7 the level was made for
    # bool: start and goal joined, by a plan of at most plan.max_points points, within the generation attempts
    valid: jax.Array


class LevelNumbers(NamedTuple):
    """What level generation reads of `EnvParams` (traced, so that a changed number reuses the compiled
    generator): the stage table, the map settings, the robot's radius and the crowd's clearance from the
    start (`env.level_numbers` takes them out of the params)."""

    stages: maps.StageRow  # every field [7]
    map: MapNumbers
    robot_radius: jax.Array  # f32 m
    crowd_clearance: jax.Array  # f32 m: crowd spawn points at least this far from the start


class LevelPool(NamedTuple):
    levels: Level  # every field with a leading axis of size `pool_size`
    cursor: jax.Array  # int32: next slot `replace_levels` overwrites in a refresh


def stage_row(stages: maps.StageRow, stage: jax.Array) -> maps.StageRow:
    """The row of the stage table for `stage` (1-based, may be traced)."""
    return jax.tree_util.tree_map(lambda column: column[stage - 1], stages)


def _sample_cell(noise: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(row, col) of cells drawn uniformly from `mask` (any cell if the mask is empty), one per row of
    `noise` (f32[..., H * W] standard Gumbel noise): `jax.random.categorical`'s Gumbel-max draw, with the
    noise drawn by the caller (so that draws of several masks can share one threefry evaluation)."""
    logits = jnp.where(mask.reshape(-1), 0.0, -jnp.inf)
    logits = jnp.where(jnp.any(mask), logits, 0.0)
    flat = jnp.argmax(noise + logits, axis=-1)
    return flat // mask.shape[1], flat % mask.shape[1]


def _cell_centre(r, c, resolution):
    return jnp.stack([(c + 0.5) * resolution, (r + 0.5) * resolution], axis=-1).astype(jnp.float32)


def _attempt(key: jax.Array, cfg: EnvConfig, numbers: LevelNumbers, row: maps.StageRow,
             grids: maps.Grids | None) -> Level:
    """One try at a level, on `grids` or (None) on freshly generated ones; `valid` says whether a start
    at the wanted distance reaches the goal."""
    res, map_numbers = cfg.map.resolution, numbers.map
    k_grid, k_goal, k_start, k_jitter, k_heading, k_spawn = jax.random.split(key, 6)
    if grids is None:
        grids = maps.generate_grids(k_grid, cfg.map, map_numbers, row)
    distance = maps.distance_transform(grids.occupied, res)
    radius = numbers.robot_radius
    spawn_ok = distance > map_numbers.start_clearance
    cells = grids.occupied.size
    goal_noise, start_noise = jax.vmap(lambda k: jax.random.gumbel(k, (cells,)))(jnp.stack([k_goal, k_start]))
    goal_r, goal_c = _sample_cell(goal_noise, spawn_ok)
    geodesic = planner.cost_to_go(distance > radius, jnp.stack([goal_r, goal_c]), res)
    goal = _cell_centre(goal_r, goal_c, res)
    x, y = maps.cell_centres(cfg.map.size, res)
    straight = jnp.hypot(x - goal[0], y - goal[1])
    start_ok = (spawn_ok & jnp.isfinite(geodesic) & (straight >= row.goal_distance_min)
                & (straight <= row.goal_distance_max))
    start_r, start_c = _sample_cell(start_noise, start_ok)
    # Sub-cell jitter keeps poses off the grid lines; spawn_margin covers it (|jitter| < res / sqrt 2).
    jitter, heading = draws.uniforms([k_jitter, k_heading], [(2,), ()], [-map_numbers.start_jitter, -math.pi],
                                     [map_numbers.start_jitter, math.pi])
    jitter = jitter * res
    start = jnp.concatenate([_cell_centre(start_r, start_c, res) + jitter, heading[None]])
    # Crowd spawn points: free for the largest member and away from this level's (fixed) start.
    far_from_start = jnp.hypot(x - start[0], y - start[1]) >= numbers.crowd_clearance
    spawn_r, spawn_c = _sample_cell(jax.random.gumbel(k_spawn, (cfg.map.num_spawn_points, cells)),
                                    (distance > map_numbers.spawn_clearance) & far_from_start)
    table = lidar.ray_tables(grids.occupied, cfg.run_cap)
    start_scan, _ = lidar.cast(lidar.table_lookup(table), grids.occupied.shape, res, start,
                               cfg.laser.num_beams, cfg.laser.max_range, cfg.laser.max_march_iters)
    field = planner.plan_field(grids.known, res, goal, radius)
    cells, plan_length = planner.trace(field, planner.cell_of(start[:2], res), res, cfg.plan.max_points)
    plan = planner.centre_of(cells, res)
    # A route longer than plan.max_points is cut there (`trace`): such a level is drawn again.
    ends_at_goal = field[cells[-1, 0], cells[-1, 1]] <= 0.0
    return Level(known=grids.known, occupied=grids.occupied, distance=distance, ray_table=table,
                 goal_geodesic=geodesic, start=start, goal=goal, start_scan=start_scan,
                 spawn_points=_cell_centre(spawn_r, spawn_c, res), plan=plan, plan_length=plan_length,
                 plan_field=field, stage=jnp.int32(0), valid=jnp.any(start_ok) & (plan_length > 0) & ends_at_goal)


def generate_level(key: jax.Array, cfg: EnvConfig, numbers: LevelNumbers, stage: jax.Array,
                   grids: maps.Grids | None = None) -> Level:
    """A random level of `stage` (jittable). Redrawn up to `map.max_generation_attempts` times until
    its start reaches its goal; `valid` is False only if every attempt failed (callers check it). With
    `grids` (a fixed map), only the start, goal and crowd spawns are drawn, the stage giving the goal
    distances (its map kind and obstacle counts are unused)."""
    row = stage_row(numbers.stages, stage)

    def cond(carry):
        attempt, level = carry
        return (attempt == 0) | ((~level.valid) & (attempt < numbers.map.max_generation_attempts))

    def body(carry):
        attempt, _ = carry
        return attempt + 1, _attempt(jax.random.fold_in(key, attempt), cfg, numbers, row, grids)

    # One traced attempt, inside the loop (a first attempt outside it would be compiled a second time);
    # the loop starts from a placeholder level that the first iteration always replaces.
    placeholder = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype),
                                         jax.eval_shape(lambda k: _attempt(k, cfg, numbers, row, grids), key))
    _, level = jax.lax.while_loop(cond, body, (jnp.int32(0), placeholder))
    return level._replace(stage=jnp.asarray(stage, jnp.int32))


# Levels generated side by side inside `lax.map` (bounds the memory of the O(n^3) distance transform).
GENERATION_BATCH = 8


def generate_levels(key: jax.Array, cfg: EnvConfig, numbers: LevelNumbers, stage: jax.Array, count: int,
                    grids: maps.Grids | None = None) -> Level:
    """`count` levels of `stage` (on `grids`, if given), stacked (jittable)."""
    keys = jax.random.split(key, count)
    return jax.lax.map(lambda k: generate_level(k, cfg, numbers, stage, grids), keys,
                       batch_size=min(count, GENERATION_BATCH))


def build_pool(key: jax.Array, cfg: EnvConfig, numbers: LevelNumbers, stage: jax.Array,
               grids: maps.Grids | None = None) -> LevelPool:
    """A full pool of `cfg.pool_size` fresh levels of `stage` (jittable: a stage switch calls it); with
    `grids`, every level on that one map (`maps.Grids` of `map.size` cells a side), each with its own
    start, goal and crowd spawns."""
    return LevelPool(levels=generate_levels(key, cfg, numbers, stage, cfg.pool_size, grids), cursor=jnp.int32(0))


def replace_levels(pool: LevelPool, keys: jax.Array, count: jax.Array, first_slot: jax.Array, cfg: EnvConfig,
                   numbers: LevelNumbers, stage: jax.Array, batch: int) -> LevelPool:
    """`pool` with its next `count` levels replaced by fresh ones of `stage` (jittable).

    Level i is drawn from `keys[i]` into slot `(first_slot + i) % pool_size`, for i < `count` (traced,
    at most `len(keys)`); the cursor moves to the slot after the last one written. The levels are made
    `batch` (static) at a time in one loop with a traced trip count, so one compiled copy of level
    generation serves both a refresh of a few levels and a rebuild of the whole pool. A level depends
    only on its key: the same keys give the same levels as `generate_levels`.
    """
    size, last_key = cfg.pool_size, keys.shape[0] - 1

    def cond(carry):
        done, _ = carry
        return done < count

    def body(carry):
        done, levels = carry
        index = done + jnp.arange(batch)
        fresh = jax.vmap(lambda k: generate_level(k, cfg, numbers, stage))(keys[jnp.minimum(index, last_key)])
        slots = jnp.where(index < count, (first_slot + index) % size, size)  # past `count`: dropped
        levels = jax.tree_util.tree_map(lambda old, new: old.at[slots].set(new, mode="drop"), levels, fresh)
        return done + batch, levels

    _, levels = jax.lax.while_loop(cond, body, (jnp.int32(0), pool.levels))
    return LevelPool(levels=levels, cursor=(first_slot + count) % size)
