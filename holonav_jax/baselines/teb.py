"""TEB-like ("TEB-like (JAX)"): a timed elastic band optimised by Levenberg-Marquardt, jitted and vmappable.

The band is `num_poses` poses s_i = (x_i, y_i, theta_i) and the time intervals dT_i between them. The
first pose is the robot's, the last position the local goal on the global plan (`lookahead` m ahead;
its heading starts along the plan and is free, as the task has no goal orientation). Every control
step the interior poses, the last heading and the intervals are optimised for `iterations`
Levenberg-Marquardt iterations (each, as g2o's, retrying with more damping until the cost falls, at most
`max_trials` times) on TEB's penalties (Rösmann et al. 2012/2017, `teb_local_planner` edges), each a
residual sqrt(weight) * penalty:

    time            dT_i                                                   (weight_optimaltime)
    kinematics      (cos th_i + cos th_i+1) dy - (sin th_i + sin th_i+1) dx  (weight_kinematics_nh)
                    max(0, -(dx cos th_i + dy sin th_i))                   (weight_kinematics_forward_drive)
    velocity        v_i = sign * |chord| / dT_i outside [-v_back, v_max],   (weight_max_vel_x)
                    omega_i = dtheta / dT_i outside [-omega_max, omega_max] (weight_max_vel_theta)
    acceleration    (v_i+1 - v_i) / ((dT_i + dT_i+1) / 2), and from the odometry velocity for the first
                    segment, outside the limits                             (weight_acc_lim_x / _theta)
    obstacle        footprint clearance below min_obstacle_dist             (weight_obstacle)
                    footprint clearance below inflation_dist                (weight_inflation)

with TEB's `penaltyBoundToInterval` / `penaltyBoundFromBelow` and `penalty_epsilon`. The clearance of
a pose is the distance to the nearest scan hit (the local obstacle layer) or known obstacle (bilinear in
the known map's distance field, so it has a gradient) minus the robot radius. The command is the first
segment's velocity (v = chord / dT_0, omega = dtheta / dT_0), clipped to the robot's limits.

Homotopy classes, approximated: besides the warm-started band (the previous step's winner with the
poses the robot passed dropped) `num_bands - 1` fresh bands start on the plan, laterally offset by
+- `band_offset` (scaled down when the local goal is closer than `lookahead`). All are optimised in
parallel; the cheapest wins, a fresh one only if it is cheaper than the warm one by `switch_hysteresis`.

What real TEB has and this does not: band resizing (here the size is fixed and dT adapts), g2o's sparse
solver (here a dense (4N) x (4N) system), polygon obstacles from costmap_converter (here scan points and
the known map's distance field), the exact homotopy graph search, and weight adaptation over outer
iterations. Defaults: TEB's (TebLocalPlannerReconfigure.cfg) except where our robot or arena-rosnav's
configuration differ (noted per field).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from holonav_jax import robot as robot_lib
from holonav_jax.baselines import common
from holonav_jax.config import RobotConfig
from holonav_jax.env import EnvParams, EnvState, NavEnv


@dataclasses.dataclass(frozen=True)
class TEBConfig:
    num_poses: int = 12  # fixed band size (TEB: resized around dt_ref; 3 m / 0.3 s ~ 10-12 poses)
    min_dt: float = 0.02  # s, the shortest initial time interval (TEB's dt_ref 0.3 sets the band's resolution)
    lookahead: float = 3.0  # m, max_global_plan_lookahead_dist (TEB default, arena)
    iterations: int = 10  # LM iterations per control step (TEB: 4 outer x 5 inner; arena AIO 3 x 3)
    num_bands: int = 3  # candidate bands (warm + plan + offsets); arena AIO runs homotopy planning
    band_offset: float = 0.6  # m, lateral offset of the fresh alternative bands, chosen
    switch_hysteresis: float = 0.9  # a fresh band replaces the warm one below this cost ratio, chosen
    v_back: float = 0.1  # m/s, max_vel_x_backwards (TEB 0.2; our robot has no reverse, commands clip at 0)
    acc_lim_x: float = 2.5  # m/s^2, as the DWA preset (TEB default 0.5 is for a slower robot)
    acc_lim_theta: float = 3.2  # rad/s^2, as the DWA preset
    # m footprint clearance (TEB default 0.5, arena AIO 0.3). Chosen smaller: our goals can lie ~0.25 m
    # (footprint) from a wall, and a larger margin keeps the band from ever reaching them.
    min_obstacle_dist: float = 0.15
    inflation_dist: float = 0.6  # m, TEB default
    # Chosen (TEB's default is 0.1): with v_back 0.1 m/s, TEB itself warns when penalty_epsilon >= the
    # backward speed limit, and a smaller margin lets the band use more of the speed limits.
    penalty_epsilon: float = 0.05
    weight_optimaltime: float = 1.0
    weight_kinematics_nh: float = 1000.0
    weight_kinematics_forward_drive: float = 1000.0  # TEB docs: ~1000 forbids reversing (our robot cannot; TEB 1)
    weight_max_vel_x: float = 2.0
    weight_max_vel_theta: float = 1.0
    weight_acc_lim_x: float = 1.0
    weight_acc_lim_theta: float = 1.0
    weight_obstacle: float = 50.0
    weight_inflation: float = 0.1
    damping: float = 1e-2  # initial LM damping (relative to diag(J^T J))
    damping_factor: float = 3.0  # LM damping x this on a rejected step, / this on an accepted one, chosen
    # damped steps an LM iteration tries before it gives up (g2o's maxTrialsAfterFailure, its default 10);
    # 1 makes every rejected step cost an iteration (this planner before 2026-12-21)
    max_trials: int = 10
    # log s: the band's time intervals are kept within [e^log_interval_min, e^log_interval_max] = [6.7 ms,
    # 2.7 s], chosen
    log_interval_min: float = -5.0
    log_interval_max: float = 1.0
    warm_start_distance: float = 1.0  # m: the last band warm-starts only if it ended this near the new goal
    # 1/m, sharpness of the smooth sign of a chord's forward motion (TEB's fast_sigmoid-like; ~1 cm scale)
    forward_sign_sharpness: float = 100.0


# "g2o": the default (retrying LM iterations, as TEB's solver); "single_trial": every rejected LM step
# costs an iteration (this planner before 2026-12-21; about 3x cheaper to evaluate).
PRESETS = {"g2o": TEBConfig(), "single_trial": TEBConfig(max_trials=1)}


class TEBState(NamedTuple):
    band: jax.Array  # f32[N, 3] the last chosen band (poses)
    log_dt: jax.Array  # f32[N - 1] its time intervals, log s
    valid: jax.Array  # bool: the band can warm-start the next step


def _bound_to_interval(x, lo, hi, eps):
    """TEB's penaltyBoundToInterval: how far `x` is outside [lo + eps, hi - eps]."""
    return jnp.maximum(x - (hi - eps), 0.0) + jnp.maximum((lo + eps) - x, 0.0)


