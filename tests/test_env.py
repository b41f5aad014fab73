"""NavEnv: configuration errors, spaces, step semantics, auto-reset, determinism, crowd invariants."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import holonav_jax
from holonav_jax import env as env_lib
from holonav_jax import rewards
from tests import jitted, oracles
from tests.conftest import tree_allclose, tree_equal


# ------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("overrides, setting", [
    ({"stage": 0}, "stage"),
    ({"stage": 8}, "stage"),
    ({"robot.radius": -0.1}, "robot.radius"),
    ({"radius": 0.0}, "robot.radius"),
    ({"known_static": (0, 10, 30, 6, 10, 6, 8)}, "max_static"),
    ({"stages.size": (20, 150, 200, 200, 200, 200, 200)}, "stages.size[1]"),
    ({"stages.size": (100, 150, 200, 200, 200, 200, 300)}, "stages.size[7]"),
    ({"size": 100}, "ambiguous"),
    ({"crowd.max_dynamic": 4}, "stages.dynamic"),
    ({"crowd.robot_clearance": 0.69}, "crowd.robot_clearance"),  # a member (<= 0.4 m) could spawn on the robot
    ({"num_beams": 0}, "laser.num_beams"),
    ({"agent": 7}, "agent"),
    ({"no_such_setting": 1}, "no_such_setting"),
    ({"map.size": 2900}, "pool_size"),  # 64 levels x 2900^2 cells x 4 ray-table entries overflow an int32 index
    ({"robot.v_max": 50.0}, "plan.search_window"),  # 5 m a step: past the 48 plan points the search looks ahead
])
def test_impossible_config_fails_at_make_naming_the_setting(overrides, setting):
    with pytest.raises(ValueError, match=setting.replace("[", r"\[").replace("]", r"\]")):
        holonav_jax.make(**{"stage": 1, **overrides})


# ------------------------------------------------------------------------------------- spaces
def test_spaces(env7):
    env, params = env7
    obs_space, act_space = env.observation_space(params), env.action_space(params)
    assert obs_space.shape == (362,) and act_space.shape == (2,)
    np.testing.assert_allclose(act_space.low, [0.0, -2.0])
    np.testing.assert_allclose(act_space.high, [1.0, 2.0])
    # The command's bounds follow the parameters (the robot limits in a training state), not the config.
    slower = params._replace(robot=params.robot._replace(v_max=jnp.float32(0.8), omega_max=jnp.float32(1.5)))
    np.testing.assert_allclose(env.action_space(slower).low, [0.0, -1.5])
    np.testing.assert_allclose(env.action_space(slower).high, [0.8, 1.5])
    np.testing.assert_allclose(env.action_space(None).high, [1.0, 2.0])
    assert obs_space.high[0] == 3.5 and obs_space.low[361] == pytest.approx(-math.pi)


# ------------------------------------------------------------------------------------- helpers
def batch_reset(env, params, n, seed=0):
    return jitted.batch_reset(env)(jax.random.split(jax.random.PRNGKey(seed), n), params)


def full_scan(params, level_id, pose, circles):
    occupied = params.pool.levels.occupied[level_id]
    return np.asarray(jitted.scan(0.1, 360, 3.5, True)(occupied, pose, circles))


def goal_in_robot_frame(pose, goal):
    """Numpy oracle of the goal block (obs[360:362]): metres to the goal and its bearing from the heading,
    counter-clockwise positive, wrapped to [-pi, pi) as `observations.polar` documents."""
    x, y, theta = np.asarray(pose, np.float64)
    gx, gy = np.asarray(goal, np.float64)
    bearing = (math.atan2(gy - y, gx - x) - theta + math.pi) % (2 * math.pi) - math.pi
    return np.array([math.hypot(gx - x, gy - y), bearing])


# ------------------------------------------------------------------------------------- reset / step
def test_reset_observation_is_the_scan_at_the_start(env7):
    env, params = env7
    obs, state = batch_reset(env, params, 4)
    levels = params.pool.levels
    for i in range(4):
        lid = int(state.level_id[i])
        np.testing.assert_allclose(state.pose[i], levels.start[lid])
        scan = full_scan(params, lid, state.pose[i], state.crowd.circles()[i])
        np.testing.assert_allclose(obs[i, :360], scan, atol=1e-5)  # cached static scan + crowd == full scan
        goal = levels.goal[lid]
        assert float(obs[i, 360]) == pytest.approx(math.dist(np.asarray(goal), np.asarray(state.pose[i, :2])), rel=1e-5)
        # The bearing too, in the frame of the start heading (random, not 0, in every level).
        assert abs(float(state.pose[i, 2])) > 0.1
        np.testing.assert_allclose(obs[i, 360:362], goal_in_robot_frame(state.pose[i], goal), rtol=1e-5, atol=1e-5)


def test_step_observation_matches_the_oracle_laser(env7):
    env, params = env7
    obs, state = batch_reset(env, params, 1, seed=3)
    state = jax.tree_util.tree_map(lambda a: a[0], state)
    start = np.asarray(state.pose, np.float64)
    key = jax.random.PRNGKey(7)
    for _ in range(5):
        key, k = jax.random.split(key)
        obs, state, *_ = jitted.step(env)(k, state, jnp.array([0.5, 0.4]), params)
    occupied = np.asarray(params.pool.levels.occupied[state.level_id])
    circles = np.asarray(state.crowd.circles())
    want = oracles.laser(occupied, 0.1, np.asarray(state.pose, np.float64), 360, 3.5, circles.astype(np.float64))
    np.testing.assert_allclose(obs[:360], want, atol=1e-3)
    # The goal in the frame of the turned robot: 5 steps at 0.4 rad/s of dt = 0.1 s turned it 0.2 rad (no
    # auto-reset happened in between).
    assert int(state.step) == 5
    turned = (float(state.pose[2]) - start[2] + math.pi) % (2 * math.pi) - math.pi
    assert turned == pytest.approx(5 * 0.4 * float(params.robot.dt), abs=1e-5)
    goal = params.pool.levels.goal[state.level_id]
    np.testing.assert_allclose(obs[360:362], goal_in_robot_frame(state.pose, goal), rtol=1e-5, atol=1e-5)


def _expected_reward_terms(w, occupied, res, before, after, command, info):
    """The paper's reward terms (Eq. 1-8) in numpy from the states around one step without a re-plan:
    straight-line goal distances, the exact clearance to walls (cell boxes) and pedestrians (circles), the
    closest plan point and the previous step's omega."""
    goal = np.asarray(info["goal"], np.float64)
    pose0, pose1 = np.asarray(before.pose, np.float64), np.asarray(after.pose, np.float64)
    progress = np.hypot(*(goal - pose0[:2])) - np.hypot(*(goal - pose1[:2]))
    crowd = jax.device_get(after.crowd)
    gaps = np.hypot(*(crowd.position - pose1[:2]).T) - crowd.radius
    nearest = min(oracles.point_clearance(occupied, res, pose1[0], pose1[1]),
                  np.min(gaps[crowd.active], initial=np.inf))
    points = np.asarray(after.plan.points[:int(after.plan.length)], np.float64)
    to_plan = np.hypot(*(points - pose1[:2]).T)
    index = int(np.argmin(to_plan))
    ahead = points[min(index + int(w.follow_plan_heading_points), len(points) - 1)] - points[index]
    alignment = (ahead @ [math.cos(pose1[2]), math.sin(pose1[2])]) / np.hypot(*ahead)
    towards_plan = float(before.plan_distance) - to_plan[index]
    return {
        "goal": 0.0, "collision": 0.0,
        "approach": (w.approach_closer if progress > 0 else w.approach_farther) * progress,
        "safe_distance": w.safe_distance_penalty if nearest < w.safe_distance else 0.0,
        "follow_plan": w.follow_plan * command[0] * alignment if to_plan[index] < w.follow_plan_distance else 0.0,
        "approach_plan": w.approach_plan * towards_plan if towards_plan > 0 else 0.0,
        "abrupt_turn": -w.abrupt_turn * abs(command[1] - float(before.velocity[1])) ** 4,
        "time": -w.time_cost,
    }, {"nearest": nearest, "plan_distance": to_plan[index], "progress": progress}


