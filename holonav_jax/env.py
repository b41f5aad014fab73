"""NavEnv: the arena as a pure-functional, gymnax-1.x-style environment.

    env, params = holonav_jax.make(agent=2, stage=1)
    obs, state = env.reset(key, params)
    obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)

One step (DESIGN.md): clip the action -> unicycle for dt -> crowd moves -> collision (robot circle vs
grid and crowd) -> goal check -> laser -> reward terms -> observation -> auto-reset of a finished
episode from the level pool. `info["final_observation"]` is the observation before the auto-reset
(bootstrap a truncated episode from it); `info` also holds the outcome flags and every reward term.
A collision and reaching the goal in the same step count as a collision. A command that is not finite
counts as a collision, with the robot left where it was. With `params.eval_mode` (evaluation) a collision
does not end the episode: the colliding move is refused, the robot stops, and `state.collisions` counts
contact events (rising edges); the episode ends at the goal or the time limit.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from holonav_jax import crowd as crowd_lib
from holonav_jax import (
    hashrng,
    level_pool,
    lidar,
    maps,
    observations,
    planner,
    rewards,
    robot,
)
from holonav_jax.config import NUM_STAGES, EnvConfig, StageTable
from holonav_jax.crowd import CrowdNumbers, CrowdState
from holonav_jax.level_pool import LevelNumbers, LevelPool
from holonav_jax.maps import MapNumbers
from holonav_jax.rewards import RewardParams
from holonav_jax.robot import RobotLimits


class EnvParams(NamedTuple):
    """Numbers that may change without recompiling, and the level pool."""

    stages: maps.StageRow  # the stage table: every field f32/int32[7]
    stage: jax.Array  # int32: stage the pool was last (re)built for
    reward: RewardParams  # reward weights
    robot: RobotLimits  # velocity limits, goal radius, dt, radius
    map: MapNumbers  # the level generator's settings (obstacle sizes, walls, doors, spawn clearances)
    crowd: CrowdNumbers  # the social-force crowd's settings (member radii, forces, retargeting)
    max_steps: jax.Array  # int32: steps until truncation (the trainer's pool reserve is sized for episode_steps)
    subgoal_lookahead: jax.Array  # f32 metres along the plan
    replan_distance: jax.Array  # f32 metres from the plan beyond which it is re-traced from the robot
    pool_reserve: jax.Array  # int32 pool slots next in line for `refresh_pool` that resets skip (see reset)
    eval_mode: jax.Array  # bool: a collision stops the robot (the move is refused) instead of ending the episode
    pool: LevelPool  # the levels resets draw from


class EnvState(NamedTuple):
    pose: jax.Array  # f32[3] (x, y, theta)
    velocity: jax.Array  # f32[2] (v, omega) executed in the last step
    crowd: CrowdState
    level_id: jax.Array  # int32 index into the level pool
    step: jax.Array  # int32 steps taken in this episode
    goal_distance: jax.Array  # f32 metres to the goal as the approach reward measures them (`_approach_distance`)
    plan: planner.PlanBuffer  # the global plan being followed (the level's, or re-traced after straying)
    plan_index: jax.Array  # int32 plan point closest to the robot (tracked within a window, see _track_plan)
    plan_distance: jax.Array  # f32 metres to that point (previous distance for the plan-approach reward)
    episode_return: jax.Array  # f32 sum of rewards so far
    path_length: jax.Array  # f32 metres driven so far
    collisions: jax.Array  # int32 collision events so far (rising edges: contact held over steps counts once)
    in_collision: jax.Array  # bool: the last step collided


class Box(NamedTuple):
    low: np.ndarray | jax.Array
    high: np.ndarray | jax.Array
    shape: tuple[int, ...]
    dtype: Any = jnp.float32


def stage_table(cfg: EnvConfig) -> maps.StageRow:
    """`cfg.stages` as arrays: a StageRow whose fields are [7] (one entry per stage; counts, kinds and
    sizes int32, speeds m/s and distances m float32)."""
    st = cfg.stages
    ints = {"map_kind", "size", "known_static", "unknown_static", "dynamic"}
    return maps.StageRow(**{f: jnp.asarray(getattr(st, f), jnp.int32 if f in ints else jnp.float32)
                            for f in maps.StageRow._fields})


def _plan_alignment(plan: planner.PlanBuffer, index: jax.Array, pose: jax.Array, goal: jax.Array,
                    points: jax.Array) -> jax.Array:
    """cos of the angle between the heading and the plan's direction from point `index` to the point
    `points` further on (towards the goal where the plan ends there)."""
    last = jnp.maximum(plan.length, 1) - 1
    ahead = plan.points[jnp.minimum(index + points, last)] - plan.points[index]
    ahead = jnp.where(jnp.sum(ahead**2) > 1e-6, ahead, goal - pose[:2])
    norm = jnp.maximum(jnp.hypot(ahead[0], ahead[1]), 1e-6)
    return (ahead[0] * jnp.cos(pose[2]) + ahead[1] * jnp.sin(pose[2])) / norm


def _walled(grid: np.ndarray) -> np.ndarray:
    """A copy of the occupancy `grid` with its outermost ring of cells occupied."""
    grid = grid.copy()
    grid[[0, -1], :] = True
    grid[:, [0, -1]] = True
    return grid


def select_tree(pred: jax.Array, on_true, on_false):
    """Leaf by leaf `on_true` where the (broadcast) bool `pred` holds, else `on_false` (same structures)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(pred, a, b), on_true, on_false)