def _bound_from_below(x, lo, eps):
    """TEB's penaltyBoundFromBelow: how far `x` is below lo + eps."""
    return jnp.maximum((lo + eps) - x, 0.0)


def bilinear(field: jax.Array, xy: jax.Array, resolution: float) -> jax.Array:
    """f32[...]: `field` (H, W, values at cell centres) at world points `xy` (..., 2), clamped to the edge."""
    h, w = field.shape
    u = xy[..., 0] / resolution - 0.5
    v = xy[..., 1] / resolution - 0.5
    c0 = jnp.clip(jnp.floor(u), 0, w - 2)
    r0 = jnp.clip(jnp.floor(v), 0, h - 2)
    fu = jnp.clip(u - c0, 0.0, 1.0)
    fv = jnp.clip(v - r0, 0.0, 1.0)
    c0i, r0i = c0.astype(jnp.int32), r0.astype(jnp.int32)
    f00, f01 = field[r0i, c0i], field[r0i, c0i + 1]
    f10, f11 = field[r0i + 1, c0i], field[r0i + 1, c0i + 1]
    return (1 - fv) * ((1 - fu) * f00 + fu * f01) + fv * ((1 - fu) * f10 + fu * f11)


def _pose_count(z: jax.Array) -> int:
    """N, the band's pose count, of the band vector z (see `pack`: 3 (N - 2) + 1 + (N - 1) = 4N - 6)."""
    return (z.shape[0] + 6) // 4


def pack(band: jax.Array, log_dt: jax.Array) -> jax.Array:
    """f32[4N - 6] z = (interior poses (N-2) x 3, last heading, log dT (N-1)): what the optimiser moves.
    The first pose (the robot) and the last position (the local goal) are fixed; the final heading is
    free, as the task has no goal orientation."""
    return jnp.concatenate([band[1:-1].reshape(-1), band[-1, 2:], log_dt])