def test_each_reward_term_follows_from_the_step(env7):
    """Every reward term of a sequence of steps recomputed in numpy from the states around the step (not
    from the env's own distances): the robot drives away from the goal, turns on the spot beside a
    pedestrian 0.33 m from its centre (inside the 0.345 m safe distance, outside its 0.3 m radius), turns
    back and drives to the goal; commands beyond the limits count as clipped."""
    env, params = env7
    w, res = jax.device_get(params.reward), env.config.map.resolution
    step = jitted.step_env(env)
    _, state = jitted.reset(env)(jax.random.PRNGKey(0), params)
    lid = int(state.level_id)
    occupied = np.asarray(params.pool.levels.occupied[lid])
    goal = np.asarray(params.pool.levels.goal[lid], np.float64)
    start = np.asarray(state.pose, np.float64)
    assert oracles.point_clearance(occupied, res, start[0], start[1]) > 1.0  # room to drive about the start
    to_goal = math.atan2(goal[1] - start[1], goal[0] - start[0])
    nobody = state.crowd._replace(active=jnp.zeros_like(state.crowd.active),
                                  velocity=jnp.zeros_like(state.crowd.velocity))
    state = state._replace(pose=jnp.array([start[0], start[1], to_goal + math.pi], jnp.float32), crowd=nobody)
    # (command, what to do to the state before the step)
    plan = [((0.5, 0.0), None), ((0.6, 1.0), None), ((0.5, -0.5), None), ((0.0, 0.8), "pedestrian"),
            ((0.0, -2.0), "face the goal"), ((1.5, 3.0), None), ((0.8, -0.4), None), ((0.9, 0.0), None)]
    seen = {name: 0 for name in ("closer", "farther", "safe_distance", "approach_plan", "follow_plan")}
    for t, (action, change) in enumerate(plan):
        if change == "pedestrian":  # a standing pedestrian whose edge is 0.33 m from the robot's centre
            r = float(state.crowd.radius[0])
            spot = state.pose[:2] + jnp.array([0.0, 0.33 + r])
            state = state._replace(crowd=nobody._replace(active=nobody.active.at[0].set(True),
                                                         position=nobody.position.at[0].set(spot),
                                                         target=nobody.target.at[0].set(spot)))
        if change == "face the goal":
            state = state._replace(pose=state.pose.at[2].set(to_goal), crowd=nobody)
        _, after, _, terminated, _, info = step(jax.random.PRNGKey(t), state, jnp.array(action, jnp.float32), params)
        assert not bool(terminated) and not bool(info["replanned"]), t
        command = np.clip(action, [0.0, -2.0], [1.0, 2.0])
        want, measured = _expected_reward_terms(w, occupied, res, state, after, command, {"goal": goal})
        got = {name: float(value) for name, value in info["reward_terms"].items()}
        assert set(got) == set(rewards.TERMS)
        for name in rewards.TERMS:
            assert got[name] == pytest.approx(want[name], abs=1e-5), (t, name, got, want)
        assert float(after.plan_distance) == pytest.approx(measured["plan_distance"], abs=1e-5)
        seen["closer" if measured["progress"] > 0 else "farther"] += 1
        seen["safe_distance"] += want["safe_distance"] != 0.0
        seen["approach_plan"] += want["approach_plan"] != 0.0
        seen["follow_plan"] += want["follow_plan"] != 0.0
        state = after
    assert all(count > 0 for count in seen.values()), seen  # every case above happened at least once
    for flag in ("success", "collision", "timeout"):
        assert info[flag].dtype == jnp.bool_


