"""The TEB-like planner's pieces against hand-computed values (its driving is checked in test_evaluate, its
choice of band and command in test_classic_planners)."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from holonav_jax.baselines import common, teb
from holonav_jax.config import RobotConfig


def test_penalties_follow_teb_definitions():
    # penaltyBoundToInterval(x, lo, hi, eps): distance outside [lo + eps, hi - eps], 0 inside.
    x = jnp.array([-2.0, -0.96, 0.0, 0.94, 0.96, 1.5])
    np.testing.assert_allclose(teb._bound_to_interval(x, -1.0, 1.0, 0.05), [1.05, 0.01, 0.0, 0.0, 0.01, 0.55],
                               atol=1e-6)
    # penaltyBoundFromBelow(x, lo, eps): how far below lo + eps, 0 above.
    np.testing.assert_allclose(teb._bound_from_below(jnp.array([0.0, 0.3, 0.35, 1.0]), 0.3, 0.05),
                               [0.35, 0.05, 0.0, 0.0], atol=1e-6)


def test_bilinear_is_exact_on_a_linear_field_and_matches_cell_centres():
    res = 0.1
    rows, cols = np.mgrid[0:20, 0:30]
    # Values at cell centres of the linear function f(x, y) = 2x - 3y + 1.
    field = 2.0 * (cols + 0.5) * res - 3.0 * (rows + 0.5) * res + 1.0
    rng = np.random.default_rng(0)
    xy = rng.uniform([0.05, 0.05], [2.95, 1.95], (50, 2))  # between the outermost cell centres
    got = np.asarray(teb.bilinear(jnp.asarray(field, jnp.float32), jnp.asarray(xy, jnp.float32), res))
    np.testing.assert_allclose(got, 2.0 * xy[:, 0] - 3.0 * xy[:, 1] + 1.0, atol=1e-4)
    centre = np.array([[(7 + 0.5) * res, (4 + 0.5) * res]], np.float32)
    np.testing.assert_allclose(np.asarray(teb.bilinear(jnp.asarray(field, jnp.float32), centre, res)),
                               [field[4, 7]], atol=1e-5)


def test_known_distance_of_a_map_without_obstacles_is_finite_and_so_is_its_gradient():
    """A known grid with no occupied cell: the distance transform reads inf, which would turn TEB's
    gradients through the field into NaN (0 * inf) and freeze its band."""
    known = jnp.zeros((1, 10, 10), bool)
    walls = jnp.zeros((1, 10, 10), bool).at[0, 0, :].set(True)
    field = np.asarray(common._known_distances(jnp.concatenate([known, walls]), 0.1))
    assert np.all(field[0] == common.NO_KNOWN_OBSTACLE_M)
    np.testing.assert_allclose(field[1, 5, 3], 0.45, atol=1e-6)  # 4.5 cells above the wall row's edge
    grad = jax.jacfwd(lambda xy: teb.bilinear(jnp.asarray(field[0]), xy, 0.1))(jnp.array([0.43, 0.57]))
    assert np.all(np.isfinite(np.asarray(grad)))


# ---- the band's residuals, optimiser and initial bands against numpy --------------------------------

def _oracle_residuals(poses, log_dt, v0, w0, obstacle_xy, cfg, rc):
    """TEB's penalties of one band, segment by segment in float64 (module docstring of teb.py), in the
    order of `teb.band_residuals`; the clearance of a pose is its distance to the point `obstacle_xy`."""
    poses, dts = np.asarray(poses, np.float64), np.exp(np.asarray(log_dt, np.float64))
    eps = cfg.penalty_epsilon

    def interval(x, lo, hi):
        return max(x - (hi - eps), 0.0) + max((lo + eps) - x, 0.0)

    blocks = {k: [] for k in ("time", "nh", "forward", "v", "w", "acc_v", "acc_w", "obstacle", "inflation")}
    v_prev, w_prev = float(v0), float(w0)
    for i in range(len(poses) - 1):
        (x0, y0, t0), (x1, y1, t1) = poses[i], poses[i + 1]
        dx, dy, dt = x1 - x0, y1 - y0, dts[i]
        forward = dx * math.cos(t0) + dy * math.sin(t0)
        v = math.tanh(cfg.forward_sign_sharpness * forward) * math.sqrt(dx * dx + dy * dy + 1e-9) / dt
        w = ((t1 - t0 + math.pi) % (2 * math.pi) - math.pi) / dt
        dt_pair = dt if i == 0 else 0.5 * (dts[i - 1] + dt)  # the first from the odometry velocity
        blocks["time"].append(math.sqrt(cfg.weight_optimaltime) * dt)
        blocks["nh"].append(math.sqrt(cfg.weight_kinematics_nh)
                            * ((math.cos(t0) + math.cos(t1)) * dy - (math.sin(t0) + math.sin(t1)) * dx))
        blocks["forward"].append(math.sqrt(cfg.weight_kinematics_forward_drive) * max(-forward, 0.0))
        blocks["v"].append(math.sqrt(cfg.weight_max_vel_x) * interval(v, -cfg.v_back, rc.v_max))
        blocks["w"].append(math.sqrt(cfg.weight_max_vel_theta) * interval(w, -rc.omega_max, rc.omega_max))
        blocks["acc_v"].append(math.sqrt(cfg.weight_acc_lim_x)
                               * interval((v - v_prev) / dt_pair, -cfg.acc_lim_x, cfg.acc_lim_x))
        blocks["acc_w"].append(math.sqrt(cfg.weight_acc_lim_theta)
                               * interval((w - w_prev) / dt_pair, -cfg.acc_lim_theta, cfg.acc_lim_theta))
        v_prev, w_prev = v, w
    for x, y, _ in poses[1:-1]:
        c = math.hypot(x - obstacle_xy[0], y - obstacle_xy[1]) - rc.radius
        blocks["obstacle"].append(math.sqrt(cfg.weight_obstacle) * max(cfg.min_obstacle_dist + eps - c, 0.0))
        blocks["inflation"].append(math.sqrt(cfg.weight_inflation) * max(cfg.inflation_dist - c, 0.0))
    return blocks


def _split(residuals, n):
    """The residual vector of an N-pose band as the oracle's named blocks."""
    sizes = [("time", n - 1), ("nh", n - 1), ("forward", n - 1), ("v", n - 1), ("w", n - 1),
             ("acc_v", n - 1), ("acc_w", n - 1), ("obstacle", n - 2), ("inflation", n - 2)]
    out, at = {}, 0
    for name, size in sizes:
        out[name] = np.asarray(residuals[at: at + size])
        at += size
    assert at == residuals.shape[0]
    return out


