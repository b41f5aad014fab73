"""The six agents' observation layouts (paper Table I) and the plan features they carry."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import holonav_jax
from holonav_jax import observations, planner
from tests import jitted

# Paper Table I, inclusive index ranges for 360 beams and 50 waypoints.
TABLE = {
    1: {"scan": (0, 359), "goal": (360, 361), "subgoal": (362, 363), "waypoints": (364, 463)},
    2: {"scan": (0, 359), "goal": (360, 361)},
    3: {"scan": (0, 359), "goal": (360, 361), "subgoal": (362, 363), "plan_length": (364, 364)},
    4: {"scan": (0, 359), "goal": (360, 361), "subgoal": (362, 363)},
    5: {"scan": (0, 359), "goal": (360, 361), "plan_length": (362, 362)},
    6: {"scan": (0, 359), "goal": (360, 361), "waypoints": (362, 461)},
}
SIZES = {1: 464, 2: 362, 3: 365, 4: 364, 5: 363, 6: 462}


@pytest.mark.parametrize("agent", range(1, 7))
def test_layout_matches_table_one(agent):
    got = {name: (s.start, s.stop - 1) for name, s in observations.layout(agent, 360, 50).items()}
    assert got == TABLE[agent]
    assert observations.size(agent, 360, 50) == SIZES[agent]


def test_agent_one_sees_subgoal_and_waypoints_of_the_level_plan(env1):
    env, params = env1
    assert env.observation_space(params).shape == (464,)
    obs, state = jitted.reset(env)(jax.random.PRNGKey(3), params)
    _, state = jitted.reset(env)(jax.random.PRNGKey(3), params)
    obs, state, *_ = jitted.step(env)(jax.random.PRNGKey(4), state, jnp.array([0.6, 0.3]), params)
    lid = int(state.level_id)
    path = np.asarray(params.pool.levels.plan[lid])
    n = int(params.pool.levels.plan_length[lid])
    x, y, th = np.asarray(state.pose, np.float64)
    # Independent numpy computation of the features.
    i = int(np.argmin(np.hypot(path[:n, 0] - x, path[:n, 1] - y)))
    idx = np.minimum(i + 5 * np.arange(50), i + 5 * ((n - 1 - i) // 5))
    seg = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path[:n], axis=0).T))])
    ahead = np.nonzero(seg[i:] - seg[i] >= 2.0)[0]
    sub = path[i + ahead[0]] if ahead.size else np.asarray(params.pool.levels.goal[lid])

    def polar(p):
        return math.hypot(p[0] - x, p[1] - y), (math.atan2(p[1] - y, p[0] - x) - th + math.pi) % (2 * math.pi) - math.pi

    np.testing.assert_allclose(obs[360:362], polar(np.asarray(params.pool.levels.goal[lid])), atol=1e-4)
    np.testing.assert_allclose(obs[362:364], polar(sub), atol=1e-4)
    np.testing.assert_allclose(obs[364:464].reshape(50, 2), [polar(path[j]) for j in idx], atol=1e-4)


def test_goal_bearing_by_hand():
    """The goal block of a robot at (1, 2) facing +y (heading pi/2), by hand: the bearing is counted
    counter-clockwise from the heading (a goal on the robot's left is +pi/2) and wrapped to [-pi, pi), so
    a goal just left of straight behind is near +pi and one just right of it near -pi."""
    pose = jnp.array([1.0, 2.0, math.pi / 2])
    goals = jnp.array([[1.0, 5.0], [-2.0, 2.0], [4.0, 2.0], [2.0, 3.0], [0.99, -1.0], [1.01, -1.0]])
    seen = jax.jit(jax.vmap(lambda g: observations.observe(2, jnp.zeros(360), pose, g)[360:362]))(goals)
    behind = math.atan2(0.01, 3.0)  # off straight behind, 3 m away
    want = [[3.0, 0.0], [3.0, math.pi / 2], [3.0, -math.pi / 2], [math.sqrt(2), -math.pi / 4],
            [math.hypot(0.01, 3.0), math.pi - behind], [math.hypot(0.01, 3.0), -math.pi + behind]]
    np.testing.assert_allclose(seen, want, atol=1e-5)


def test_plan_length_feature_for_agents_three_and_five():
    for agent, index in ((3, 364), (5, 362)):
        env, params = holonav_jax.make(agent=agent, stage=1, pool_size=8)
        obs, state = jitted.reset(env)(jax.random.PRNGKey(0), params)
        lid = int(state.level_id)
        path = np.asarray(params.pool.levels.plan[lid])
        n = int(params.pool.levels.plan_length[lid])
        total = np.sum(np.hypot(*np.diff(path[:n], axis=0).T))
        # At the start the closest plan point is the first one: the whole plan remains.
        assert float(obs[index]) == pytest.approx(total, rel=1e-4)
    _plan_length_along_the_plan_and_while_a_re_plan_is_traced(env, params, state)  # agent 5's


def _arc(points: np.ndarray) -> float:
    return float(np.sum(np.hypot(*np.diff(points, axis=0).T)))


def _plan_length_along_the_plan_and_while_a_re_plan_is_traced(env, params, state):
    """The plan-length feature as the robot moves: from the plan point closest to it (numpy, over the
    whole plan) to the end; right after a forced re-plan, while its trace is unfinished, the traced part
    plus the planner's cost-to-go from the last traced cell; when traced, the new plan's whole length."""
    from tests.test_replanning import _detour_pose

    index = observations.layout(env.config.agent, env.config.laser.num_beams, env.config.plan.num_waypoints)
    index = index["plan_length"].start
    res = env.config.map.resolution
    step = jitted.step_env(env)
    lid = int(state.level_id)
    levels = jax.device_get(params.pool.levels)
    plan = levels.plan[lid][:int(levels.plan_length[lid])]
    nobody = state.crowd._replace(active=jnp.zeros_like(state.crowd.active))
    for k in range(3, min(len(plan) - 1, 40), 4):  # along the plan, 0.04 m beside it
        pose = jnp.array([plan[k, 0] + 0.03, plan[k, 1] - 0.03, 0.0], jnp.float32)
        obs, state, *_ = step(jax.random.PRNGKey(k), state._replace(pose=pose, crowd=nobody), jnp.zeros(2), params)
        closest = int(np.argmin(np.hypot(*(plan - np.asarray(pose[:2])).T)))
        assert float(obs[index]) == pytest.approx(_arc(plan[closest:]), abs=1e-4), k
    pose, _ = _detour_pose(params, lid, 1.5)
    obs, state, _, _, _, info = step(jax.random.PRNGKey(99), state._replace(pose=jnp.asarray(pose)), jnp.zeros(2),
                                     params)
    assert bool(info["replanned"]) and bool(state.plan.tracing)
    traced = np.asarray(state.plan.points[:int(state.plan.length)])
    last = np.floor(traced[-1] / res).astype(int)
    assert float(obs[index]) == pytest.approx(_arc(traced) + levels.plan_field[lid][last[1], last[0]], abs=1e-4)
    while bool(state.plan.tracing):
        obs, state, *_ = step(jax.random.PRNGKey(100), state, jnp.zeros(2), params)
    assert float(obs[index]) == pytest.approx(_arc(np.asarray(state.plan.points[:int(state.plan.length)])), abs=1e-4)
    # Cut off from the goal on the known map (the plan field is made infinite 1 m round the robot): the
    # re-plan is the robot's cell alone, and the feature is its straight line to the goal, not 0.
    row, col = np.floor(np.asarray(pose[:2]) / res).astype(int)[::-1]
    pocket = levels.plan_field.copy()
    pocket[lid, max(row - 10, 0):row + 11, max(col - 10, 0):col + 11] = np.inf
    cut_off = params._replace(pool=params.pool._replace(levels=params.pool.levels._replace(
        plan_field=jnp.asarray(pocket))))
    on_level_plan = state._replace(plan=planner.full_plan(params.pool.levels.plan[lid], levels.plan_length[lid]),
                                   plan_index=jnp.int32(0), pose=jnp.asarray(pose))  # >= 1.5 m off it
    obs, state, _, _, _, info = step(jax.random.PRNGKey(101), on_level_plan, jnp.zeros(2), cut_off)
    assert bool(info["replanned"]) and int(state.plan.length) == 1 and not bool(state.plan.tracing)
    cell = (np.array([col, row]) + 0.5) * res
    assert float(obs[index]) == pytest.approx(float(np.hypot(*(levels.goal[lid] - cell))), abs=1e-4)


@pytest.mark.parametrize("overrides, setting", [
    ({"agent": 0}, "agent"),
    ({"plan.num_waypoints": 200}, "plan.num_waypoints"),
    ({"plan.waypoint_spacing": 0}, "plan.waypoint_spacing"),
    ({"plan.subgoal_lookahead": -1.0}, "plan.subgoal_lookahead"),
    ({"plan.replan_distance": 0.0}, "plan.replan_distance"),
    ({"plan.replan_cells_per_step": 0}, "plan.replan_cells_per_step"),
    ({"plan.subgoal_lookahead": 3.0}, "plan.subgoal_lookahead"),  # > 24 cells of one re-plan step
    # 21 points span exactly 2.0 m (20 cells), which float rounding may leave short of the 2 m subgoal.
    ({"plan.replan_cells_per_step": 21}, "plan.subgoal_lookahead"),
    # Less than crowd.radius_max (0.4) + half a cell diagonal (0.071): members could never leave their spawn.
    ({"map.spawn_clearance": 0.45}, "map.spawn_clearance"),
    # Below the start's largest offset from its cell centre (0.45 cells x 0.1 m x sqrt 2 = 0.064 m).
    ({"map.spawn_margin": 0.05}, "map.spawn_margin"),
    ({"crowd.wall_range": 0.0}, "crowd.wall_range"),
    ({"reward.safe_distance": -0.1}, "reward.safe_distance"),
    # Beyond the static clearance range (0.4 m) the clearance the reward terms read is capped.
    ({"reward.safe_distance": 0.45}, "reward.safe_distance"),
    ({"reward.gate_near_obstacles": True}, "reward.gate_near_obstacles"),  # the gate is at 0.695 m
    ({"robot.radius": 0.45}, "robot.radius"),
    ({"robot.clearance_range": 0.0}, "robot.clearance_range"),
    ({"robot.clearance_range": 10.0}, "robot.clearance_range"),  # a 203-cell window in a 200-cell map
])
def test_bad_plan_settings_fail_at_make(overrides, setting):
    with pytest.raises(ValueError, match=setting):
        holonav_jax.make(**overrides)


def test_plan_reward_terms_use_the_level_plan(env1):
    env, params = env1
    _, state = jitted.reset(env)(jax.random.PRNGKey(5), params)
    assert float(state.plan_distance) < 0.5 * 0.1 * math.sqrt(2) + 1e-6  # the plan starts at the start cell
    _, nxt, _, _, _, info = jitted.step(env)(jax.random.PRNGKey(6), state, jnp.array([0.6, 0.0]), params)
    assert not bool(info["collision"])  # a 6 cm step from a start with clearance
    # 0.1 v, weighted by the cosine between the heading and the plan 5 points on from the closest one.
    pts, i = np.asarray(nxt.plan.points), int(nxt.plan_index)
    ahead = pts[min(i + 5, int(nxt.plan.length) - 1)] - pts[i]
    heading = float(nxt.pose[2])
    cos = (ahead[0] * math.cos(heading) + ahead[1] * math.sin(heading)) / np.hypot(*ahead)
    assert float(info["reward_terms"]["follow_plan"]) == pytest.approx(0.1 * 0.6 * cos, rel=1e-4, abs=1e-6)
    assert float(info["reward_terms"]["abrupt_turn"]) == 0.0


def test_tracked_plan_index_follows_a_robot_driving_along_the_plan(env1):
    env, params = env1
    _, state = jitted.reset(env)(jax.random.PRNGKey(5), params)
    lid = state.level_id
    path = np.asarray(params.pool.levels.plan[lid])
    n = int(params.pool.levels.plan_length[lid])
    track = jax.jit(env._track_plan)
    index = jnp.int32(0)
    for k in range(0, n, 3):  # 0.3-0.4 m per move, more than a step at full speed
        pose = jnp.array([path[k, 0] + 0.02, path[k, 1] - 0.01, 0.0])
        index, dist = track(state.plan, pose, index)
        want = int(np.argmin(np.hypot(path[:n, 0] - pose[0], path[:n, 1] - pose[1])))
        assert int(index) == want
        assert float(dist) == pytest.approx(math.hypot(0.02, 0.01), abs=1e-5)
