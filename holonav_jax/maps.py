"""Occupancy-grid levels: outdoor, indoor and mixed generators, and the grid distance transform.

Conventions (DESIGN.md): a grid is `bool[H, W]`, True = occupied, `grid[row, col]` with row = y and
col = x; the centre of cell (r, c) is `((c + 0.5) * res, (r + 0.5) * res)` (map origin at (0, 0)).
Every generator is jittable and vmappable: shapes depend only on the static `MapConfig`, while the
stage's numbers (map kind, side, obstacle counts) and the generator's own (`MapNumbers`: obstacle sizes,
walls, doors) arrive as traced scalars. A stage smaller than the
array uses the lower-left `side x side` cells; everything outside them is occupied.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from holonav_jax import draws
from holonav_jax.config import INDOOR, MIXED, MapConfig


class StageRow(NamedTuple):
    """The numbers of one curriculum stage, as traced scalars (a row of `EnvParams.stages`)."""

    map_kind: jax.Array  # int32: OUTDOOR / INDOOR / MIXED
    size: jax.Array  # int32: cells per side of the used area
    known_static: jax.Array  # int32: obstacles the global planner is told about
    unknown_static: jax.Array  # int32: obstacles only the laser sees
    dynamic: jax.Array  # int32: crowd members
    dynamic_speed_min: jax.Array  # f32 m/s
    dynamic_speed_max: jax.Array  # f32 m/s
    goal_distance_min: jax.Array  # f32 m, straight-line start-goal distance
    goal_distance_max: jax.Array  # f32 m
    cluster_spread: jax.Array  # f32 m: 0 = obstacles uniform over the map, > 0 = around map.num_clusters centres


class MapNumbers(NamedTuple):
    """The map settings that may change without recompiling (part of `EnvParams`): `MapConfig`'s
    numbers that are not array shapes, as traced scalars (f32 metres or fractions; the attempt count int32),
    `spawn_margin` as the clearance it sets."""

    obstacle_radius_min: jax.Array  # m, half side of a box / radius of a circle
    obstacle_radius_max: jax.Array  # m
    box_fraction: jax.Array  # share of obstacles that are boxes
    wall_thickness: jax.Array  # m
    door_width: jax.Array  # m
    wall_jitter: jax.Array  # fraction of the wall spacing
    room_min: jax.Array  # m
    mixed_room_fraction: jax.Array  # share of a mixed map's side given to rooms
    # m: the clearance of starts and goals, robot.radius + spawn_margin, summed in double on the host (as
    # when both were compiled in: their float32 sum is one ulp above, which moves starts on a 4.5-cell
    # clearance)
    start_clearance: jax.Array
    start_jitter: jax.Array  # cells
    spawn_clearance: jax.Array  # m, clearance of the crowd's spawn points
    max_generation_attempts: jax.Array  # int32 draws of a level before it counts as failed
    cluster_margin: jax.Array  # fraction of the map side kept free of cluster centres

    @classmethod
    def from_config(cls, cfg: MapConfig, robot_radius: float) -> "MapNumbers":
        values = {name: getattr(cfg, name) for name in cls._fields if name != "start_clearance"}
        values["start_clearance"] = robot_radius + cfg.spawn_margin
        return cls(**{name: jnp.asarray(value, jnp.int32 if name == "max_generation_attempts" else jnp.float32)
                      for name, value in values.items()})


class Grids(NamedTuple):
    """What a generator returns: the two layers of a level."""

    known: jax.Array  # bool[H, W]: walls + known static obstacles (the global planner's map)
    occupied: jax.Array  # bool[H, W]: known + unknown static obstacles (what the laser sees)


def cell_centres(size: int, resolution: float) -> tuple[jax.Array, jax.Array]:
    """x, y (metres) of every cell centre of a `size x size` grid, each f32[size, size]."""
    coords = (jnp.arange(size, dtype=jnp.float32) + 0.5) * resolution
    return coords[None, :] + jnp.zeros((size, 1)), coords[:, None] + jnp.zeros((1, size))


def _area_mask(cfg: MapConfig, side_cells: jax.Array) -> jax.Array:
    """True outside the stage's area and on its one-cell border wall."""
    idx = jnp.arange(cfg.size)
    inside = (idx >= 1) & (idx < side_cells - 1)
    return ~(inside[:, None] & inside[None, :])