def test_collision_terminates_with_penalty(env7):
    env, params = env7
    _, state = jitted.reset(env)(jax.random.PRNGKey(0), params)
    # 0.25 m from the border wall (cells of column 0 end at x = 0.1): the 0.3 m robot overlaps it.
    state = state._replace(pose=jnp.array([0.35, 10.05, 0.0]))
    key = jax.random.PRNGKey(1)
    _, new_state, reward, terminated, truncated, info = jitted.step(env)(key, state, jnp.zeros(2), params)
    assert bool(info["collision"]) and bool(terminated) and not bool(truncated)
    assert float(info["reward_terms"]["collision"]) == -50.0
    assert int(new_state.step) == 0  # auto-reset
    # The radius is a number of the params: a 0.1 m robot there is clear of the wall.
    thinner = params._replace(robot=params.robot._replace(radius=jnp.float32(0.1)))
    _, _, _, terminated, _, info = jitted.step(env)(key, state, jnp.zeros(2), thinner)
    assert not bool(info["collision"]) and not bool(terminated) and float(info["clearance"]) > 0.1


def test_a_collision_in_the_step_that_reaches_the_goal_is_a_collision(env7):
    env, params = env7
    _, state = jitted.reset(env)(jax.random.PRNGKey(0), params)
    state = state._replace(pose=jnp.array([0.35, 10.05, 0.0]))  # overlapping the border wall, as above
    anywhere = params._replace(robot=params.robot._replace(goal_radius=jnp.float32(100.0)))  # every pose at the goal
    _, _, _, terminated, _, info = jitted.step(env)(jax.random.PRNGKey(1), state, jnp.zeros(2), anywhere)
    assert bool(info["collision"]) and not bool(info["success"]) and bool(terminated)
    assert float(info["reward_terms"]["collision"]) == -50.0 and float(info["reward_terms"]["goal"]) == 0.0
    # A collision in the last step is an end (terminated), not a time limit (truncated).
    last = state._replace(step=params.max_steps - 1)
    _, _, _, terminated, truncated, info = jitted.step(env)(jax.random.PRNGKey(1), last, jnp.zeros(2), params)
    assert bool(info["collision"]) and bool(terminated) and not bool(truncated)


