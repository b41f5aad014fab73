"""Level generation: distance transform, the three map kinds, connectivity and spawn clearance."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from holonav_jax import draws, level_pool, maps
from holonav_jax import env as env_lib
from holonav_jax.config import MIXED, OUTDOOR, EnvConfig
from tests import oracles

# `maps.distance_transform` jitted (run eagerly, each of its operations compiles on its own), the resolution and
# the block size static
distance_transform = jax.jit(maps.distance_transform, static_argnums=(1, 2))


def test_distance_transform_matches_brute_force():
    rng = np.random.default_rng(0)
    for density in (0.01, 0.05, 0.2):
        grid = rng.random((30, 30)) < density
        grid[0, 0] = True
        got = np.asarray(distance_transform(jnp.asarray(grid), 0.1))
        np.testing.assert_allclose(got, oracles.distance_transform(grid, 0.1), atol=1e-6)
    assert np.all(np.isinf(np.asarray(distance_transform(jnp.zeros((5, 5), bool), 0.1))))


def test_distance_transform_in_blocks_is_the_one_shot_transform():
    """A budget of 3 column-pass rows (4 row-pass rows) a block, with remainders, on a non-square grid:
    the same values bit for bit as one block, and the brute force's."""
    grid = np.random.default_rng(1).random((23, 17)) < 0.05
    grid[5, 3] = True
    budget = 3 * 23 * 17
    assert maps._rows_per_block(23, 23 * 17, budget) == 3 and maps._rows_per_block(23, 17 * 17, budget) == 4
    blocked = np.asarray(distance_transform(jnp.asarray(grid), 0.1, budget))
    whole = np.asarray(distance_transform(jnp.asarray(grid), 0.1))
    np.testing.assert_array_equal(blocked, whole)
    np.testing.assert_allclose(blocked, oracles.distance_transform(grid, 0.1), atol=1e-6)
    empty = distance_transform(jnp.zeros((9, 4), bool), 0.1, 10)
    assert np.all(np.isinf(np.asarray(empty)))


@pytest.fixture(scope="module")
def pools():
    """An 8-level pool of every stage, from one compiled builder."""
    cfg = EnvConfig(pool_size=8).validate()
    build = env_lib.pool_builder(cfg)
    numbers = env_lib.level_numbers(env_lib.NavEnv(cfg).params_without_pool())
    return cfg, {s: jax.device_get(build(jax.random.PRNGKey(s), numbers, jnp.int32(s)).levels) for s in range(1, 8)}


def test_every_level_is_valid_and_connected(pools):
    cfg, by_stage = pools
    res, radius = cfg.map.resolution, cfg.robot.radius
    for stage, levels in by_stage.items():
        assert levels.valid.all(), f"stage {stage}"
        assert (levels.stage == stage).all()
        for i in range(len(levels.valid)):
            occupied = levels.occupied[i]
            # Independent check: Dijkstra over cells whose centre keeps the robot clear of every obstacle.
            traversable = oracles_traversable(occupied, res, radius)
            goal_rc = (int(levels.goal[i, 1] / res), int(levels.goal[i, 0] / res))
            start_rc = (int(levels.start[i, 1] / res), int(levels.start[i, 0] / res))
            geo = oracles.dijkstra(traversable, goal_rc, res)
            assert np.isfinite(geo[start_rc]), f"stage {stage} level {i}: start cannot reach the goal"
            np.testing.assert_allclose(levels.goal_geodesic[i][start_rc], geo[start_rc], rtol=1e-5)
            # The global plan (on the inflated known map) runs from the start cell to the goal.
            n = levels.plan_length[i]
            assert 0 < n < cfg.plan.max_points
            np.testing.assert_allclose(levels.plan[i, 0], (np.array(start_rc[::-1]) + 0.5) * res, atol=1e-5)
            np.testing.assert_allclose(levels.plan[i, n - 1], levels.goal[i], atol=1e-5)
            straight = math.dist(levels.start[i, :2], levels.goal[i])
            row = cfg.stages
            assert row.goal_distance_min[stage - 1] - 0.1 <= straight <= row.goal_distance_max[stage - 1] + 0.1