def _point_clearance(obstacle_xy):
    return lambda xy: jnp.sqrt(jnp.sum((xy - jnp.asarray(obstacle_xy)) ** 2, axis=-1))


def _straight_band(n, length, speed):
    """An N-pose band along +x from the origin, evenly spaced, every segment at `speed` m/s."""
    poses = np.zeros((n, 3), np.float32)
    poses[:, 0] = np.linspace(0.0, length, n)
    log_dt = np.full(n - 1, math.log(length / (n - 1) / speed), np.float32)
    return poses, log_dt


def test_band_residuals_match_numpy_with_every_penalty_active():
    cfg, rc = teb.TEBConfig(), RobotConfig()
    n = 7
    rng = np.random.default_rng(3)
    poses, log_dt = _straight_band(n, 1.8, 0.6)
    poses[1:-1, :2] += rng.normal(0.0, 0.06, (n - 2, 2))
    poses[1:, 2] = rng.normal(0.0, 0.5, n - 1)
    poses[3, 0] = poses[2, 0] - 0.05  # a backward segment (2 -> 3) and a fast one after it
    log_dt = (log_dt + rng.normal(0.0, 0.8, n - 1)).astype(np.float32)
    poses[5, 2], log_dt[4] = poses[4, 2] + 1.0, math.log(0.1)  # 10 rad/s in segment 4 -> 5
    obstacle = (0.9, 0.35)  # the middle poses inside min_obstacle_dist, the others in the inflation band
    v0, w0 = 0.9, -1.5  # far from the first segment's velocity: the start acceleration is active
    z = teb.pack(jnp.asarray(poses), jnp.asarray(log_dt))
    got = _split(teb.band_residuals(z, jnp.asarray(poses[0]), jnp.asarray(poses[-1, :2]), jnp.float32(v0),
                                    jnp.float32(w0), _point_clearance(obstacle), cfg, rc), n)
    want = _oracle_residuals(poses, log_dt, v0, w0, obstacle, cfg, rc)
    for name, values in want.items():
        np.testing.assert_allclose(got[name], values, rtol=2e-5, atol=2e-5, err_msg=name)
        assert np.any(np.abs(values) > 1e-3), f"{name}: the case leaves this penalty off"