def test_a_command_that_is_not_finite_is_a_collision_in_place(env7):
    """A NaN speed or turn rate (a diverged policy, a planner's NaN): a collision, the robot where it was
    and stopped, every number finite; in evaluation the episode goes on, in training it ends."""
    env, params = env7
    _, state = jitted.reset(env)(jax.random.PRNGKey(0), params)
    step = jitted.step_env(env)
    for action in ([math.nan, 0.0], [0.5, math.nan]):
        for eval_mode in (False, True):
            p = params._replace(eval_mode=jnp.asarray(eval_mode))
            _, after, reward, terminated, _, info = step(jax.random.PRNGKey(1), state, jnp.array(action), p)
            assert bool(info["collision"]) and bool(terminated) != eval_mode, (action, eval_mode)
            np.testing.assert_array_equal(after.pose, state.pose)
            np.testing.assert_array_equal(after.velocity, 0.0)
            assert math.isfinite(float(reward)) and math.isfinite(float(info["clearance"]))
            assert all(math.isfinite(float(v)) for v in info["reward_terms"].values())


def test_a_pedestrian_on_the_robot_is_a_collision(env7):
    """The robot at its start (clear of static obstacles) with one pedestrian standing on it: a collision,
    with a negative clearance; without the pedestrian, the same step is clear."""
    env, params = env7
    _, state = jitted.reset(env)(jax.random.PRNGKey(0), params)
    here = state.pose[:2]
    alone = jnp.zeros_like(state.crowd.active)
    step = jitted.step(env)

    def standing(offset):  # one pedestrian standing `offset` m east of the robot's centre
        at = here + jnp.array([offset, 0.0])
        return state._replace(crowd=state.crowd._replace(
            active=alone.at[0].set(True), position=state.crowd.position.at[0].set(at),
            target=state.crowd.target.at[0].set(at), velocity=jnp.zeros_like(state.crowd.velocity)))
    _, _, _, terminated, _, info = step(jax.random.PRNGKey(1), standing(0.0), jnp.zeros(2), params)
    assert bool(info["collision"]) and bool(terminated) and float(info["clearance"]) < 0.0
    # The robot's body counts: the pedestrian's edge 0.2 m from the robot's centre (inside its 0.3 m
    # radius) is a collision, 0.32 m is not (no wall's push: the pedestrian stays where it stands).
    member_radius = float(state.crowd.radius[0])
    still = params._replace(crowd=params.crowd._replace(wall_strength=jnp.float32(0.0)))
    for edge, hit in ((0.2, True), (0.32, False)):
        _, _, _, _, _, info = step(jax.random.PRNGKey(1), standing(edge + member_radius), jnp.zeros(2), still)
        assert bool(info["collision"]) == hit and float(info["clearance"]) == pytest.approx(edge, abs=1e-5), edge
    _, _, _, _, _, info = step(jax.random.PRNGKey(1), state._replace(crowd=state.crowd._replace(active=alone)),
                               jnp.zeros(2), params)
    assert not bool(info["collision"]) and float(info["clearance"]) > env.config.robot.radius