def _static_obstacles(key: jax.Array, cfg: MapConfig, numbers: MapNumbers, side_m: jax.Array, count: jax.Array,
                      cluster_spread: jax.Array | float = 0.0) -> jax.Array:
    """bool[max_static, H, W]: slot i rasterised if i < count (circles and axis-aligned boxes).

    With `cluster_spread` > 0 (m), obstacle i sits around cluster centre i mod `cfg.num_clusters`
    (normal offsets of that standard deviation) instead of uniformly over the map."""
    k_kind, k_rad, k_pos = jax.random.split(key, 3)
    k_cluster, k_offset = jax.random.split(jax.random.fold_in(key, 1), 2)  # uniform maps keep their streams
    n = cfg.max_static
    kind, half, unit_position, unit_centre = draws.uniforms(
        [k_kind, k_rad, k_pos, k_cluster], [(n,), (n, 2), (n, 2), (cfg.num_clusters, 2)],
        [0.0, numbers.obstacle_radius_min, 0.0, numbers.cluster_margin],
        [1.0, numbers.obstacle_radius_max, 1.0, 1.0 - numbers.cluster_margin])
    is_box = kind < numbers.box_fraction
    uniform = unit_position * side_m
    centres = unit_centre * side_m
    clustered = centres[jnp.arange(n) % cfg.num_clusters] + cluster_spread * jax.random.normal(k_offset, (n, 2))
    centre = jnp.where(cluster_spread > 0, jnp.clip(clustered, 0.0, side_m), uniform)
    x, y = cell_centres(cfg.size, cfg.resolution)
    dx = jnp.abs(x[None] - centre[:, 0, None, None])
    dy = jnp.abs(y[None] - centre[:, 1, None, None])
    in_box = (dx <= half[:, 0, None, None]) & (dy <= half[:, 1, None, None])
    in_circle = dx**2 + dy**2 <= half[:, 0, None, None] ** 2
    shape = jnp.where(is_box[:, None, None], in_box, in_circle)
    return shape & (jnp.arange(n) < count)[:, None, None]


def _wall_positions(jitter: jax.Array, count: jax.Array, lo: jax.Array, hi: jax.Array) -> jax.Array:
    """f32[max_walls]: `count` wall coordinates evenly spread over (lo, hi), wall i moved by
    `jitter[i]` (f32[max_walls], a fraction of the spacing); inactive = +inf."""
    slots = jnp.arange(jitter.shape[0])
    spacing = (hi - lo) / (count + 1)
    pos = lo + (slots + 1) * spacing + jitter * spacing
    return jnp.where(slots < count, pos, jnp.inf)