def test_the_first_segment_accelerates_from_the_odometry_velocity():
    """A straight band at a constant 0.6 m/s has no acceleration penalty from a robot already at 0.6 m/s;
    from standstill only the first segment's, (0.6 / dT_0 - (acc_lim_x - eps)) x sqrt(weight)."""
    cfg, rc = teb.TEBConfig(), RobotConfig()
    n = 6
    poses, log_dt = _straight_band(n, 0.5, 0.6)  # dT 1/6 s: 0.6 m/s from 0 needs 3.6 m/s^2 > 2.5
    z = teb.pack(jnp.asarray(poses), jnp.asarray(log_dt))

    def acc_blocks(v0, w0):
        r = _split(teb.band_residuals(z, jnp.asarray(poses[0]), jnp.asarray(poses[-1, :2]), jnp.float32(v0),
                                      jnp.float32(w0), _point_clearance((50.0, 50.0)), cfg, rc), n)
        return r["acc_v"], r["acc_w"]

    acc_v, acc_w = acc_blocks(0.6, 0.0)
    np.testing.assert_allclose(acc_v, 0.0, atol=1e-5)
    np.testing.assert_allclose(acc_w, 0.0, atol=1e-5)
    acc_v, acc_w = acc_blocks(0.0, 0.0)
    dt0 = 0.1 / 0.6
    want_first = math.sqrt(cfg.weight_acc_lim_x) * (0.6 / dt0 - (cfg.acc_lim_x - cfg.penalty_epsilon))
    np.testing.assert_allclose(acc_v, [want_first] + [0.0] * (n - 2), atol=1e-4)
    np.testing.assert_allclose(acc_w, 0.0, atol=1e-5)
    # A robot turning at 1 rad/s decelerates its rotation to 0 in the first segment: 6 rad/s^2 > 3.2.
    _, acc_w = acc_blocks(0.6, 1.0)
    want_first = math.sqrt(cfg.weight_acc_lim_theta) * (1.0 / dt0 - (cfg.acc_lim_theta - cfg.penalty_epsilon))
    np.testing.assert_allclose(acc_w, [want_first] + [0.0] * (n - 2), atol=1e-4)


def test_optimise_never_raises_the_cost_and_makes_a_bent_band_feasible_at_full_speed():
    """A bent band at 0.8 m/s in free space whose headings break the nonholonomic constraint: the LM steps
    keep only steps that lower the cost (so the cost after k steps never rises with k) and end on a band
    of circular arcs (each chord along the mean of its end headings, TEB's kinematics edge) driven at
    the speed limit (the time term pushes every dT down until the velocity penalty stops it)."""
    rc = RobotConfig()
    cfg = teb.TEBConfig()
    n = 8
    poses, log_dt = _straight_band(n, 2.1, 0.8)
    poses[:, 1] += 0.25 * np.sin(np.pi * np.linspace(0.0, 1.0, n))
    poses[1:-1, 2] = np.arctan2(np.diff(poses[:, 1]), np.diff(poses[:, 0]))[1:]
    z0 = teb.pack(jnp.asarray(poses), jnp.asarray(log_dt))
    start, end_xy = jnp.asarray(poses[0]), jnp.asarray(poses[-1, :2])
    costs = []
    for k in (0, 1, 5, 10, 15, 20):
        steps = dataclasses.replace(cfg, iterations=k)
        f = lambda y: teb.band_residuals(y, start, end_xy, jnp.float32(0.8), jnp.float32(0.0),  # noqa: E731
                                         _point_clearance((50.0, 50.0)), steps, rc)
        z, cost, accepted, trials = teb.optimise(z0, f, steps)
        assert 0 <= accepted <= k and accepted <= trials <= k * cfg.max_trials
        np.testing.assert_allclose(float(cost), float(jnp.sum(f(z) ** 2)), rtol=1e-5)
        costs.append(float(cost))
    assert all(b <= a for a, b in zip(costs, costs[1:])), costs
    assert costs[-1] < 0.05 * costs[0], costs
    # The initial damping is too small for this band: a single trial per iteration (max_trials=1) is
    # rejected and the iteration wasted, while g2o's retries with more damping find a lower one in the same iteration.
    for max_trials, lowers in ((1, False), (10, True)):
        once = dataclasses.replace(cfg, iterations=1, max_trials=max_trials)
        _, cost, accepted, tried = teb.optimise(z0, lambda y: teb.band_residuals(  # noqa: B023
            y, start, end_xy, jnp.float32(0.8), jnp.float32(0.0), _point_clearance((50.0, 50.0)), once, rc), once)
        assert (float(cost) < 0.99 * costs[0]) == lowers == (int(accepted) == 1), (max_trials, float(cost))
        assert 1 < int(tried) <= max_trials if lowers else int(tried) == 1
    band, log_dt = (np.asarray(a, np.float64) for a in teb.unpack(z, start, end_xy))
    chords = np.diff(band[:, :2], axis=0)
    np.testing.assert_allclose(np.arctan2(chords[:, 1], chords[:, 0]), 0.5 * (band[1:, 2] + band[:-1, 2]),
                               atol=1e-3)
    speed = np.linalg.norm(chords, axis=1) / np.exp(log_dt)
    assert np.all(np.abs(speed - rc.v_max) < 0.05), speed