def test_reaching_the_goal_is_a_success(env7):
    env, params = env7
    _, state = jitted.reset(env)(jax.random.PRNGKey(0), params)
    goal = params.pool.levels.goal[state.level_id]
    state = state._replace(pose=jnp.array([goal[0] - 0.1, goal[1], 0.0]), crowd=state.crowd._replace(
        active=jnp.zeros_like(state.crowd.active)))
    _, _, reward, terminated, _, info = jitted.step(env)(jax.random.PRNGKey(1), state, jnp.zeros(2), params)
    assert bool(info["success"]) and bool(terminated)
    assert float(info["reward_terms"]["goal"]) == 45.0
    # just outside the 0.3 m goal radius (measured from the robot's centre): not there yet
    _, _, _, terminated, _, info = jitted.step(env)(jax.random.PRNGKey(1), state._replace(
        pose=jnp.array([goal[0] - 0.31, goal[1], 0.0])), jnp.zeros(2), params)
    assert not bool(info["success"]) and not bool(terminated) and float(info["reward_terms"]["goal"]) == 0.0
    # The goal is checked where the step ends: 0.35 m short, driving 0.1 m on at 1 m/s reaches it, and
    # from 0.25 m short driving 0.1 m away leaves it.
    step = jitted.step(env)
    for before, heading, reached in ((0.35, 0.0, True), (0.25, math.pi, False)):
        at = state._replace(pose=jnp.array([goal[0] - before, goal[1], heading]))
        _, _, _, terminated, _, info = step(jax.random.PRNGKey(1), at, jnp.array([1.0, 0.0]), params)
        assert not bool(info["collision"]) and bool(info["success"]) == reached == bool(terminated), before
    # Reached in the episode's last step: terminated (a true end, not bootstrapped), not truncated.
    last = state._replace(step=params.max_steps - 1)
    _, _, _, terminated, truncated, info = step(jax.random.PRNGKey(1), last, jnp.zeros(2), params)
    assert bool(info["success"]) and bool(terminated) and not bool(truncated)


def test_geodesic_approach_pays_for_progress_along_the_known_map():
    """`reward.approach_geodesic`: the approach term's distance is the numpy Dijkstra field of the
    inflated known map (plus the hop from the robot to a cell centre), before and after every step."""
    env, params = holonav_jax.make(agent=2, stage=2, pool_size=8, **{"reward.approach_geodesic": True})
    levels = jax.device_get(params.pool.levels)
    res, w = env.config.map.resolution, params.reward
    from tests.test_planner import _field_distance_oracle

    step = jitted.step_env(env)
    rng = np.random.default_rng(0)
    checked = 0
    for episode in range(4):  # episodes until 10 steps were checked (one may end early, at an obstacle)
        _, state = jitted.reset(env)(jax.random.PRNGKey(4 + episode), params)
        lid = int(state.level_id)
        assert np.array_equal(levels.known[lid], levels.occupied[lid])  # stage 2: `distance` is the known map's
        traversable = levels.distance[lid] > env.config.robot.radius
        goal_rc = tuple(int(v) for v in np.floor(levels.goal[lid][::-1] / res))
        field = oracles.dijkstra(traversable, goal_rc, res)
        before = _field_distance_oracle(field, np.asarray(state.pose[:2]), res)
        assert float(state.goal_distance) == pytest.approx(before, abs=1e-4)
        for t in range(60):
            action = jnp.array([0.8, rng.uniform(-1.5, 1.5)])
            _, state, _, terminated, _, info = step(jax.random.PRNGKey(t), state, action, params)
            after = _field_distance_oracle(field, np.asarray(state.pose[:2]), res)
            if not (math.isfinite(before) and math.isfinite(after)) or bool(terminated):
                break
            progress = before - after
            want = (float(w.approach_closer) if progress > 0 else float(w.approach_farther)) * progress
            assert float(info["reward_terms"]["approach"]) == pytest.approx(want, abs=1e-4)
            before, checked = after, checked + 1
        if checked >= 10:
            break
    assert checked >= 10