def unpack(z: jax.Array, start: jax.Array, end_xy: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(poses f32[N, 3] (m, m, rad), log dT f32[N - 1] (log s)) of z, `start` the first pose and `end_xy`
    the last position."""
    n = _pose_count(z)
    n_pose = 3 * (n - 2) + 1
    interior = z[: 3 * (n - 2)].reshape(n - 2, 3)
    last = jnp.concatenate([end_xy, z[n_pose - 1: n_pose]])
    return jnp.concatenate([start[None], interior, last[None]], axis=0), z[n_pose:]


def band_velocities(poses: jax.Array, dts: jax.Array, forward_sign_sharpness: float):
    """(v f32[N - 1] m/s, omega f32[N - 1] rad/s) of each segment of the band: v the chord over dT with a
    smooth sign of its forward motion along the segment's first heading, omega the heading change over dT."""
    chord = poses[1:, :2] - poses[:-1, :2]
    th = poses[:, 2]
    forward = chord[:, 0] * jnp.cos(th[:-1]) + chord[:, 1] * jnp.sin(th[:-1])
    dist = jnp.sqrt(jnp.sum(chord**2, axis=-1) + 1e-9)
    v = jnp.tanh(forward_sign_sharpness * forward) * dist / dts
    w = robot_lib.wrap_angle(th[1:] - th[:-1]) / dts
    return v, w


def band_residuals(z: jax.Array, start: jax.Array, end_xy: jax.Array, v0: jax.Array, w0: jax.Array,
                   clearance_of, cfg: TEBConfig, rc: RobotConfig) -> jax.Array:
    """f32[...]: the weighted residual vector of the band `z` (see `pack`; each block sqrt(weight) x TEB's
    penalty, in the order of the module docstring), `start` the robot's pose, `end_xy` the local goal,
    (`v0`, `w0`) the robot's velocity (m/s, rad/s; the first segment's acceleration starts from it) and
    `clearance_of` (K, 2) -> (K,) the distance (m) from points to the nearest obstacle."""
    eps = cfg.penalty_epsilon
    poses, log_dt = unpack(z, start, end_xy)
    dts = jnp.exp(log_dt)
    interior = poses[1:-1]
    chord = poses[1:, :2] - poses[:-1, :2]
    th = poses[:, 2]
    c, s = jnp.cos(th), jnp.sin(th)
    nh = (c[:-1] + c[1:]) * chord[:, 1] - (s[:-1] + s[1:]) * chord[:, 0]
    forward = chord[:, 0] * c[:-1] + chord[:, 1] * s[:-1]
    v, w = band_velocities(poses, dts, cfg.forward_sign_sharpness)
    v_all = jnp.concatenate([v0[None], v])
    w_all = jnp.concatenate([w0[None], w])
    dt_pairs = jnp.concatenate([dts[:1], 0.5 * (dts[:-1] + dts[1:])])
    acc_v = (v_all[1:] - v_all[:-1]) / dt_pairs
    acc_w = (w_all[1:] - w_all[:-1]) / dt_pairs
    clearance = clearance_of(interior[:, :2]) - rc.radius
    sq = jnp.sqrt
    return jnp.concatenate([
        sq(cfg.weight_optimaltime) * dts,
        sq(cfg.weight_kinematics_nh) * nh,
        sq(cfg.weight_kinematics_forward_drive) * jnp.maximum(-forward, 0.0),
        sq(cfg.weight_max_vel_x) * _bound_to_interval(v, -cfg.v_back, rc.v_max, eps),
        sq(cfg.weight_max_vel_theta) * _bound_to_interval(w, -rc.omega_max, rc.omega_max, eps),
        sq(cfg.weight_acc_lim_x) * _bound_to_interval(acc_v, -cfg.acc_lim_x, cfg.acc_lim_x, eps),
        sq(cfg.weight_acc_lim_theta) * _bound_to_interval(acc_w, -cfg.acc_lim_theta, cfg.acc_lim_theta, eps),
        sq(cfg.weight_obstacle) * _bound_from_below(clearance, cfg.min_obstacle_dist, eps),
        sq(cfg.weight_inflation) * _bound_from_below(clearance, cfg.inflation_dist, 0.0),
    ])


class Optimised(NamedTuple):
    z: jax.Array  # the band vector after the iterations (see `pack`)
    cost: jax.Array  # f32: its sum of squared residuals
    accepted: jax.Array  # int32: iterations whose step lowered the cost (at most `iterations`)
    trials: jax.Array  # int32: damped steps tried over all iterations (at most iterations x max_trials)


def optimise(z: jax.Array, residuals_of, cfg: TEBConfig) -> Optimised:
    """`cfg.iterations` Levenberg-Marquardt iterations on `residuals_of(z)` from z (see `Optimised`). As
    in g2o (TEB's solver), an iteration linearises once and tries damped steps, the damping x
    `damping_factor` after each one that does not lower the cost, until one does or `max_trials` have
    failed (then z stays); an accepted step divides the damping by the factor. So the cost never rises.
    The log intervals are clipped to [log_interval_min, log_interval_max]."""
    n_pose = 3 * (_pose_count(z) - 2) + 1  # the log intervals start here
    f = residuals_of

    def iteration(carry, _):
        z, cost, mu = carry
        r = f(z)
        jac = jax.jacfwd(f)(z)
        jtj = jac.T @ jac
        grad = jac.T @ r

        def trial(state):
            _, _, mu, tries, _ = state
            lhs = jtj + mu * jnp.diag(jnp.diag(jtj)) + 1e-6 * jnp.eye(z.shape[0])
            candidate = z - jnp.linalg.solve(lhs, grad)
            candidate = candidate.at[n_pose:].set(jnp.clip(candidate[n_pose:], cfg.log_interval_min,
                                                                 cfg.log_interval_max))
            new_cost = jnp.sum(f(candidate) ** 2)
            better = jnp.isfinite(new_cost) & (new_cost < cost)
            return (jnp.where(better, candidate, z), jnp.where(better, new_cost, cost),
                    jnp.where(better, mu / cfg.damping_factor, mu * cfg.damping_factor), tries + 1, better)

        def again(state):
            return ~state[4] & (state[3] < cfg.max_trials)

        z, cost, mu, tries, accepted = jax.lax.while_loop(
            again, trial, (z, cost, mu, jnp.int32(0), jnp.asarray(False)))
        return (z, cost, mu), (accepted, tries)

    cost0 = jnp.sum(f(z) ** 2)
    (z, cost, _), (accepted, tries) = jax.lax.scan(iteration, (z, cost0, jnp.float32(cfg.damping)), None,
                                                   length=cfg.iterations)
    return Optimised(z, cost, jnp.sum(accepted.astype(jnp.int32)), jnp.sum(tries))


def band_along(pose: jax.Array, pts: jax.Array, end: jax.Array, offset: jax.Array, num_poses: int,
               v_max: float, min_dt: float) -> tuple[jax.Array, jax.Array]:
    """(poses f32[N, 3], log dT f32[N - 1]): N poses spaced evenly along the polyline `pts` (M, 2) from its
    point nearest the robot to its point nearest `end`, the first pose the robot's and the last `end`;
    pushed `offset` m sideways (a sine bump, zero at both ends); headings along the band; dT the time
    at `v_max` (at least `min_dt` s)."""
    n = num_poses
    seg = jnp.linalg.norm(pts[1:] - pts[:-1], axis=-1)
    cum = jnp.concatenate([jnp.zeros(1), jnp.cumsum(seg)]) + 1e-6 * jnp.arange(pts.shape[0])  # increasing
    s0 = cum[jnp.argmin(jnp.linalg.norm(pts - pose[:2], axis=-1))]
    s1 = jnp.maximum(cum[jnp.argmin(jnp.linalg.norm(pts - end[:2], axis=-1))], s0)
    s = jnp.linspace(s0, s1, n)
    xy = jnp.stack([jnp.interp(s, cum, pts[:, 0]), jnp.interp(s, cum, pts[:, 1])], axis=-1)
    xy = xy.at[0].set(pose[:2]).at[-1].set(end[:2])
    chord = end[:2] - pose[:2]
    normal = jnp.stack([-chord[1], chord[0]]) / jnp.maximum(jnp.linalg.norm(chord), 1e-6)
    xy = xy + offset * jnp.sin(jnp.pi * jnp.linspace(0.0, 1.0, n))[:, None] * normal
    d = jnp.diff(xy, axis=0)
    th = jnp.concatenate([pose[2:], jnp.arctan2(d[1:, 1], d[1:, 0]), end[2:]])
    log_dt = jnp.log(jnp.maximum(jnp.linalg.norm(d, axis=-1) / v_max, min_dt))
    return jnp.concatenate([xy, th[:, None]], axis=-1), log_dt


def make(env: NavEnv, cfg: TEBConfig = TEBConfig()):
    """(prepare, init, act) of the TEB-like planner for `env` (see `evaluate.Policy`)."""
    rc = env.config.robot
    res = env.config.map.resolution
    n = cfg.num_poses

    def init(batch: int) -> TEBState:
        return TEBState(band=jnp.zeros((batch, n, 3)), log_dt=jnp.zeros((batch, n - 1)),
                        valid=jnp.zeros(batch, bool))

    def residuals(z, start, end_xy, v0, w0, clearance_of):
        return band_residuals(z, start, end_xy, v0, w0, clearance_of, cfg, rc)

    def initial_band(pose, pts, end, offset):
        return band_along(pose, pts, end, offset, n, rc.v_max, cfg.min_dt)

    def act(ctx: common.Context, st: TEBState, obs: jax.Array, state: EnvState, params: EnvParams):
        scan = obs[: env.config.laser.num_beams]
        view = common.local_view(env, params, state, scan, cfg.lookahead)
        pose = state.pose
        # The local goal's heading: along the plan around it (towards it from the robot at the goal).
        k = jnp.argmin(jnp.linalg.norm(view.plan - view.local_goal, axis=-1))
        along = view.plan[jnp.minimum(k + 1, common.PLAN_WINDOW - 1)] - view.plan[jnp.maximum(k - 1, 0)]
        along = jnp.where(jnp.linalg.norm(along) > 1e-3, along, view.local_goal - pose[:2])
        end = jnp.concatenate([view.local_goal, jnp.arctan2(along[1], along[0])[None]])
        known = ctx.known_distance[state.level_id]

        def clearance_of(xy):  # metres to the nearest scan hit or known obstacle, with a gradient
            d2 = common.squared_distances(xy, view.hits)
            nearest = view.hits[jnp.argmin(jax.lax.stop_gradient(d2), axis=1)]
            d_scan = jnp.sqrt(jnp.sum((xy - nearest) ** 2, axis=-1) + 1e-9)
            return jnp.minimum(d_scan, bilinear(known, xy, res))

        sides = jnp.array([1.0, -1.0] * cfg.num_bands)[: cfg.num_bands - 1]  # left, right, left, ...
        # Offsets shrink with the band (near the goal a 0.6 m detour is no alternative, just noise).
        reach = jnp.minimum(jnp.linalg.norm(end[:2] - pose[:2]) / cfg.lookahead, 1.0)
        fresh = jax.vmap(lambda o: initial_band(pose, view.plan, end, o))(cfg.band_offset * reach * sides)
        centre_band, centre_dt = initial_band(pose, view.plan, end, 0.0)
        # Warm start: the previous band without the poses the robot has passed, resampled to N poses.
        warm_pts = jnp.concatenate([st.band[:, :2], end[None, :2]], axis=0)
        kept_band, kept_dt = initial_band(pose, warm_pts, end, 0.0)
        warm_ok = st.valid & (jnp.linalg.norm(st.band[-1, :2] - end[:2]) < cfg.warm_start_distance)
        warm_band = jnp.where(warm_ok, kept_band, centre_band)
        warm_dt = jnp.where(warm_ok, kept_dt, centre_dt)
        bands = jnp.concatenate([warm_band[None], fresh[0]], axis=0)
        dts = jnp.concatenate([warm_dt[None], fresh[1]], axis=0)
        z0 = jax.vmap(pack)(bands, dts)
        v0, w0 = state.velocity[0], state.velocity[1]
        z, cost, _, _ = jax.vmap(lambda x: optimise(
            x, lambda y: residuals(y, pose, end[:2], v0, w0, clearance_of), cfg))(z0)
        ratio = jnp.concatenate([jnp.ones(1), cost[1:] / jnp.maximum(cost[0], 1e-9)])
        best = jnp.where(jnp.min(ratio) < cfg.switch_hysteresis, jnp.argmin(ratio), 0)
        band, log_dt = unpack(z[best], pose, end[:2])
        chord = band[1, :2] - pose[:2]
        forward = chord[0] * jnp.cos(pose[2]) + chord[1] * jnp.sin(pose[2])
        dt0 = jnp.exp(log_dt[0])
        v = jnp.sign(forward) * jnp.linalg.norm(chord) / dt0
        w = robot_lib.wrap_angle(band[1, 2] - pose[2]) / dt0
        action = jnp.stack([jnp.clip(v, rc.v_min, rc.v_max), jnp.clip(w, -rc.omega_max, rc.omega_max)])
        return action, TEBState(band=band, log_dt=log_dt, valid=jnp.asarray(True))

    return common.prepare, init, act