class NavEnv:
    """The navigation arena for one static `EnvConfig` (shapes); numbers live in `EnvParams`."""

    def __init__(self, config: EnvConfig):
        self.config = config.validate()

    # ------------------------------------------------------------------------------------ parameters
    def default_params(self, key: jax.Array | None = None) -> EnvParams:
        """Parameters from the config, with a freshly built pool for `config.stage`."""
        cfg = self.config
        key = jax.random.PRNGKey(cfg.pool_seed) if key is None else key
        pool = pool_builder(cfg)(key, level_numbers(self.params_without_pool()), jnp.int32(cfg.stage))
        check_pool(pool, cfg.stage, cfg)
        return self.params_with_pool(pool)

    def params_on_map(self, known, occupied=None, key: jax.Array | None = None, stage: int | None = None,
                      stages: StageTable | None = None) -> EnvParams:
        """Parameters with a pool of `pool_size` levels on one fixed map, each with its own start, goal and
        crowd spawns, drawn as for stage `stage` (default the config's) of the stage table `stages`
        (default the config's; the params carry it): its goal distances and crowd, the map replacing its
        map kind and obstacles.

        `known` (bool[map.size, map.size], True = occupied, row 0 at y = 0) is what the global planner is
        given; `occupied` (default `known`) is what the laser sees, so obstacles in it but not in `known`
        are unknown ones. `ros_map.fit` makes a ROS map_server map into such a grid. The outermost ring of
        cells counts as occupied in both (the world ends there: nothing senses or plans beyond the grid).
        """
        cfg = self.config
        size = (cfg.map.size, cfg.map.size)
        known = np.asarray(known, bool)
        occupied = known if occupied is None else np.asarray(occupied, bool)
        for name, grid in (("known", known), ("occupied", occupied)):
            if grid.shape != size:
                raise ValueError(f"params_on_map: {name} has shape {grid.shape}, map.size needs {size}")
        if np.any(known & ~occupied):
            raise ValueError("params_on_map: every known obstacle must be occupied too (known ⊆ occupied)")
        known, occupied = _walled(known), _walled(occupied)
        stage = cfg.stage if stage is None else stage
        if not 1 <= stage <= NUM_STAGES:
            raise ValueError(f"params_on_map: stage must be in 1..{NUM_STAGES}, got {stage}")
        key = jax.random.PRNGKey(cfg.pool_seed) if key is None else key
        grids = maps.Grids(known=jnp.asarray(known), occupied=jnp.asarray(occupied))
        table = stage_table(cfg if stages is None else dataclasses.replace(cfg, stages=stages))
        numbers = level_numbers(self.params_without_pool()._replace(stages=table))
        pool = map_pool_builder(cfg)(key, numbers, jnp.int32(stage), grids)
        invalid = int(jnp.sum(~pool.levels.valid))
        if invalid:
            raise RuntimeError(f"params_on_map: for {invalid} of {cfg.pool_size} levels no free start at stage "
                               f"{stage}'s goal distances reached its goal on this map within "
                               f"{cfg.map.max_generation_attempts} attempts (a map with too little room, "
                               "stages.goal_distance_min/max beyond it, or routes longer than plan.max_points "
                               f"= {cfg.plan.max_points} cells?)")
        return self.params_with_pool(pool)._replace(stages=table)

    def params_with_pool(self, pool: LevelPool) -> EnvParams:
        """Parameters from the config around an existing `pool` (jittable)."""
        return self.params_without_pool()._replace(stage=pool.levels.stage[0], pool=pool)

    def params_without_pool(self) -> EnvParams:
        """The config's numbers as parameters, with `pool` None and `stage` the config's. A jitted builder
        takes them as an argument (instead of making them constants), so a changed number reuses it."""
        cfg = self.config
        r = cfg.robot
        limits = RobotLimits(**{name: jnp.float32(getattr(r, name)) for name in RobotLimits._fields})
        return EnvParams(stages=stage_table(cfg), stage=jnp.int32(cfg.stage),
                         reward=RewardParams.from_config(cfg.reward), robot=limits,
                         map=MapNumbers.from_config(cfg.map, r.radius), crowd=CrowdNumbers.from_config(cfg.crowd),
                         max_steps=jnp.int32(cfg.episode_steps),
                         subgoal_lookahead=jnp.float32(cfg.plan.subgoal_lookahead),
                         replan_distance=jnp.float32(cfg.plan.replan_distance), pool_reserve=jnp.int32(0),
                         eval_mode=jnp.asarray(False), pool=None)

    def observation_space(self, params: EnvParams) -> Box:
        """Bounds of the observation vector: the scan in m (0..laser.max_range), distances in m to the goal,
        subgoal and waypoints (0..the map's diagonal), bearings in rad (-pi..pi), the way left along the
        plan in m (0..inf: the plan, then the geodesic beyond a plan still being traced or cut at
        plan.max_points, which no small bound caps)."""
        cfg = self.config
        n = observations.size(cfg.agent, cfg.laser.num_beams, cfg.plan.num_waypoints)
        low, high = np.zeros(n, np.float32), np.zeros(n, np.float32)
        diagonal = np.sqrt(2.0) * cfg.map.size * cfg.map.resolution
        for name, idx in observations.layout(cfg.agent, cfg.laser.num_beams, cfg.plan.num_waypoints).items():
            if name == "scan":
                high[idx] = cfg.laser.max_range
            elif name == "plan_length":
                high[idx] = np.inf
            else:  # (rho, phi) pairs
                low[idx] = np.tile([0.0, -np.pi], (idx.stop - idx.start) // 2)
                high[idx] = np.tile([diagonal, np.pi], (idx.stop - idx.start) // 2)
        return Box(low=low, high=high, shape=(n,))

    def action_space(self, params: EnvParams | None) -> Box:
        """Bounds of the (v, omega) command in m/s and rad/s: `params.robot`'s limits (arrays, so under jit
        a changed limit does not recompile), or the config's (numpy) with `params` None."""
        if params is None:
            r = self.config.robot
            return Box(low=np.array([r.v_min, -r.omega_max], np.float32),
                       high=np.array([r.v_max, r.omega_max], np.float32), shape=(2,))
        r = params.robot
        return Box(low=jnp.stack([r.v_min, -r.omega_max]), high=jnp.stack([r.v_max, r.omega_max]), shape=(2,))

    # ------------------------------------------------------------------------------------ API
    def reset(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
        """Start an episode on a random level of the pool: (observation, state).

        The level is drawn uniformly among the slots except the `params.pool_reserve` slots that
        `refresh_pool` replaces next, so a trainer that refreshes a few levels per update never swaps
        the level of a running episode (it sets the reserve, see `train_config.pool_reserve`). A level
        whose generation failed (`levels.valid` False) is replaced by the next valid slot."""
        return self._reset_from_pool(key, params)

    def step(self, key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams):
        """One step with auto-reset: (obs, state, reward, terminated, truncated, info)."""
        k_step, k_reset = jax.random.split(key)
        obs, next_state, reward, terminated, truncated, info = self.step_env(k_step, state, action, params)
        done = terminated | truncated
        obs_reset, state_reset = self._reset_from_pool(k_reset, params)
        info["final_observation"] = obs
        return (jnp.where(done, obs_reset, obs), select_tree(done, state_reset, next_state), reward,
                terminated, truncated, info)

    # ------------------------------------------------------------------------------------ internals
    def _lookups(self, params: EnvParams, level_id: jax.Array):
        levels = params.pool.levels
        h = w = self.config.map.size

        table = levels.ray_table.reshape(-1)  # a flat index gathers much faster than a 4-D one on CPU
        base = level_id * (h * w * 4)

        def laser_lookup(q, r, c):
            return table[base + (r * w + c) * 4 + q]

        distance = levels.distance.reshape(-1)
        cell_base = level_id * (h * w)

        def distance_at(r, c):
            inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
            return jnp.where(inside, distance[cell_base + jnp.clip(r, 0, h - 1) * w + jnp.clip(c, 0, w - 1)], 0.0)

        plan_field = levels.plan_field.reshape(-1)

        def plan_field_at(r, c):  # in-range cells only (planner.descend clips)
            return plan_field[cell_base + r * w + c]

        return laser_lookup, distance_at, plan_field_at

    def static_clearance(self, params: EnvParams, level_id: jax.Array, xy: jax.Array,
                         reach: float | None = None) -> jax.Array:
        """m from `xy` to the nearest static obstacle of pool level `level_id` (occupied cells as boxes),
        exact up to `reach` m rounded up to whole cells and capped there. `reach` is static (it sizes the
        window); default `robot.clearance_range`, what the step measures (ValueError if the window is wider
        than the map)."""
        cfg = self.config
        res, size = cfg.map.resolution, cfg.map.size
        half = cfg.window_cells if reach is None else cfg.clearance_window(reach)
        n = 2 * half + 1
        if n > size:
            raise ValueError(f"clearance reach {reach} m needs a window of {n} cells, wider than map.size ({size})")
        r = jnp.clip(jnp.floor(xy[1] / res).astype(jnp.int32) - half, 0, size - n)
        c = jnp.clip(jnp.floor(xy[0] / res).astype(jnp.int32) - half, 0, size - n)
        window = jax.lax.dynamic_slice(params.pool.levels.occupied, (level_id, r, c), (1, n, n))[0]
        reach = (half - 1) * res
        return robot.static_clearance(window, jnp.stack([r, c]), xy, res, reach)

    def _track_plan(self, plan: planner.PlanBuffer, pose: jax.Array, index: jax.Array):
        """(index, metres) of the plan point closest to `pose` among `plan.search_window` points starting
        `plan.search_behind` before the previous `index`. Searching all `max_points` points of every
        environment every step cost ~30 % of the step (measured); the robot moves < 0.15 m per step."""
        cfg = self.config.plan
        first = jnp.clip(index - cfg.search_behind, 0, cfg.max_points - cfg.search_window)
        window = jax.lax.dynamic_slice(plan.points, (first, 0), (cfg.search_window, 2))
        d2 = jnp.sum((window - pose[:2]) ** 2, axis=-1)
        d2 = jnp.where(first + jnp.arange(cfg.search_window) < jnp.maximum(plan.length, 1), d2, jnp.inf)
        j = jnp.argmin(d2)
        return (first + j).astype(jnp.int32), jnp.sqrt(d2[j])

    def _follow_plan(self, plan: planner.PlanBuffer, plan_field_at, pose: jax.Array, index: jax.Array,
                     replan_distance: jax.Array):
        """(plan, index, metres, replanned) after the robot moved to `pose`.

        Beyond `replan_distance` from the plan, a new plan is traced from the robot's cell down the
        level's cost-to-go field, `plan.replan_cells_per_step` cells per step (so no step pays a full
        trace): the points near the robot, hence the subgoal, are right on the first step; waypoints
        farther ahead fill in over the next steps (padded with the last traced point meanwhile)."""
        cfg = self.config
        res, size = cfg.map.resolution, cfg.map.size
        index, distance = self._track_plan(plan, pose, index)
        replanned = distance > replan_distance
        plan = select_tree(replanned, planner.start_replan(plan, jnp.clip(pose[:2], 0.0, size * res - 1e-3), res), plan)
        plan = planner.extend_plan(plan, plan_field_at, (size, size), res, cfg.plan.replan_cells_per_step)
        index = jnp.where(replanned, 0, index)
        distance = jnp.where(replanned, jnp.hypot(*(plan.points[0] - pose[:2])), distance)
        return plan, index, distance, replanned

    def _approach_distance(self, params: EnvParams, plan_field_at, pose: jax.Array, straight: jax.Array,
                           previous: jax.Array) -> jax.Array:
        """f32 metres to the goal as the approach reward measures them: `straight` (the paper), or with
        `reward.approach_geodesic` along the planner's cost-to-go field on the known map; where that field
        has no finite value around the robot (inside the inflation), `previous`, so the step pays nothing."""
        cfg = self.config
        along = planner.field_distance(plan_field_at, (cfg.map.size, cfg.map.size), pose[:2], cfg.map.resolution)
        along = jnp.where(jnp.isfinite(along), along, previous)
        return jnp.where(params.reward.approach_geodesic, along, straight)

    def _observe(self, params: EnvParams, level_id: jax.Array, scan: jax.Array, pose: jax.Array,
                 plan: planner.PlanBuffer, plan_index: jax.Array, plan_field_at) -> jax.Array:
        cfg = self.config
        goal = params.pool.levels.goal[level_id]
        features = None
        if observations.uses_plan(cfg.agent):  # static: agent 2 pays nothing for the plan features
            path, length, i = plan.points, plan.length, plan_index
            features = observations.PlanFeatures(
                subgoal=planner.subgoal(path, length, i, params.subgoal_lookahead, goal),
                waypoints=planner.waypoints(path, length, i, cfg.plan.num_waypoints, cfg.plan.waypoint_spacing),
                plan_length=planner.way_left(plan, i, plan_field_at, cfg.map.resolution, cfg.map.size, goal))
        return observations.observe(cfg.agent, scan, pose, goal, features)

    def _reset_from_pool(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
        cfg = self.config
        k_level, k_crowd = jax.random.split(key)
        pool = params.pool
        drawn = (pool.cursor + params.pool_reserve
                 + hashrng.randint(hashrng.seed(k_level), 0, cfg.pool_size - params.pool_reserve)) % cfg.pool_size
        # A level whose generation failed has no usable start: take the next valid unreserved slot
        # instead (the drawn one if there is none). With every level valid this is the drawn one.
        slots = (drawn + jnp.arange(cfg.pool_size)) % cfg.pool_size
        usable = pool.levels.valid[slots] & ((slots - pool.cursor) % cfg.pool_size >= params.pool_reserve)
        level_id = jnp.where(jnp.any(usable), slots[jnp.argmax(usable)], drawn)
        return self.reset_on_level(k_crowd, params, level_id)

    def reset_on_level(self, key: jax.Array, params: EnvParams, level_id: jax.Array) -> tuple[jax.Array, EnvState]:
        """Start an episode on pool level `level_id` (fixed scenarios); `key` spawns the crowd."""
        cfg = self.config
        levels = params.pool.levels
        start, goal = levels.start[level_id], levels.goal[level_id]
        row = level_pool.stage_row(params.stages, levels.stage[level_id])
        crowd = crowd_lib.spawn(key, cfg.crowd.max_dynamic, params.crowd, levels.spawn_points[level_id],
                                row.dynamic, row.dynamic_speed_min, row.dynamic_speed_max)
        dx, dy = lidar.beam_directions(start[2], cfg.laser.num_beams)
        crowd_scan = lidar.circle_ranges(start[0], start[1], dx, dy, crowd.circles())
        scan = jnp.minimum(levels.start_scan[level_id], crowd_scan)
        scan = jnp.clip(scan, 0.0, cfg.laser.max_range)
        plan = planner.full_plan(levels.plan[level_id], levels.plan_length[level_id])
        _, _, plan_field_at = self._lookups(params, level_id)
        straight = jnp.hypot(goal[0] - start[0], goal[1] - start[1])
        state = EnvState(pose=start, velocity=jnp.zeros(2), crowd=crowd, level_id=level_id, step=jnp.int32(0),
                         goal_distance=self._approach_distance(params, plan_field_at, start, straight, straight),
                         plan=plan, plan_index=jnp.int32(0), plan_distance=self._track_plan(plan, start, 0)[1],
                         episode_return=jnp.float32(0.0), path_length=jnp.float32(0.0),
                         collisions=jnp.int32(0), in_collision=jnp.asarray(False))
        return self._observe(params, level_id, scan, start, plan, state.plan_index, plan_field_at), state

    def step_env(self, key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams):
        """One step without auto-reset (same return values as `step`, `info` without final_observation)."""
        cfg = self.config
        res = cfg.map.resolution
        levels = params.pool.levels
        lid = state.level_id
        laser_lookup, distance_at, plan_field_at = self._lookups(params, lid)

        command = robot.clip_action(jnp.asarray(action, jnp.float32), params.robot)
        pose = robot.integrate(state.pose, command, params.robot.dt)
        # A command that is not finite (a diverged policy, a planner's NaN) is a collision that leaves the
        # robot where it was, so that no NaN reaches the state, the reward or the clearance.
        finite = jnp.all(jnp.isfinite(pose))
        pose = jnp.where(finite, pose, state.pose)
        crowd = crowd_lib.step(key, state.crowd, params.crowd, levels.spawn_points[lid], distance_at, res,
                               params.robot.dt)
        circles = crowd.circles()
        static_clear = self.static_clearance(params, lid, pose[:2])
        crowd_clear = robot.crowd_clearance(pose[:2], circles)
        collision = (static_clear < params.robot.radius) | (crowd_clear < params.robot.radius) | ~finite
        # Evaluation mode: the bumper refuses a colliding move and the episode goes on.
        stopped = (params.eval_mode & collision) | ~finite
        pose = jnp.where(stopped, state.pose, pose)
        command = jnp.where(stopped, 0.0, command)
        goal = levels.goal[lid]
        goal_distance = jnp.hypot(goal[0] - pose[0], goal[1] - pose[1])
        success = (goal_distance < params.robot.goal_radius) & ~collision

        scan, laser_iters = lidar.cast(laser_lookup, (cfg.map.size, cfg.map.size), res, pose, cfg.laser.num_beams,
                                       cfg.laser.max_range, cfg.laser.max_march_iters, circles)
        plan, plan_index, plan_distance, replanned = self._follow_plan(
            state.plan, plan_field_at, pose, state.plan_index, params.replan_distance)
        obs = self._observe(params, lid, scan, pose, plan, plan_index, plan_field_at)
        # A re-plan moves the plan to the robot: no plan-approach reward for that jump.
        prev_plan_distance = jnp.where(replanned, plan_distance, state.plan_distance)
        approach_distance = self._approach_distance(params, plan_field_at, pose, goal_distance, state.goal_distance)
        alignment = _plan_alignment(plan, plan_index, pose, goal, params.reward.follow_plan_heading_points)
        terms = rewards.reward_terms(params.reward, state.goal_distance, approach_distance, success, collision,
                                     jnp.minimum(static_clear, crowd_clear), prev_plan_distance, plan_distance,
                                     command, state.velocity[1], alignment)
        reward = sum(terms.values())
        step = state.step + 1
        terminated = success | (collision & ~params.eval_mode)
        truncated = (step >= params.max_steps) & ~terminated
        next_state = EnvState(pose=pose, velocity=command, crowd=crowd, level_id=lid, step=step,
                              goal_distance=approach_distance, plan=plan, plan_index=plan_index,
                              plan_distance=plan_distance,
                              episode_return=state.episode_return + reward,
                              path_length=state.path_length
                              + jnp.hypot(pose[0] - state.pose[0], pose[1] - state.pose[1]),
                              collisions=state.collisions + (collision & ~state.in_collision), in_collision=collision)
        info = {
            "success": success,
            "collision": collision,
            "timeout": truncated,
            "reward_terms": terms,
            "episode_return": next_state.episode_return,
            "episode_length": step,
            "laser_iterations": laser_iters,
            "replanned": replanned,
            # m from the robot centre to the nearest obstacle, at the attempted pose (before a refused move
            # is undone); static obstacles count up to (window_cells - 1) x resolution, robot.clearance_range
            # rounded up to whole cells (0.4 m by default), and read that cap when farther, since the reward
            # terms need no more.
            "clearance": jnp.minimum(static_clear, crowd_clear),
            "collisions": next_state.collisions,
        }
        return obs, next_state, reward, terminated, truncated, info


def check_pool(pool: LevelPool, stage, cfg: EnvConfig) -> None:
    """Raise RuntimeError if a level of a freshly built pool is invalid (host-side check)."""
    invalid = int(jnp.sum(~pool.levels.valid))
    if invalid:
        raise RuntimeError(f"{invalid} levels of stage {stage} have no start reaching the goal after "
                           f"{cfg.map.max_generation_attempts} attempts: the stage table asks for too many "
                           "obstacles or goal distances the map cannot hold")


def level_numbers(params: EnvParams) -> LevelNumbers:
    """What level generation reads of `params`: the stage table, the map settings, the robot's radius
    and the crowd's clearance from the start."""
    return LevelNumbers(stages=params.stages, map=params.map, robot_radius=params.robot.radius,
                        crowd_clearance=params.crowd.robot_clearance)


@functools.lru_cache(maxsize=None)
def pool_builder(cfg: EnvConfig):
    """The compiled pool builder of `cfg` (one per config): `(key, level numbers, stage) -> LevelPool` of
    `cfg.pool_size` fresh levels (`level_numbers(params)`). The numbers and stage are arguments, not
    constants (XLA would otherwise constant-fold map generation), so every stage, stage table, map
    setting and seed shares one compiled program, and configs that differ in numbers only share it
    through the XLA cache."""
    return jax.jit(lambda key, numbers, stage: level_pool.build_pool(key, cfg, numbers, stage))


@functools.lru_cache(maxsize=None)
def map_pool_builder(cfg: EnvConfig):
    """The compiled builder of `NavEnv.params_on_map` and map scenarios: `(key, level numbers, stage,
    grids) -> LevelPool` of `cfg.pool_size` levels on the one map `grids`."""
    return jax.jit(lambda key, numbers, stage, grids: level_pool.build_pool(key, cfg, numbers, stage, grids))


@functools.lru_cache(maxsize=None)
def _replace_levels_jit(cfg: EnvConfig, batch: int):
    """One compiled `level_pool.replace_levels` loop per config and batch, shared by `refresh_pool` and
    `rebuild_pool`."""
    return jax.jit(lambda pool, keys, count, first_slot, numbers, stage: level_pool.replace_levels(
        pool, keys, count, first_slot, cfg, numbers, stage, batch))


def rebuild_pool(env: NavEnv, key: jax.Array, params: EnvParams, stage: jax.Array,
                 batch: int = level_pool.GENERATION_BATCH) -> EnvParams:
    """Params with the whole pool rebuilt for `stage` (jittable; a curriculum stage switch): the levels
    a fresh pool (`level_pool.build_pool`) draws from `key`, the cursor at slot 0. `batch` levels are
    generated side by side (memory against speed; it changes no level)."""
    size = env.config.pool_size
    pool = _replace_levels_jit(env.config, batch)(params.pool, jax.random.split(key, size), jnp.int32(size),
                                                  jnp.int32(0), level_numbers(params), stage)
    return params._replace(pool=pool, stage=jnp.asarray(stage, jnp.int32))


def refresh_pool(env: NavEnv, key: jax.Array, params: EnvParams, count: int,
                 batch: int = level_pool.GENERATION_BATCH) -> EnvParams:
    """Params with the `count` pool levels next in line (round robin from the pool's cursor) replaced by
    fresh ones of `params.stage` (jittable): the first `count` levels a rebuild from `key` would draw.
    It runs the compiled program of `rebuild_pool` with the same `batch`, whatever the count."""
    size = env.config.pool_size
    if not 0 <= count <= size:
        raise ValueError(f"refresh_pool: count={count} must lie in 0..pool_size ({size})")
    pool = _replace_levels_jit(env.config, batch)(params.pool, jax.random.split(key, size), jnp.int32(count),
                                                  params.pool.cursor, level_numbers(params), params.stage)
    return params._replace(pool=pool)


def make(agent: int = 2, stage: int = 1, **overrides: Any) -> tuple[NavEnv, EnvParams]:
    """Build `(env, params)`: `overrides` are setting names (`num_beams=180`, `crowd.max_dynamic=8`)."""
    cfg = EnvConfig().replace(agent=agent, stage=stage, **overrides).validate()
    env = NavEnv(cfg)
    return env, env.default_params()