def test_truncation_auto_reset_and_final_observation(env7):
    env, params = env7
    params = params._replace(max_steps=jnp.int32(3))  # a number in params: no recompilation
    _, state = jitted.reset(env)(jax.random.PRNGKey(0), params)
    state = state._replace(crowd=state.crowd._replace(active=jnp.zeros_like(state.crowd.active)))
    key = jax.random.PRNGKey(2)
    for t in range(3):
        key, k = jax.random.split(key)
        pre = state
        obs, state, _, terminated, truncated, info = jitted.step(env)(k, state, jnp.zeros(2), params)
        assert bool(truncated) == (t == 2) and not bool(terminated)
    # The final observation is the one of the last step before the reset ...
    k_step, _ = jax.random.split(k)
    direct_obs = jitted.step_env(env)(k_step, pre, jnp.zeros(2), params)[0]
    np.testing.assert_allclose(info["final_observation"], direct_obs, atol=1e-6)
    # ... and the returned observation / state start a new episode on a pool level.
    assert int(state.step) == 0 and float(state.path_length) == 0.0
    np.testing.assert_allclose(state.pose, params.pool.levels.start[state.level_id])
    expected_scan = full_scan(params, state.level_id, state.pose, state.crowd.circles())
    np.testing.assert_allclose(obs[:360], expected_scan, atol=1e-5)


def test_same_seed_same_result_and_seeds_differ(env7):
    env, params = env7
    step = jitted.batch_step(env)  # one trace for the three runs (and the next test)

    def run(seed):
        obs, state = batch_reset(env, params, 4, seed)
        keys = jax.random.split(jax.random.PRNGKey(seed + 100), 4)
        return step(keys, state, jnp.tile(jnp.array([0.7, 0.3]), (4, 1)), params)
    a, b, c = run(0), run(0), run(1)
    assert tree_equal(a, b)
    assert not np.allclose(a[0], c[0])


def test_pool_seed_changes_levels():
    _, p0 = holonav_jax.make(stage=1, pool_size=8, pool_seed=0)
    _, p1 = holonav_jax.make(stage=1, pool_size=8, pool_seed=1)
    assert not np.allclose(p0.pool.levels.start, p1.pool.levels.start)


def test_jit_and_no_jit_agree(env7):
    env, params = env7
    _, state = jitted.reset(env)(jax.random.PRNGKey(4), params)
    action = jnp.array([0.8, -0.5])
    compiled = jitted.step(env)(jax.random.PRNGKey(5), state, action, params)
    with jax.disable_jit():
        eager = env.step(jax.random.PRNGKey(5), state, action, params)
    assert tree_allclose(compiled, eager, atol=1e-4)


def test_vmap_and_python_loop_agree(env7):
    env, params = env7
    obs, state = batch_reset(env, params, 4, seed=9)
    keys = jax.random.split(jax.random.PRNGKey(11), 4)
    actions = jnp.array([[0.2, 0.1], [1.0, -2.0], [0.0, 0.0], [0.5, 1.5]])
    batched = jitted.batch_step(env)(keys, state, actions, params)
    for i in range(4):
        single = jitted.step(env)(keys[i], jax.tree_util.tree_map(lambda a: a[i], state), actions[i], params)
        assert tree_allclose(single, jax.tree_util.tree_map(lambda a: a[i], batched), atol=1e-5)


# ------------------------------------------------------------------------------------- crowd
def test_crowd_spawns_clear_of_walls_and_robot(env6):
    env, params = env6
    _, state = batch_reset(env, params, 16, seed=1)
    levels = jax.device_get(params.pool.levels)
    crowd = jax.device_get(state.crowd)
    assert (crowd.active.sum(axis=1) == 13).all()  # stage 6 has 13 dynamic obstacles
    for i in range(16):
        occ, start = levels.occupied[state.level_id[i]], np.asarray(state.pose[i, :2])
        for j in np.nonzero(crowd.active[i])[0]:
            x, y = crowd.position[i, j]
            assert oracles.point_clearance(occ, 0.1, x, y) >= crowd.radius[i, j]
            assert math.hypot(x - start[0], y - start[1]) >= 1.0


