"""Re-planning: a plan re-traced a few cells per step equals the full trace; a forced detour re-plans."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from holonav_jax import observations, planner
from tests import jitted, oracles
from tests.conftest import random_grid

RES = 0.1


def _incremental(field, start_rc, cells_per_call, max_points):
    """Trace with `extend_plan` until it stops; returns (points, length, calls)."""
    field = jnp.asarray(field, jnp.float32)
    buffer = planner.full_plan(jnp.zeros((max_points, 2), jnp.float32), 0)
    start_xy = (np.asarray(start_rc[::-1], np.float32) + 0.5) * RES
    buffer = planner.start_replan(buffer, jnp.asarray(start_xy), RES)
    extend = jax.jit(lambda b: planner.extend_plan(b, planner.field_lookup(field), field.shape, RES, cells_per_call))
    calls = 0
    while bool(buffer.tracing):
        buffer = extend(buffer)
        calls += 1
        assert calls <= max_points
    return np.asarray(buffer.points), int(buffer.length), calls


@pytest.mark.parametrize("cells_per_call", [1, 7, 24])
def test_incremental_trace_equals_the_full_trace(cells_per_call):
    rng = np.random.default_rng(cells_per_call)
    checked = 0
    for _ in range(4):
        free = ~random_grid(rng, 40, 0.12, blobs=4)
        cells = np.argwhere(free)
        goal, start = cells[rng.integers(len(cells))], cells[rng.integers(len(cells))]
        field = oracles.dijkstra(free, tuple(goal), RES).astype(np.float32)
        if not np.isfinite(field[tuple(start)]):
            continue
        want_cells, want_length = planner.trace(jnp.asarray(field), jnp.asarray(start), RES, 300)
        points, length, calls = _incremental(field, start, cells_per_call, 300)
        assert length == int(want_length)
        assert calls == math.ceil(length / cells_per_call)
        np.testing.assert_allclose(points[:length], (np.asarray(want_cells)[:length, ::-1] + 0.5) * RES, atol=1e-6)
        checked += 1
    assert checked >= 3


def test_trace_from_an_unreachable_cell_steps_onto_the_field_or_stops():
    field = np.full((5, 5), np.inf, np.float32)
    field[2, 3], field[2, 4] = 0.1, 0.0  # goal (2, 4); (2, 2) itself is inf (inside the inflation margin)
    points, length, _ = _incremental(field, np.array([2, 2]), 4, 16)
    np.testing.assert_allclose(points[:length], [[0.25, 0.25], [0.35, 0.25], [0.45, 0.25]], atol=1e-6)
    points, length, _ = _incremental(field, np.array([0, 0]), 4, 16)  # nothing reachable around: one point
    assert length == 1


def test_buffer_full_cuts_the_plan_like_the_full_trace():
    free = np.ones((3, 40), bool)
    field = oracles.dijkstra(free, (1, 39), RES).astype(np.float32)
    points, length, _ = _incremental(field, np.array([1, 0]), 5, 12)
    assert length == 12
    np.testing.assert_allclose(points[:, 0], (np.arange(12) + 0.5) * RES, atol=1e-6)


def test_the_way_left_is_the_plan_then_the_field_or_the_straight_line_where_the_field_has_none():
    """`planner.way_left` from plan point 2 on a 3 x 40 corridor (goal at column 39), by hand: a plan
    traced to the goal is its own length; one still being traced (10 of 40 points) or cut at a
    12-point buffer goes on along the field (to the geodesic, 0.1 m a cell); a robot in a pocket the
    field cannot leave (a one-point plan) is its straight line to the goal, not 0."""
    free = np.ones((3, 40), bool)
    field = oracles.dijkstra(free, (1, 39), RES).astype(np.float32)
    goal = jnp.asarray([39.5 * RES, 1.5 * RES])

    def left(points, length, tracing, field=field):
        buffer = planner.PlanBuffer(points=jnp.asarray(points, jnp.float32), length=jnp.int32(length),
                                    head=jnp.zeros(2, jnp.int32), tracing=jnp.asarray(tracing))
        return float(planner.way_left(buffer, jnp.int32(2), planner.field_lookup(jnp.asarray(field)), RES, 40, goal))

    row = np.stack([(np.arange(40) + 0.5) * RES, np.full(40, 1.5 * RES)], axis=1)  # the plan along the middle
    assert left(row, 40, False) == pytest.approx(3.7, abs=1e-5)  # points 2..39
    assert left(row, 10, True) == pytest.approx(3.7, abs=1e-5)  # 0.7 m traced + 3.0 m of field from column 9
    _, length, _ = _incremental(field, np.array([1, 0]), 5, 12)
    assert length == 12 and left(row, 12, False) == pytest.approx(3.7, abs=1e-5)  # cut: 0.9 + 2.8
    pocket = np.full_like(field, np.inf)
    pocket[:, 30:] = field[:, 30:]  # columns 0..29 cannot reach the goal
    one = np.repeat([[0.5 * RES, 0.5 * RES]], 40, axis=0)  # a one-point plan in the pocket (row 0, column 0)
    assert left(one, 1, False, pocket) == pytest.approx(float(np.hypot(3.9, 0.1)), abs=1e-5)
    assert left(one, 1, False) == pytest.approx(float(field[0, 0]), abs=1e-5)  # where the field has a way


def _detour_pose(params, lid, min_plan_distance, max_plan_distance=np.inf, search_window=None):
    """A free pose (clearance > 0.6 m, reachable) at least `min_plan_distance` (and at most
    `max_plan_distance`) from the level's plan: from its nearest point, or with `search_window`, from the
    nearest of its first `search_window` points (see `_plan_distance`)."""
    levels = params.pool.levels
    res = RES
    dist = np.asarray(levels.distance[lid])
    field = np.asarray(levels.plan_field[lid])
    plan = np.asarray(levels.plan[lid])[: int(levels.plan_length[lid])][:search_window]
    rows, cols = np.nonzero((dist > 0.6) & np.isfinite(field) & (field > 3.0))
    centres = np.stack([(cols + 0.5) * res, (rows + 0.5) * res], 1)
    # With a window, from the pose itself (0.036 m off its cell's centre), as `_plan_distance` measures.
    offset = np.zeros(2) if search_window is None else np.array([0.02, -0.03])
    away = np.min(np.linalg.norm(centres[:, None] + offset - plan[None], axis=2), axis=1)
    fits = (away >= min_plan_distance) & (away <= max_plan_distance)
    k = int(np.argmax(fits))
    assert fits[k], "no pose at that distance from the plan in this level"
    return np.array([centres[k, 0] + 0.02, centres[k, 1] - 0.03, 0.4], np.float32), (rows[k], cols[k])


def _plan_distance(params, lid, xy, search_window):
    """Metres from `xy` to the level's plan as the re-plan test of `NavEnv.step_env` measures them right
    after a reset (plan index 0): to the nearest of the plan's first `search_window` points (the search
    window starts `search_behind` points before the index, clipped to 0), not to its segments."""
    levels = params.pool.levels
    plan = np.asarray(levels.plan[lid], np.float64)[: int(levels.plan_length[lid])][:search_window]
    return float(np.min(np.hypot(*(plan - np.asarray(xy, np.float64)).T)))


def test_forced_detour_replans_from_the_robot(env1):
    env, params = env1
    cfg = env.config
    step = jitted.step_env(env)
    _, state = jitted.reset(env)(jax.random.PRNGKey(11), params)
    lid = int(state.level_id)
    pose, cell = _detour_pose(params, lid, 1.5)
    # The robot was pushed off its plan near its end: the point the search then finds nearest on the
    # old plan is past `search_behind`, none of the new plan's.
    along = int(state.plan.length) - 1
    assert along > cfg.plan.search_behind
    state = state._replace(pose=jnp.asarray(pose), plan_index=jnp.int32(along))
    stop = jnp.zeros(2)

    obs, state, _, terminated, _, info = step(jax.random.PRNGKey(0), state, stop, params)
    assert bool(info["replanned"]) and not bool(terminated)
    assert int(state.plan_index) == 0  # the new plan starts at the robot
    assert float(info["reward_terms"]["approach_plan"]) == 0.0  # no reward for the plan jumping to the robot
    np.testing.assert_allclose(state.plan.points[0], (np.array(cell[::-1]) + 0.5) * RES, atol=1e-6)
    assert float(state.plan_distance) < RES
    assert int(state.plan.length) == cfg.plan.replan_cells_per_step and bool(state.plan.tracing)

    field = params.pool.levels.plan_field[lid]
    want_cells, want_length = planner.trace(field, jnp.asarray(cell), RES, cfg.plan.max_points)
    want = (np.asarray(want_cells)[:, ::-1] + 0.5) * RES
    idx = observations.layout(1, cfg.laser.num_beams, cfg.plan.num_waypoints)
    # The subgoal (2 m ahead) is right on the very first step: the first 24 cells hold it.
    subgoal = np.asarray(planner.subgoal(jnp.asarray(want), want_length, 0, 2.0, params.pool.levels.goal[lid]))
    rel = subgoal - pose[:2]
    np.testing.assert_allclose(obs[idx["subgoal"]], [np.hypot(*rel), _wrap(math.atan2(rel[1], rel[0]) - pose[2])],
                               atol=1e-4)

    steps = 1
    while bool(state.plan.tracing):
        obs, state, _, _, _, info = step(jax.random.PRNGKey(steps), state, stop, params)
        assert not bool(info["replanned"])  # the robot is on its new plan
        steps += 1
    assert int(state.plan.length) == int(want_length)
    assert steps == math.ceil(int(want_length) / cfg.plan.replan_cells_per_step)
    np.testing.assert_allclose(state.plan.points[: int(want_length)], want[: int(want_length)], atol=1e-6)
    # Done: the waypoints are every 5th point of the new plan.
    wp = np.asarray(planner.waypoints(jnp.asarray(want), want_length, 0, cfg.plan.num_waypoints, 5))
    rel = wp - pose[:2]
    want_obs = np.stack([np.hypot(rel[:, 0], rel[:, 1]), _wrap(np.arctan2(rel[:, 1], rel[:, 0]) - pose[2])], 1)
    np.testing.assert_allclose(np.asarray(obs[idx["waypoints"]]).reshape(-1, 2), want_obs, atol=1e-4)


def test_no_replan_within_the_distance(env1):
    env, params = env1
    _, state = jitted.reset(env)(jax.random.PRNGKey(12), params)
    _, state, *_, info = jitted.step_env(env)(jax.random.PRNGKey(0), state, jnp.array([0.3, 0.0]), params)
    assert not bool(info["replanned"]) and not bool(state.plan.tracing)
    np.testing.assert_array_equal(state.plan.points, params.pool.levels.plan[state.level_id])


def test_replans_beyond_the_replan_distance_only(env1):
    """Right after a reset, the robot pushed to 0.85-0.95 m from its plan keeps the plan and to 1.05-1.15 m
    re-plans from its cell (default `replan_distance` 1 m). The threshold is the params' number: 2 cm above
    the pose's distance keeps the plan, 2 cm below re-plans, and exactly the env's own (float32) distance
    keeps it (re-plan only *beyond* the distance); raised to 1.6 m, a 1.5 m detour keeps the plan.
    Distances from numpy over the plan points the env searches."""
    env, params = env1
    cfg = env.config
    assert cfg.plan.replan_distance == 1.0 and float(params.replan_distance) == 1.0
    step = jitted.step_env(env)
    _, state = jitted.reset(env)(jax.random.PRNGKey(11), params)
    lid = int(state.level_id)
    plan = np.asarray(state.plan.points)
    window = cfg.plan.search_window

    def replans(pose, cell, replan_distance=None):
        p = params if replan_distance is None else params._replace(replan_distance=jnp.float32(replan_distance))
        _, after, _, terminated, _, info = step(jax.random.PRNGKey(0), state._replace(pose=jnp.asarray(pose)),
                                                jnp.zeros(2), p)
        assert not bool(terminated)
        if bool(info["replanned"]):  # the new plan starts at the robot's cell
            np.testing.assert_allclose(after.plan.points[0], (np.array(cell[::-1]) + 0.5) * RES, atol=1e-6)
        else:  # the plan kept, the distance to it as the oracle measures it
            np.testing.assert_array_equal(after.plan.points, plan)
            assert float(after.plan_distance) == pytest.approx(_plan_distance(params, lid, pose[:2], window),
                                                               abs=1e-5)
        return bool(info["replanned"]), after

    for lo, hi, want in ((0.85, 0.95, False), (1.05, 1.15, True)):
        pose, cell = _detour_pose(params, lid, lo, hi, search_window=window)
        d = _plan_distance(params, lid, pose[:2], window)
        assert lo <= d <= hi
        assert replans(pose, cell)[0] == want, d
        assert not replans(pose, cell, d + 0.02)[0] and replans(pose, cell, d - 0.02)[0], d
        after = replans(pose, cell, d + 0.02)[1]
        assert not replans(pose, cell, np.float32(after.plan_distance))[0], d  # at the threshold exactly

    pose, cell = _detour_pose(params, lid, 1.5, 1.55, search_window=window)
    assert replans(pose, cell)[0] and not replans(pose, cell, 1.6)[0]


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