def test_band_along_spaces_poses_evenly_on_the_plan_and_bumps_the_middle_sideways():
    # An L-shaped plan: 2 m along +x, then 2 m along +y; the robot at its start, the goal at its end.
    pts = jnp.asarray(np.concatenate([np.stack([np.linspace(0, 2, 21), np.zeros(21)], -1),
                                      np.stack([np.full(20, 2.0), np.linspace(0.1, 2, 20)], -1)]), jnp.float32)
    pose, end = jnp.array([0.0, 0.0, 0.3]), jnp.array([2.0, 2.0, 1.2])
    n, v_max, min_dt = 5, 0.8, 0.02
    band, log_dt = (np.asarray(a) for a in teb.band_along(pose, pts, end, jnp.float32(0.0), n, v_max, min_dt))
    np.testing.assert_allclose(band[:, :2], [[0, 0], [1, 0], [2, 0], [2, 1], [2, 2]], atol=1e-5)  # 1 m apart
    chords = np.diff(band[:, :2], axis=0)
    # Headings: the robot's, then along each following chord, the last the goal's.
    np.testing.assert_allclose(band[:, 2], [0.3, 0.0, np.pi / 2, np.pi / 2, 1.2], atol=1e-5)
    np.testing.assert_allclose(log_dt, np.log(np.maximum(np.linalg.norm(chords, axis=1) / v_max, min_dt)),
                               atol=1e-5)
    bumped, _ = (np.asarray(a) for a in teb.band_along(pose, pts, end, jnp.float32(0.4), n, v_max, min_dt))
    normal = np.array([-1.0, 1.0]) / math.sqrt(2.0)  # left of the start-goal chord
    np.testing.assert_allclose(bumped[:, :2] - band[:, :2],
                               np.sin(np.pi * np.linspace(0, 1, n))[:, None] * 0.4 * normal, atol=1e-5)
    # The robot past the plan's first metre: the band starts at the robot and its nearest plan point.
    mid, _ = (np.asarray(a) for a in teb.band_along(jnp.array([1.0, 0.05, 0.0]), pts, end, jnp.float32(0.0),
                                                    n, v_max, min_dt))
    np.testing.assert_allclose(mid[0, :2], [1.0, 0.05], atol=1e-6)
    np.testing.assert_allclose(mid[1:, :2], [[1.75, 0], [2, 0.5], [2, 1.25], [2, 2]], atol=1e-4)


@pytest.mark.xdist_group("evaluation")
def test_the_lm_steps_experiment_counts_each_optimisation_of_each_band_and_step():
    """experiments/teb_lm_steps.py: 1 episode x 2 control steps x 3 candidate bands = 6 optimisations per
    preset; one trial per iteration makes the trials the iteration count, and no optimisation ends costlier."""
    from experiments import teb_lm_steps

    counts = {p: teb_lm_steps.record_optimisations(p, "obs5", 1, 2) for p in ("single_trial", "g2o")}
    for preset, r in counts.items():
        cfg = teb.PRESETS[preset]
        assert r["accepted"].shape == (6,)
        assert np.all((r["accepted"] <= cfg.iterations) & (r["accepted"] <= r["trials"]))
        assert np.all(r["trials"] <= cfg.iterations * cfg.max_trials) and np.all(r["cost_ratio"] <= 1.0)
    np.testing.assert_array_equal(counts["single_trial"]["trials"], teb.PRESETS["single_trial"].iterations)
    assert teb.optimise.__name__ == "optimise"  # put back