def _walls(key: jax.Array, cfg: MapConfig, numbers: MapNumbers, side_m: jax.Array, extent_x: jax.Array,
           closing_wall: jax.Array) -> jax.Array:
    """bool[H, W]: a grid of rooms with one door in every wall segment (so every room is reachable).

    Horizontal walls span x in [0, extent_x]; vertical walls stand inside (0, extent_x). With
    `closing_wall`, one more vertical wall at x = extent_x separates the rooms from the open part (mixed
    maps). A door is cut into each wall between two crossing walls, so rooms are always joined.
    """
    k_nv, k_nh, k_pv, k_ph, k_dv, k_dh = jax.random.split(key, 6)
    mw = cfg.max_walls
    max_fit_x = jnp.floor(extent_x / numbers.room_min) - 1
    max_fit_y = jnp.floor(side_m / numbers.room_min) - 1
    counts = jax.vmap(lambda k: jax.random.randint(k, (), 1, mw + 1))(jnp.stack([k_nv, k_nh]))
    nv = jnp.minimum(counts[0], max_fit_x).astype(jnp.int32)
    nh = jnp.minimum(counts[1], max_fit_y).astype(jnp.int32)
    # Wall jitters (fractions of the spacing) and door positions (fractions of each wall segment: the
    # mw + 1 vertical walls have mw + 1 segments, the mw horizontal ones mw + 2).
    jitter_v, jitter_h, door_v, door_h = draws.uniforms(
        [k_pv, k_ph, k_dv, k_dh], [(mw,), (mw,), (mw + 1, mw + 1), (mw, mw + 2)],
        [-numbers.wall_jitter, -numbers.wall_jitter, 0.0, 0.0], [numbers.wall_jitter, numbers.wall_jitter, 1.0, 1.0])
    vx = _wall_positions(jitter_v, nv, 0.0, extent_x)
    vx = jnp.concatenate([vx, jnp.where(closing_wall, extent_x, jnp.inf)[None]])  # [mw + 1]
    hy = _wall_positions(jitter_h, nh, 0.0, side_m)  # [mw]
    x, y = cell_centres(cfg.size, cfg.resolution)
    half_t = 0.5 * numbers.wall_thickness
    half_d = 0.5 * numbers.door_width

    def segments(walls_across):
        # Segments of a wall are delimited by the crossing walls (sorted, inactive ones at +inf).
        bounds = jnp.sort(walls_across)
        return jnp.concatenate([jnp.zeros(1), bounds]), jnp.concatenate([bounds, jnp.full(1, jnp.inf)])

    # Vertical walls: segments along y, delimited by horizontal walls.
    lows, highs = segments(hy)
    highs = jnp.minimum(highs, side_m)
    lo_ok = lows + half_t + half_d
    hi_ok = jnp.maximum(highs - half_t - half_d, lo_ok)
    door_y = jnp.where(lows < side_m, lo_ok + door_v * (hi_ok - lo_ok), jnp.inf)  # [mw+1, segs]
    on_v = jnp.abs(x[None] - vx[:, None, None]) <= half_t  # [mw+1, H, W]
    in_door_v = jnp.any(jnp.abs(y[None, None] - door_y[:, :, None, None]) <= half_d, axis=1)
    walls = jnp.any(on_v & ~in_door_v, axis=0)

    # Horizontal walls: segments along x, delimited by vertical walls, only over [0, extent_x].
    lows, highs = segments(vx)
    highs = jnp.minimum(highs, extent_x)
    lo_ok = lows + half_t + half_d
    hi_ok = jnp.maximum(highs - half_t - half_d, lo_ok)
    door_x = jnp.where(lows < extent_x, lo_ok + door_h * (hi_ok - lo_ok), jnp.inf)  # [mw, segs]
    on_h = (jnp.abs(y[None] - hy[:, None, None]) <= half_t) & (x[None] <= extent_x + half_t)
    in_door_h = jnp.any(jnp.abs(x[None, None] - door_x[:, :, None, None]) <= half_d, axis=1)
    return walls | jnp.any(on_h & ~in_door_h, axis=0)


def generate_grids(key: jax.Array, cfg: MapConfig, numbers: MapNumbers, stage: StageRow) -> Grids:
    """The known and occupied layers of one random level of `stage` (jittable, vmappable), `cfg` giving
    the shapes and `numbers` the generator's settings.

    Outdoor: border wall plus circles and boxes. Indoor: rooms joined by doors plus obstacles. Mixed:
    rooms on the left half, open field on the right. Connectivity of start and goal is checked (and the
    level redrawn) by `level_pool.generate_level`, since unknown obstacles may block a door.
    """
    k_walls, k_known, k_unknown = jax.random.split(key, 3)
    side_m = stage.size.astype(jnp.float32) * cfg.resolution
    border = _area_mask(cfg, stage.size)
    kind = stage.map_kind
    extent_x = jnp.where(kind == MIXED, numbers.mixed_room_fraction * side_m, side_m)
    walls = _walls(k_walls, cfg, numbers, side_m, extent_x, closing_wall=kind == MIXED)
    walls = walls & ((kind == INDOOR) | (kind == MIXED))
    # Known and unknown obstacles side by side: one compiled copy of the obstacle sampler, the same draws.
    known_obs, unknown_obs = jax.vmap(
        lambda k, count: jnp.any(_static_obstacles(k, cfg, numbers, side_m, count, stage.cluster_spread), axis=0))(
        jnp.stack([k_known, k_unknown]), jnp.stack([stage.known_static, stage.unknown_static]))
    known = border | walls | known_obs
    return Grids(known=known, occupied=known | unknown_obs)