def test_crowd_moves_and_never_enters_walls(env6):
    env, params = env6
    n, steps = 8, 150
    _, state = batch_reset(env, params, n, seed=2)
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    @jax.jit
    def rollout(state, key):
        def body(s, k):
            ka, ks = jax.random.split(k)
            a = jax.random.uniform(ka, (n, 2), minval=jnp.array([0.0, -2.0]), maxval=jnp.array([1.0, 2.0]))
            _, s, *_ = step(jax.random.split(ks, n), s, a, params)
            speed = jnp.linalg.norm(s.crowd.velocity, axis=-1)
            return s, (s.crowd.position, s.crowd.radius, s.crowd.active, s.level_id, speed)
        return jax.lax.scan(body, state, jax.random.split(key, steps))[1]

    pos, rad, active, lid, speed = jax.device_get(rollout(state, jax.random.PRNGKey(3)))
    levels = jax.device_get(params.pool.levels)
    cells = {level: np.argwhere(levels.occupied[level]) for level in np.unique(lid)}
    worst = np.inf
    for t in range(steps):
        for i in range(n):
            rc = cells[lid[t, i]]
            for j in np.nonzero(active[t, i])[0]:
                x, y = pos[t, i, j]
                gx = np.maximum(np.maximum(rc[:, 1] * 0.1 - x, x - (rc[:, 1] + 1) * 0.1), 0)
                gy = np.maximum(np.maximum(rc[:, 0] * 0.1 - y, y - (rc[:, 0] + 1) * 0.1), 0)
                worst = min(worst, float(np.sqrt(np.min(gx * gx + gy * gy))) - rad[t, i, j])
    assert worst >= 0.0, f"a crowd member overlapped a static obstacle by {-worst:.3f} m"
    assert speed.max() <= 0.6 + 1e-5  # stage speeds are 0.3-0.6 m/s
    moved = np.linalg.norm(pos[-1] - pos[0], axis=-1)[active[-1] & active[0] & (lid[-1] == lid[0])[:, None]]
    assert moved.mean() > 0.5


# ------------------------------------------------------------------------------------- pool
def test_refresh_replaces_round_robin_and_rebuild_switches_stage(env7):
    """A refresh replaces the slots from the cursor on (wrapping round), with the first levels a fresh
    pool (`level_pool.build_pool`, the compiled builder of the fixture) draws from the same key; a
    rebuild gives the whole fresh pool of the new stage. Both run one compiled `replace_levels` loop (the
    trainer's), here 3 levels at a time, so that a rebuild and a refresh of 2 end in a cut batch."""
    env, params = env7
    size = env.config.pool_size
    build = env_lib.pool_builder(env.config)

    def levels_at(levels, slots):
        return jax.tree_util.tree_map(lambda a: np.asarray(a)[slots], levels)

    fresh = env_lib.refresh_pool(env, jax.random.PRNGKey(9), params, 2, batch=3)
    drawn = build(jax.random.PRNGKey(9), env_lib.level_numbers(params), params.stage).levels
    old, new = params.pool.levels, fresh.pool.levels
    assert int(params.pool.cursor) == 0 and int(fresh.pool.cursor) == 2
    assert tree_equal(levels_at(new, [0, 1]), levels_at(drawn, [0, 1]))
    assert not np.allclose(old.start[:2], new.start[:2])
    assert tree_equal(levels_at(new, np.arange(2, size)), levels_at(old, np.arange(2, size)))

    wrapped = env_lib.refresh_pool(env, jax.random.PRNGKey(5), params._replace(
        pool=params.pool._replace(cursor=jnp.int32(size - 1))), 3, batch=3)
    drawn = build(jax.random.PRNGKey(5), env_lib.level_numbers(params), params.stage).levels
    assert int(wrapped.pool.cursor) == 2
    assert tree_equal(levels_at(wrapped.pool.levels, [size - 1, 0, 1]), levels_at(drawn, [0, 1, 2]))
    assert tree_equal(levels_at(wrapped.pool.levels, np.arange(2, size - 1)), levels_at(old, np.arange(2, size - 1)))

    rebuilt = env_lib.rebuild_pool(env, jax.random.PRNGKey(1), fresh, jnp.int32(3), batch=3)
    assert int(rebuilt.stage) == 3 and int(rebuilt.pool.cursor) == 0
    assert (np.asarray(rebuilt.pool.levels.stage) == 3).all() and bool(rebuilt.pool.levels.valid.all())
    assert tree_equal(rebuilt.pool.levels,
                      build(jax.random.PRNGKey(1), env_lib.level_numbers(params), jnp.int32(3)).levels)
    with pytest.raises(ValueError, match="count"):
        env_lib.refresh_pool(env, jax.random.PRNGKey(9), params, size + 1)


