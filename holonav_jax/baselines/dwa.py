"""DWA with ROS `dwa_local_planner` semantics, jitted and vmappable.

Per control step: the dynamic window (current velocity +- acceleration limit x control period, inside
the velocity limits), a grid of `(vx_samples + 1) x (vth_samples + 1)` (v, omega) samples (each
window's even grid plus 0 when the window spans it, as ROS does), constant-velocity arcs over
`sim_time`, and per sample the cost

    path_distance_bias * (distance of the arc's end to the global plan, m)            (path)
  + goal_distance_bias * (distance of the arc's end to the local goal, m)           (goal)
  + path_distance_bias * (same for the "nose" forward_point_distance ahead, m)      (alignment)
  + goal_distance_bias * (same for the nose, m)                                     (goal front)
  + occdist_scale * (max costmap cost along the arc, 0..252)                        (obstacle)

where the costmap cost of a point at clearance d is 252 * exp(-cost_scaling_factor * (d - r)) inside
`inflation_radius` (costmap_2d's inflation) and an arc whose clearance drops to the robot radius r is
illegal. The lowest legal cost wins; when none is legal the robot turns in place towards the local goal
(a minimal recovery behaviour; ROS would run its recovery behaviours).

Differences from ROS, on purpose: path and goal distances are Euclidean (to the plan points ahead and
to the local goal) instead of ROS's 4-connected wavefronts over the local costmap; the local obstacle
layer is the current scan's hit points plus the known map (no persistence); the oscillation and
twirling critics are left out; the goal-front critic pulls the nose to the local goal itself (ROS moves
that target `forward_point_distance` further along the robot-to-goal direction); goal-front and
alignment are switched off within `nose_off_distance` of the goal (ROS switches alignment off close to
the goal). Costs in ROS are cells x bias x resolution = bias x metres, so the ROS weights carry over
unchanged. (The robot's numbers come from `env.config.robot`, see `common`.)
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from holonav_jax.baselines import common
from holonav_jax.env import EnvParams, EnvState, NavEnv


@dataclasses.dataclass(frozen=True)
class DWAConfig:
    sim_time: float = 0.8  # s, arena-rosnav TurtleBot3 (ROS default 1.7)
    sim_points: int = 8  # points checked along each arc (fixed count for jit)
    vx_samples: int = 20  # arena (ROS default 3)
    vth_samples: int = 40  # arena (ROS default 20)
    path_distance_bias: float = 32.0  # arena (ROS default 0.6)
    goal_distance_bias: float = 20.0  # arena (ROS default 0.8)
    occdist_scale: float = 0.02  # arena (ROS default 0.01)
    acc_lim_x: float = 2.5  # m/s^2, ROS / arena
    acc_lim_theta: float = 3.2  # rad/s^2, ROS / arena
    inflation_radius: float = 0.55  # m, costmap_2d default
    cost_scaling_factor: float = 10.0  # costmap_2d default
    local_goal_distance: float = 2.0  # m along the plan: the plan's exit from a ~4 m local costmap
    forward_point_distance: float = 0.325  # m, ROS / arena (the "nose" of goal-front and alignment)
    nose_off_distance: float = 1.0  # m from the goal within which goal-front and alignment are off, chosen


PRESETS = {
    "arena": DWAConfig(),
    "ros": DWAConfig(sim_time=1.7, sim_points=17, vx_samples=3, vth_samples=20, path_distance_bias=0.6,
                     goal_distance_bias=0.8, occdist_scale=0.01),
}


class DWAState(NamedTuple):
    pass


def window_samples(lo: jax.Array, hi: jax.Array, num: int) -> jax.Array:
    """f32[num + 1]: `num` evenly spaced velocities from `lo` to `hi`, and 0 clipped to [lo, hi].

    ROS's velocity iterator adds 0 when the window spans it, so that DWA can drive straight and stop; an
    even grid around 0 skips it. When the window does not span 0 the extra sample repeats an end one (a
    duplicate candidate, which changes no choice).
    """
    return jnp.append(lo + (hi - lo) * jnp.linspace(0.0, 1.0, num), jnp.clip(0.0, lo, hi))


def make(env: NavEnv, cfg: DWAConfig = DWAConfig()):
    """(prepare, init, act) of the DWA planner for `env` (see `evaluate.Policy`)."""
    robot = env.config.robot
    dt = robot.dt  # the control period: one command per environment step

    def init(_batch: int) -> DWAState:
        return DWAState()

    def act(ctx: common.Context, st: DWAState, obs: jax.Array, state: EnvState, params: EnvParams):
        scan = obs[: env.config.laser.num_beams]
        view = common.local_view(env, params, state, scan, cfg.local_goal_distance)
        v0, w0 = state.velocity[0], state.velocity[1]
        v_lo = jnp.maximum(robot.v_min, v0 - cfg.acc_lim_x * dt)
        v_hi = jnp.minimum(robot.v_max, v0 + cfg.acc_lim_x * dt)
        w_lo = jnp.maximum(-robot.omega_max, w0 - cfg.acc_lim_theta * dt)
        w_hi = jnp.minimum(robot.omega_max, w0 + cfg.acc_lim_theta * dt)
        vs = window_samples(v_lo, v_hi, cfg.vx_samples)
        ws = window_samples(w_lo, w_hi, cfg.vth_samples)
        v, w = (a.reshape(-1) for a in jnp.meshgrid(vs, ws, indexing="ij"))
        times = cfg.sim_time * jnp.arange(1, cfg.sim_points + 1) / cfg.sim_points
        points = common.arcs(state.pose, v, w, times)  # [K, T, 2]
        clearance = common.obstacle_distance(ctx, env, state.level_id, view, points)
        legal = jnp.all(clearance > robot.radius, axis=-1)
        cost_map = jnp.where(clearance < cfg.inflation_radius,
                             252.0 * jnp.exp(-cfg.cost_scaling_factor * (clearance - robot.radius)), 0.0)
        end = points[:, -1]
        heading = state.pose[2] + w * cfg.sim_time
        nose = end + cfg.forward_point_distance * jnp.stack([jnp.cos(heading), jnp.sin(heading)], axis=-1)
        # Near the goal a nose past it pulls the robot back (ROS switches alignment off there too).
        near_goal = jnp.linalg.norm(view.goal - state.pose[:2]) < cfg.nose_off_distance
        nose_scale = jnp.where(near_goal, 0.0, 1.0)
        total = (cfg.path_distance_bias * (common.path_distance(view, end)
                                           + nose_scale * common.path_distance(view, nose))
                 + cfg.goal_distance_bias * (jnp.linalg.norm(end - view.local_goal, axis=-1)
                                             + nose_scale * jnp.linalg.norm(nose - view.local_goal, axis=-1))
                 + cfg.occdist_scale * jnp.max(cost_map, axis=-1))
        total = jnp.where(legal, total, jnp.inf)
        best = jnp.argmin(total)
        to_goal = view.local_goal - state.pose[:2]
        bearing = jnp.arctan2(to_goal[1], to_goal[0]) - state.pose[2]
        bearing = jnp.arctan2(jnp.sin(bearing), jnp.cos(bearing))
        recovery = jnp.stack([0.0, jnp.sign(bearing) * robot.omega_max])
        action = jnp.where(jnp.any(legal), jnp.stack([v[best], w[best]]), recovery)
        return action, st

    return common.prepare, init, act