def test_the_global_planner_knows_only_the_known_obstacles(pools):
    """Stages 3 and 7 (known and unknown static obstacles): each level's cost-to-go field is the numpy
    Dijkstra field of the inflated *known* map, its plan keeps clear of every known obstacle, and some
    plans run through the inflation of obstacles only the laser sees (what the holistic training is about:
    the local planner must find its way round what the global planner did not know)."""
    cfg, by_stage = pools
    res, radius = cfg.map.resolution, cfg.robot.radius
    through_unknown = 0
    for stage in (3, 7):
        levels = by_stage[stage]
        assert (levels.occupied & ~levels.known).any(axis=(1, 2)).all(), f"stage {stage}: no unknown obstacle"
        for i in range(len(levels.valid)):
            known_free = oracles_traversable(levels.known[i], res, radius)
            goal_rc = (int(levels.goal[i, 1] / res), int(levels.goal[i, 0] / res))
            field = oracles.dijkstra(known_free, goal_rc, res)
            np.testing.assert_array_equal(np.isfinite(levels.plan_field[i]), np.isfinite(field))
            finite = np.isfinite(field)
            np.testing.assert_allclose(levels.plan_field[i][finite], field[finite], rtol=1e-5, atol=1e-5)
            cells = np.floor(levels.plan[i, :levels.plan_length[i]] / res).astype(int)[:, ::-1]  # (row, col)
            assert known_free[cells[:, 0], cells[:, 1]].all(), f"stage {stage} level {i}"
            occupied_free = oracles_traversable(levels.occupied[i], res, radius)
            through_unknown += not occupied_free[cells[:, 0], cells[:, 1]].all()
    assert through_unknown > 0


def oracles_traversable(occupied, res, radius):
    # The distance transform itself is checked against brute force above (brute force on 200x200 is slow).
    dist = np.asarray(maps.distance_transform(jnp.asarray(occupied), res))
    return dist > radius


def test_nothing_spawns_inside_or_touching_an_obstacle(pools):
    cfg, by_stage = pools
    res = cfg.map.resolution
    for stage, levels in by_stage.items():
        for i in range(len(levels.valid)):
            occ = levels.occupied[i]
            sx, sy = levels.start[i, :2]
            gx, gy = levels.goal[i]
            # Start and goal cells have spawn_margin of clearance beyond the radius at their centres; the
            # start is offset from its centre by at most start_jitter cells per axis.
            start_offset = cfg.map.start_jitter * res * math.sqrt(2.0)
            clearance = cfg.robot.radius + cfg.map.spawn_margin
            assert oracles.point_clearance(occ, res, sx, sy) > clearance - start_offset - 1e-6
            assert oracles.point_clearance(occ, res, gx, gy) > clearance - 1e-6
            for px, py in levels.spawn_points[i][::8]:
                assert oracles.point_clearance(occ, res, px, py) > cfg.crowd.radius_max
                assert math.hypot(px - sx, py - sy) >= cfg.crowd.robot_clearance


def test_layers_and_map_kinds(pools):
    cfg, by_stage = pools
    for stage, levels in by_stage.items():
        side = cfg.stages.size[stage - 1]
        assert np.all(levels.occupied | ~levels.known), "known must be a subset of occupied"
        # Outside the stage's area and on its border everything is occupied; inside there is free space.
        assert levels.occupied[:, side - 1:, :].all() and levels.occupied[:, :, side - 1:].all()
        assert levels.occupied[:, 0, :].all() and levels.occupied[:, :, 0].all()
        inner = levels.occupied[:, 1:side - 1, 1:side - 1]
        assert inner.mean() < 0.35
        kind = cfg.stages.map_kind[stage - 1]
        n_unknown = cfg.stages.unknown_static[stage - 1]
        differs = (levels.occupied != levels.known).any(axis=(1, 2))
        assert differs.all() if n_unknown else not differs.any()
        if kind == OUTDOOR and cfg.stages.known_static[stage - 1] == 0:
            assert not inner.any(), "stage 1 is empty"
    # Indoor maps have long straight walls (rows or columns mostly occupied); outdoor maps do not.
    def longest_wall(levels, side):
        inner = levels.known[:, 1:side - 1, 1:side - 1]
        return max(inner.mean(axis=1).max(), inner.mean(axis=2).max())
    assert longest_wall(by_stage[4], 200) > 0.6 and longest_wall(by_stage[6], 200) > 0.6
    assert longest_wall(by_stage[3], 200) < 0.3
    # Mixed (stage 2): walls on the left half only.
    mixed = by_stage[2].known[:, 1:149, 1:149]
    assert cfg.stages.map_kind[1] == MIXED
    assert mixed[:, :, :60].mean() > mixed[:, :, 90:].mean()


def test_the_start_clearance_is_the_double_sum_that_levels_were_drawn_with():
    """radius + spawn_margin summed in double, then float32 (0.45), as when both were compiled in; their
    float32 sum is one ulp more (0.45000002), the distance of a cell centre 4.5 cells from an obstacle,
    which would then no longer be a free start or goal, so levels drawn before would change."""
    numbers = maps.MapNumbers.from_config(EnvConfig().map, 0.3)
    assert np.float32(numbers.start_clearance) == np.float32(0.45) != np.float32(0.3) + np.float32(0.15)
    wall = np.zeros((12, 12), bool)
    wall[:, 0] = True
    distance = np.asarray(maps.distance_transform(jnp.asarray(wall), 0.1))
    assert distance[5, 5] == np.float32(0.3) + np.float32(0.15) and distance[5, 5] > numbers.start_clearance