def test_evaluation_mode_counts_collision_events_and_goes_on(env7):
    """Driving into a wall: training ends the episode; evaluation refuses the move, counts one event
    for a contact held over several steps, and a second after backing off and hitting again."""
    env, params = env7
    _, state = jitted.reset(env)(jax.random.PRNGKey(2), params)
    levels = params.pool.levels
    lid = int(state.level_id)
    # Put the robot 0.36 m in front of the map's left border wall (x = 0.1 m), facing it, in a row with
    # nothing else within a metre.
    occ = np.asarray(levels.occupied[lid])
    row = next(r for r in range(10, 190) if not occ[r - 10:r + 11, 1:15].any())
    y = (row + 0.5) * 0.1
    state = state._replace(pose=jnp.array([0.1 + 0.3 + 0.06, y, np.pi]), crowd=state.crowd._replace(
        active=jnp.zeros_like(state.crowd.active)))
    step = jitted.step_env(env)
    forward = jnp.array([1.0, 0.0])
    _, _, _, terminated, _, info = step(jax.random.PRNGKey(0), state, forward, params)
    assert bool(info["collision"]) and bool(terminated)  # training mode: the episode ends

    eval_params = params._replace(eval_mode=jnp.asarray(True))
    s = state
    flags = []
    for k, action in enumerate([forward, forward, forward, jnp.array([0.0, 0.0]), forward]):
        _, s2, _, terminated, _, info = step(jax.random.PRNGKey(k), s, action, eval_params)
        assert not bool(terminated)
        if bool(info["collision"]):
            np.testing.assert_allclose(s2.pose, s.pose)  # the move was refused
            np.testing.assert_array_equal(s2.velocity, 0.0)  # and the robot stopped
        flags.append(bool(info["collision"]))
        s = s2
    assert flags == [True, True, True, False, True]
    assert int(s.collisions) == 2


def test_resets_skip_levels_whose_generation_failed(env7):
    env, params = env7
    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    reset_levels = jitted.reset_level_ids(env)
    drawn = np.asarray(reset_levels(keys, params))
    assert len(set(drawn.tolist())) > 4  # all valid: the uniform draw over the 8 slots
    valid = np.zeros(env.config.pool_size, bool)
    valid[[2, 5]] = True
    broken = params._replace(pool=params.pool._replace(levels=params.pool.levels._replace(valid=jnp.asarray(valid))))
    got = np.asarray(reset_levels(keys, broken))
    # Each draw moves on to the next valid slot: 0-2 -> 2, 3-5 -> 5, 6-7 -> 2 (cyclic).
    np.testing.assert_array_equal(got, np.where((drawn >= 3) & (drawn <= 5), 5, 2))


def test_resets_skip_the_slots_reserved_for_the_next_refresh(env7):
    """With the cursor at 6 and a reserve of 3, slots 6, 7 and 0 are next in line for a refresh: resets
    draw from the other five, all of them (64 draws), and still skip invalid ones among those."""
    env, params = env7
    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    reset_levels = jitted.reset_level_ids(env)
    reserved = params._replace(pool_reserve=jnp.int32(3), pool=params.pool._replace(cursor=jnp.int32(6)))
    assert set(np.asarray(reset_levels(keys, reserved)).tolist()) == {1, 2, 3, 4, 5}
    valid = np.ones(env.config.pool_size, bool)
    valid[[2, 3]] = False
    broken = reserved._replace(pool=reserved.pool._replace(
        levels=reserved.pool.levels._replace(valid=jnp.asarray(valid))))
    assert set(np.asarray(reset_levels(keys, broken)).tolist()) == {1, 4, 5}