# The most elements (f32: 64 MB) a pass of the distance transform holds at once: a grid whose one-shot
# pass would hold more runs it in blocks of rows that fit. A level of the default 200-cell square fits in
# one block (200^3 = 8 M), so training's pool builder keeps its one-shot program; a 600-cell ROS map runs
# in blocks of 46 rows instead of holding 0.9 GB per pass. Blocking cannot change a value (a min is exact).
DISTANCE_BLOCK_ELEMENTS = 2**24


def _rows_per_block(rows: int, row_elements: int, block_elements: int) -> int:
    return max(1, min(rows, block_elements // max(row_elements, 1)))


def _min_over_rows(row_fn, xs, row_elements: int, block_elements: int) -> jax.Array:
    """`row_fn(xs)` (a reduction per leading row of the pytree `xs`, `row_elements` intermediate elements
    per row), in one shot if that fits `block_elements`, else `jax.lax.map` over blocks of rows."""
    rows = jax.tree_util.tree_leaves(xs)[0].shape[0]
    block = _rows_per_block(rows, row_elements, block_elements)
    if block >= rows:
        return row_fn(xs)

    def one_row(x):  # lax.map vmaps this over each block
        return row_fn(jax.tree_util.tree_map(lambda leaf: leaf[None], x))[0]

    return jax.lax.map(one_row, xs, batch_size=block)


def distance_transform(occupied: jax.Array, resolution: float,
                       block_elements: int = DISTANCE_BLOCK_ELEMENTS) -> jax.Array:
    """f32[H, W]: exact Euclidean distance (metres) from each cell centre to the nearest occupied cell
    (the cell as a square box, so an occupied cell reads 0 and its free neighbour res / 2). `inf` if the
    grid has no occupied cell.

    Separable: the squared box gap is `gap(dr)^2 + gap(dc)^2` with `gap(d) = max(|d| - 1/2, 0)` cells,
    so a column pass followed by a row pass is exact. O(H * W * (H + W)) work; meant for level creation.
    Each pass holds at most `block_elements` (static) intermediate elements, in blocks of output rows
    where the whole [H, H, W] / [H, W, W] intermediate would be larger.
    """
    h, w = occupied.shape
    big = jnp.float32(1e12)

    def gap2(rows, n):
        d = jnp.arange(n, dtype=jnp.float32)
        g = jnp.maximum(jnp.abs(rows.astype(jnp.float32)[:, None] - d[None, :]) - 0.5, 0.0)
        return g * g  # [len(rows), n]: gap^2 between index rows[i] and j

    # Column pass: g[r, c] = min over occupied rows r' of gap(r - r')^2.
    col = _min_over_rows(
        lambda r: jnp.min(jnp.where(occupied[None, :, :], gap2(r, h)[:, :, None], big), axis=1),
        jnp.arange(h), h * w, block_elements)  # [H, W]
    # Row pass: D[r, c] = min over c' of gap(c - c')^2 + g[r, c'].
    gap_cols = gap2(jnp.arange(w), w)
    d2 = _min_over_rows(lambda g: jnp.min(g[:, None, :] + gap_cols[None, :, :], axis=2),
                        col, w * w, block_elements)
    return jnp.where(d2 >= big, jnp.inf, jnp.sqrt(d2) * resolution)