def test_the_obstacle_sampler_places_as_many_obstacles_as_asked_no_larger_than_the_range():
    """`count` of the `max_static` slots hold an obstacle, the rest nothing; each is a circle of radius, or
    a box of half-sides, at most obstacle_radius_max (0.6 m): no more cells than a 1.2 m square's. (An
    obstacle may lie partly beyond the map's edge, so no lower bound but one cell.)"""
    cfg = EnvConfig().map
    numbers = maps.MapNumbers.from_config(cfg, EnvConfig().robot.radius)
    most = (2 * cfg.obstacle_radius_max / cfg.resolution + 1) ** 2
    for count, seed in ((0, 0), (5, 1), (cfg.max_static, 2)):
        slots = np.asarray(maps._static_obstacles(jax.random.PRNGKey(seed), cfg, numbers, jnp.float32(20.0),
                                                  jnp.int32(count)))
        cells = slots.reshape(cfg.max_static, -1).sum(axis=1)
        assert (cells[count:] == 0).all() and (cells[:count] > 0).all(), (count, cells)
        assert (cells[:count] <= most).all(), (count, cells[:count])


def test_grids_hold_the_stage_rows_obstacle_counts():
    """The wiring between the stage table and the obstacle sampler (whose counts the test above checks):
    an outdoor level's known layer is its border and the sampler's `known_static` obstacles, its occupied
    layer adds the sampler's `unknown_static` ones, from the same keys."""
    cfg = EnvConfig()
    table, numbers = env_lib.stage_table(cfg), maps.MapNumbers.from_config(cfg.map, cfg.robot.radius)
    for stage in (3, 7):
        row = level_pool.stage_row(table, jnp.int32(stage))
        assert int(row.map_kind) == OUTDOOR and int(row.known_static) > 3 and int(row.unknown_static) > 3
        key = jax.random.PRNGKey(stage)
        grids = jax.jit(maps.generate_grids, static_argnums=1)(key, cfg.map, numbers, row)

        @jax.jit  # the oracle's sampler calls in one program (run eagerly, every operation compiles on its own)
        def known_and_unknown(key, numbers, row):
            _, k_known, k_unknown = jax.random.split(key, 3)
            side = row.size.astype(jnp.float32) * cfg.map.resolution
            known = maps._area_mask(cfg.map, row.size) | maps._static_obstacles(k_known, cfg.map, numbers, side,
                                                                                 row.known_static).any(0)
            return known, maps._static_obstacles(k_unknown, cfg.map, numbers, side, row.unknown_static).any(0)

        known, unknown = known_and_unknown(key, numbers, row)
        np.testing.assert_array_equal(np.asarray(grids.known), np.asarray(known))
        np.testing.assert_array_equal(np.asarray(grids.occupied), np.asarray(known | unknown))


def test_batched_uniforms_are_the_separate_draws():
    """`draws.uniforms` relies on partitionable threefry (element i depends on the key and i only)."""
    keys = list(jax.random.split(jax.random.PRNGKey(3), 4))
    shapes = [(5,), (5, 2), (), (3, 7)]
    low, high = [0.0, 0.2, -math.pi, -0.3], [1.0, 0.7, math.pi, 0.3]
    got = jax.jit(lambda k, lo: draws.uniforms(k, shapes, lo, high))(keys, jnp.asarray(low))  # traced ranges too
    for g, k, shape, lo, hi in zip(got, keys, shapes, low, high):
        want = jax.random.uniform(k, shape, minval=lo, maxval=hi)
        assert g.shape == shape
        np.testing.assert_array_equal(np.asarray(g), np.asarray(want))


def test_cell_sampler_is_categorical_over_the_mask():
    mask = np.zeros((6, 5), bool)
    mask[1, 2] = mask[4, 0] = mask[5, 4] = True
    logits = jnp.where(jnp.asarray(mask.reshape(-1)), 0.0, -jnp.inf)
    for seed in range(5):
        key = jax.random.PRNGKey(seed)
        noise = jax.random.gumbel(key, (7, mask.size))
        rows, cols = level_pool._sample_cell(noise, jnp.asarray(mask))
        want = jax.random.categorical(key, logits, shape=(7,))
        np.testing.assert_array_equal(np.asarray(rows) * 5 + np.asarray(cols), np.asarray(want))
        assert mask[np.asarray(rows), np.asarray(cols)].all()
    rows, cols = level_pool._sample_cell(jax.random.gumbel(key, (mask.size,)), jnp.zeros((6, 5), bool))
    assert 0 <= int(rows) < 6 and 0 <= int(cols) < 5  # an empty mask: any cell
