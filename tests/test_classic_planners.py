"""The classic planners' decisions on hand-built situations (their driving is checked in test_evaluate):
the local goal while a re-plan is traced, the clearance they see, DWA's dynamic window and its choice of
arc against a numpy oracle of its cost, MPPI's sample weights, TEB's choice of band and its command."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from holonav_jax import evaluate, planner, scenarios
from holonav_jax.baselines import common, dwa
from tests import jitted

STEPS = 200  # the evaluation tests' episode length: the same environment object and programs
EMPTY = scenarios.Scenario("empty", "empty 10 m map", dynamic=0, known_static=0, unknown_static=0, size=100,
                           goal_distance_min=5.0, goal_distance_max=7.0, num_maps=4, seed=1)


@pytest.fixture(scope="module")
def empty_world():
    env = evaluate.env_for(2, STEPS)
    params = scenarios.build_params(env, EMPTY)
    obs, state = jitted.reset_on_level(env)(jax.random.PRNGKey(0), params, jnp.int32(0))
    return env, params, obs, state


def test_the_local_goal_while_a_replan_is_traced_is_the_last_traced_point(empty_world):
    """A re-plan traces `plan.replan_cells_per_step` cells per step; a planner looking farther ahead than
    that heads for the last traced point, not for the goal (which may lie behind walls)."""
    env, params, obs, state = empty_world
    points, n = np.asarray(state.plan.points), int(state.plan.length)
    i = 10  # 1 m along the plan: displaced 1.5 m sideways, the robot is past the 1 m re-plan distance
    d = points[i + 1] - points[i - 1]
    side = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    strayed = state._replace(pose=jnp.array([*(points[i] + 1.5 * side), np.arctan2(d[1], d[0])], jnp.float32),
                             plan_index=jnp.int32(i))
    obs2, replanned, *_, info = jitted.step_env(env)(jax.random.PRNGKey(1), strayed, jnp.zeros(2), params)
    plan = replanned.plan
    assert bool(info["replanned"]) and bool(plan.tracing)
    last = int(plan.length) - 1
    traced = float(planner.arc_lengths(plan.points)[last])
    goal = np.asarray(params.pool.levels.goal[0])
    assert np.linalg.norm(goal - np.asarray(plan.points[last])) > 1.0  # the goal is not yet reached
    scan = obs2[: env.config.laser.num_beams]
    view = common.local_view(env, params, replanned, scan, traced + 0.5)
    np.testing.assert_array_equal(np.asarray(view.local_goal), np.asarray(plan.points[last]))
    # the same look ahead on the finished plan of the level: the goal, when less than that remains
    assert n > 0
    done = common.local_view(env, params, state._replace(plan_index=jnp.int32(n - 5)), obs[:360], traced + 0.5)
    np.testing.assert_array_equal(np.asarray(done.local_goal), goal)
    near = common.local_view(env, params, replanned, scan, traced / 2)  # within the traced part: on the plan
    assert np.linalg.norm(np.asarray(near.local_goal) - np.asarray(plan.points[last])) > 0.1


def _free_situation(empty_world, velocity, plan_points, heading=0.0):
    """DWA's inputs with nothing in sight: a scan of misses and a known map free within 5 m; the robot at
    (5, 5) heading `heading` (default +x) with `velocity` (v, omega), following `plan_points` [N, 2] (their
    end the goal)."""
    env, params, obs, state = empty_world
    max_points = state.plan.points.shape[0]
    n = len(plan_points)
    padded = np.concatenate([plan_points, np.repeat(plan_points[-1:], max_points - n, axis=0)]).astype(np.float32)
    plan = planner.full_plan(jnp.asarray(padded), n)
    goals = params.pool.levels.goal.at[0].set(jnp.asarray(plan_points[-1], jnp.float32))
    params = params._replace(pool=params.pool._replace(levels=params.pool.levels._replace(goal=goals)))
    state = state._replace(pose=jnp.array([5.0, 5.0, heading]), velocity=jnp.asarray(velocity, jnp.float32), plan=plan,
                           plan_index=jnp.int32(0), level_id=jnp.int32(0))
    obs = obs.at[: env.config.laser.num_beams].set(env.config.laser.max_range)
    ctx = common.prepare(env, params)
    return env, params, obs, state, ctx._replace(known_distance=jnp.full_like(ctx.known_distance, 5.0))


_ACTS: dict = {}


def _dwa_act(env, preset):
    """The jitted `act` of DWA's `preset` for `env`, one compiled step for all the tests (run eagerly, every
    operation compiles)."""
    if ("dwa", preset) not in _ACTS:
        _ACTS["dwa", preset] = jax.jit(dwa.make(env, dwa.PRESETS[preset])[2])
    return _ACTS["dwa", preset]


@pytest.mark.parametrize("preset", ["arena", "ros"])
def test_dwa_chooses_within_its_dynamic_window_and_turns_towards_a_plan_to_its_left(empty_world, preset):
    """The plan leaves to the robot's left at a right angle: DWA turns left (omega > 0), as fast as its
    window allows, and never outside the window of reachable velocities around the last command."""
    cfg = dwa.PRESETS[preset]
    act = _dwa_act(empty_world[0], preset)
    left = np.stack([np.full(40, 5.0), 5.0 + 0.1 * np.arange(1, 41)], axis=1)  # from (5, 5.1) to (5, 9)
    for v0, w0 in ((0.5, 0.0), (0.3, 0.2), (0.2, -0.3)):
        env, params, obs, state, ctx = _free_situation(empty_world, (v0, w0), left)
        action = np.asarray(act(ctx, dwa.DWAState(), obs, state, params)[0])
        dt, rc = env.config.robot.dt, env.config.robot
        v_lo, v_hi = max(rc.v_min, v0 - cfg.acc_lim_x * dt), min(rc.v_max, v0 + cfg.acc_lim_x * dt)
        w_lo, w_hi = max(-rc.omega_max, w0 - cfg.acc_lim_theta * dt), min(rc.omega_max, w0 + cfg.acc_lim_theta * dt)
        assert v_lo - 1e-6 <= action[0] <= v_hi + 1e-6 and w_lo - 1e-6 <= action[1] <= w_hi + 1e-6, (v0, w0, action)
        assert action[1] == pytest.approx(w_hi, abs=1e-6), (v0, w0, action)  # the hardest left turn it can


def test_mppi_weights_its_samples_by_the_control_cost_alone_when_the_other_costs_are_off(empty_world):
    """With the goal, path, obstacle and collision weights 0, one MPPI step is, in numpy on the same noise:
    perturbations clipped to the limits, costs gamma * sum(U eps / std^2), softmax weights at temperature
    lambda, U + sum_k w_k eps_k clipped, its first control applied and the sequence shifted. A larger
    gamma (against 0: equal weights) changes the step, so the control cost is what decides it."""
    from holonav_jax.baselines import mppi

    env, params, obs, state, ctx = _free_situation(empty_world, (0.3, 0.0), np.stack(
        [5.0 + 0.1 * np.arange(1, 41), np.full(40, 5.0)], axis=1))
    rc = env.config.robot
    low, high = np.array([rc.v_min, -rc.omega_max]), np.array([rc.v_max, rc.omega_max])

    def one_step(gamma):
        cfg = mppi.MPPIConfig(samples=16, horizon=5, gamma=gamma, w_goal=0.0, w_path=0.0, w_obstacle=0.0,
                              w_collision=0.0)
        _, init, act = mppi.make(env, cfg)
        start = jax.tree_util.tree_map(lambda x: x[0], init(1))
        nominal = np.tile(np.array([0.4, 0.5], np.float32), (cfg.horizon, 1))
        start = start._replace(nominal=jnp.asarray(nominal))
        action, after = act(ctx, start, obs, state, params)

        std = np.array([cfg.v_std, cfg.omega_std])
        _, k_noise = jax.random.split(start.key)
        noise = std * np.asarray(jax.random.normal(k_noise, (cfg.samples, cfg.horizon, 2)))
        eps = np.clip(nominal + noise, low, high) - nominal
        cost = gamma * np.sum(nominal * eps / std**2, axis=(1, 2))
        weights = np.exp(-(cost - cost.min()) / cfg.temperature)
        weights /= weights.sum()
        want = np.clip(nominal + np.einsum("k,khc->hc", weights, eps), low, high)
        np.testing.assert_allclose(np.asarray(action), want[0], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(np.asarray(after.nominal), np.concatenate([want[1:], want[-1:]]), rtol=1e-5,
                                   atol=1e-6)
        return want

    assert np.abs(one_step(2.0) - one_step(0.0)).max() > 1e-3


# ---- DWA's cost of each arc against numpy -----------------------------------------------------------

def _beam_hits(num_beams, beams, ranges, pose=(5.0, 5.0, 0.0)):
    """f64[len(beams), 2]: the world points a scan reading `ranges` (m) on beams `beams` hits (beam i at
    i * 2 pi / num_beams from the heading)."""
    a = pose[2] + np.asarray(beams) * 2.0 * np.pi / num_beams
    r = np.asarray(ranges, np.float64)
    return np.stack([pose[0] + r * np.cos(a), pose[1] + r * np.sin(a)], axis=-1)


def _dwa_oracle(cfg, rc, pose, velocity, plan, local_goal, goal, hits, known=5.0):
    """(v, omega, cost) f64[K] of every DWA sample in float64, straight from the module docstring of
    dwa.py: the window, constant-velocity arcs (exact unicycle), the clearance of every arc point (nearest
    of `hits` [M, 2], `known` m for the known map), the costmap cost 252 exp(-scaling (d - r)) inside the
    inflation radius, the path and goal distances of the arc's end and nose; inf where an arc point comes
    within the robot radius."""
    v0, w0 = velocity
    v_lo, v_hi = max(rc.v_min, v0 - cfg.acc_lim_x * rc.dt), min(rc.v_max, v0 + cfg.acc_lim_x * rc.dt)
    w_lo, w_hi = max(-rc.omega_max, w0 - cfg.acc_lim_theta * rc.dt), min(rc.omega_max, w0 + cfg.acc_lim_theta * rc.dt)
    vs = np.append(np.linspace(v_lo, v_hi, cfg.vx_samples), np.clip(0.0, v_lo, v_hi))
    ws = np.append(np.linspace(w_lo, w_hi, cfg.vth_samples), np.clip(0.0, w_lo, w_hi))
    v, w = (a.ravel() for a in np.meshgrid(vs, ws, indexing="ij"))
    t = cfg.sim_time * np.arange(1, cfg.sim_points + 1) / cfg.sim_points
    th0, vv, ww = pose[2], v[:, None], w[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(ww == 0.0, vv * t * np.cos(th0), vv / ww * (np.sin(th0 + ww * t) - np.sin(th0)))
        y = np.where(ww == 0.0, vv * t * np.sin(th0), -vv / ww * (np.cos(th0 + ww * t) - np.cos(th0)))
    points = np.stack([pose[0] + x, pose[1] + y], axis=-1)  # [K, T, 2]
    clearance = np.full(points.shape[:2], float(known))
    if len(hits):
        clearance = np.minimum(clearance, np.linalg.norm(points[:, :, None] - hits, axis=-1).min(axis=-1))
    cost_map = np.where(clearance < cfg.inflation_radius,
                        252.0 * np.exp(-cfg.cost_scaling_factor * (clearance - rc.radius)), 0.0)
    end = points[:, -1]
    heading = th0 + w * cfg.sim_time
    nose = end + cfg.forward_point_distance * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    nose_on = float(np.linalg.norm(np.asarray(goal) - pose[:2]) >= cfg.nose_off_distance)

    def to_plan(p):
        return np.linalg.norm(p[:, None] - plan[None], axis=-1).min(axis=1)

    cost = (cfg.path_distance_bias * (to_plan(end) + nose_on * to_plan(nose))
            + cfg.goal_distance_bias * (np.linalg.norm(end - local_goal, axis=-1)
                                        + nose_on * np.linalg.norm(nose - local_goal, axis=-1))
            + cfg.occdist_scale * cost_map.max(axis=1))
    return v, w, np.where(np.all(clearance > rc.radius, axis=1), cost, np.inf)


def _dwa_step(empty_world, velocity, plan, beams=(), ranges=()):
    """DWA (arena) in the free situation with the scan reading `ranges` on `beams`: (its action, the
    oracle's (v, omega, cost) of every sample, the oracle's costs of the samples equal to the action)."""
    cfg, beams = dwa.PRESETS["arena"], np.asarray(beams, int)
    env, params, obs, state, ctx = _free_situation(empty_world, velocity, plan)
    obs = obs.at[beams].set(jnp.asarray(ranges, jnp.float32))
    scan = obs[: env.config.laser.num_beams]
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(plan, axis=0), axis=1))])
    local_goal = plan[np.argmax(along >= cfg.local_goal_distance - 1e-6)]  # the first plan point 2 m along
    view = common.local_view(env, params, state, scan, cfg.local_goal_distance)
    np.testing.assert_allclose(np.asarray(view.local_goal), local_goal, atol=1e-6)
    action = np.asarray(_dwa_act(env, "arena")(ctx, dwa.DWAState(), obs, state, params)[0], np.float64)
    hits = _beam_hits(len(scan), beams, np.asarray(scan, np.float64)[beams])
    v, w, cost = _dwa_oracle(cfg, env.config.robot, np.array([5.0, 5.0, 0.0]), velocity, plan, local_goal, plan[-1],
                             hits)
    same = (np.abs(v - action[0]) < 1e-5) & (np.abs(w - action[1]) < 1e-5)
    return action, (v, w, cost), cost[same]


AHEAD = np.stack([5.0 + 0.1 * np.arange(1, 41), np.full(40, 5.0)], axis=1)  # from (5.1, 5) to (9, 5) along +x


def test_dwa_slows_down_for_an_obstacle_ahead_by_the_highest_costmap_cost_along_each_arc(empty_world):
    """At 0.8 m/s on a plan straight ahead, with one scan hit 0.95 m ahead on it: DWA keeps straight but
    slows to 0.74 m/s (the 9th of the window's 20 speeds from 0.55 to 1 m/s), the sample of least cost
    in numpy (the costmap's 252 exp(-10 (d - 0.3)) at the arc's nearest point to the hit, x 0.02, against
    32 per m of path and 20 per m of goal distance). Without the hit it drives at the window's 1 m/s;
    counted at the arc's mean point instead of its nearest one, with the clearance from the centre rather
    than the footprint, or as a reward, the cost would let it keep 0.81 m/s (1.5 more in the true cost)."""
    free, _, _ = _dwa_step(empty_world, (0.8, 0.0), AHEAD)
    np.testing.assert_allclose(free, [1.0, 0.0], atol=1e-6)
    action, (_, _, cost), chosen = _dwa_step(empty_world, (0.8, 0.0), AHEAD, beams=[0], ranges=[0.95])
    assert chosen.size and chosen.min() <= cost.min() + 1e-3, (action, chosen, cost.min())
    np.testing.assert_allclose(action, [0.55 + 0.45 * 8 / 19, 0.0], atol=1e-5)


def test_dwa_keeps_to_the_plan_rather_than_cutting_towards_the_local_goal(empty_world):
    """A plan leaving the robot at 60 degrees to its left, at 0.6 m/s: DWA turns left as hard as its window
    allows (0.32 rad/s) at its lowest speed (0.35 m/s), so that the arc's end and nose stay near the plan
    (32 per m), the sample of least cost in numpy; by the goal distance alone (20 per m) it would drive
    on at 0.85 m/s, off the plan (15 more in the true cost)."""
    diagonal = np.array([5.0, 5.0]) + 0.1 * np.arange(1, 41)[:, None] * np.array([0.5, np.sqrt(3) / 2])
    action, (_, _, cost), chosen = _dwa_step(empty_world, (0.6, 0.0), diagonal)
    assert chosen.size and chosen.min() <= cost.min() + 1e-3, (action, chosen, cost.min())
    np.testing.assert_allclose(action, [0.35, 0.32], atol=1e-5)


def test_dwa_turns_in_place_towards_the_local_goal_when_every_arc_collides(empty_world):
    """Scan hits all round at 0.25 m, inside the robot's 0.3 m radius: no arc is legal, and DWA's recovery
    turns on the spot at omega_max towards the local goal (left for a plan to the left, right for one to
    the right)."""
    omega_max = empty_world[0].config.robot.omega_max
    for side in (1.0, -1.0):
        plan = np.stack([np.full(40, 5.0), 5.0 + side * 0.1 * np.arange(1, 41)], axis=1)
        action, (_, _, cost), _ = _dwa_step(empty_world, (0.5, 0.0), plan, np.arange(360), np.full(360, 0.25))
        assert np.all(np.isinf(cost))
        np.testing.assert_allclose(action, [0.0, side * omega_max], atol=1e-6)


def test_obstacle_distance_is_the_nearest_scan_hit_or_known_obstacle(empty_world):
    """`common.obstacle_distance` against numpy: the nearest of the scan's hits (a beam reading max_range
    hit nothing: no obstacle there) and the known map's distance field at the point's cell, 0 off the map.
    One beam hits 1 m to the left; the known field is the distance to a known point 2 m behind the robot."""
    env, params, obs, state, ctx = _free_situation(empty_world, (0.0, 0.0), AHEAD)
    res, size = env.config.map.resolution, env.config.map.size
    centres = (np.arange(size) + 0.5) * res
    known_xy = np.array([3.0, 5.0])
    field = np.hypot(centres[None, :] - known_xy[0], centres[:, None] - known_xy[1])  # [row (y), col (x)]
    ctx = ctx._replace(known_distance=ctx.known_distance.at[0].set(jnp.asarray(field, jnp.float32)))
    obs = obs.at[90].set(1.0)  # beam 90: +y
    view = common.local_view(env, params, state, obs[: env.config.laser.num_beams], 2.0)
    points = np.array([[5.0, 5.0], [7.5, 5.0], [3.4, 5.0], [5.3, 6.2], [8.9, 2.0],
                       [-0.5, 5.0], [5.0, size * res + 0.2]])
    got = np.asarray(jax.jit(common.obstacle_distance, static_argnums=1)(
        ctx, env, state.level_id, view, jnp.asarray(points, jnp.float32)))
    hit = _beam_hits(env.config.laser.num_beams, [90], [1.0])[0]
    inside = np.all((points >= 0) & (points < size * res), axis=1)
    cell = np.clip((points / res).astype(int), 0, size - 1)
    want = np.minimum(np.linalg.norm(points - hit, axis=1), np.where(inside, field[cell[:, 1], cell[:, 0]], 0.0))
    np.testing.assert_allclose(got, want, atol=1e-5)
    # the cases: the hit nearest at the robot, the hit 2.7 m away (no obstacle at the beams' 3.5 m range),
    # the known point nearest, two off the map
    np.testing.assert_allclose(want[:3], [1.0, np.hypot(2.5, 1.0), 0.45], atol=0.01)
    np.testing.assert_array_equal(want[-2:], 0.0)


def test_mppi_averages_the_samples_that_keep_the_collision_margin_from_a_wall_ahead(empty_world):
    """With every weight but the collision one off, an MPPI sample's cost is w_collision per rollout point
    closer than radius + collision_margin (0.3 + 0.1 m) to an obstacle; at w_collision 1e4 and lambda 0.3
    the softmax gives the samples with the fewest such points equal weights and the others none. A wall
    of scan hits 0.55 m ahead, the nominal 0.4 m/s for 0.5 s: the step is the mean perturbation of the
    samples that never come within 0.4 m of the wall (numpy: the same noise, exact unicycle rollouts);
    some samples come within 0.3 to 0.4 m of it, so the margin changes the step."""
    from holonav_jax.baselines import mppi

    env, params, obs, state, ctx = _free_situation(empty_world, (0.4, 0.0), AHEAD)
    rc = env.config.robot
    beams = np.arange(-60, 61) % 360
    ranges = 0.55 / np.cos(np.deg2rad(np.arange(-60, 61)))  # the wall x = 5.55
    obs = obs.at[beams].set(jnp.asarray(ranges, jnp.float32))
    cfg = mppi.MPPIConfig(samples=32, horizon=5, gamma=0.0, w_goal=0.0, w_path=0.0, w_obstacle=0.0)
    _, init, act = mppi.make(env, cfg)
    start = jax.tree_util.tree_map(lambda x: x[0], init(1))
    nominal = np.tile(np.array([0.4, 0.0], np.float32), (cfg.horizon, 1))
    start = start._replace(nominal=jnp.asarray(nominal))
    action, after = jax.jit(act)(ctx, start, obs, state, params)

    low, high = np.array([rc.v_min, -rc.omega_max]), np.array([rc.v_max, rc.omega_max])
    std = np.array([cfg.v_std, cfg.omega_std])
    noise = std * np.asarray(jax.random.normal(jax.random.split(start.key)[1], (cfg.samples, cfg.horizon, 2)))
    controls = np.clip(nominal + noise, low, high)
    pose = np.tile([5.0, 5.0, 0.0], (cfg.samples, 1))
    nearest = np.full(cfg.samples, np.inf)  # each sample's closest approach to the wall
    hits = _beam_hits(env.config.laser.num_beams, beams, np.asarray(obs)[beams])
    colliding = np.zeros(cfg.samples)
    for t in range(cfg.horizon):
        v, w = controls[:, t, 0], controls[:, t, 1]
        th = pose[:, 2] + w * rc.dt
        pose = np.stack([pose[:, 0] + v / w * (np.sin(th) - np.sin(pose[:, 2])),
                         pose[:, 1] - v / w * (np.cos(th) - np.cos(pose[:, 2])), th], axis=1)
        clearance = np.minimum(np.linalg.norm(pose[:, None, :2] - hits, axis=-1).min(axis=1), 5.0)
        assert np.all(np.abs(clearance - rc.radius - cfg.collision_margin) > 1e-4)  # no float32 doubt
        colliding += clearance < rc.radius + cfg.collision_margin
        nearest = np.minimum(nearest, clearance)
    safe = colliding == colliding.min()
    assert colliding.min() == 0 and np.any((nearest >= rc.radius) & (nearest < rc.radius + cfg.collision_margin))
    want = np.clip(nominal + (controls - nominal)[safe].mean(axis=0), low, high)
    np.testing.assert_allclose(np.asarray(action), want[0], atol=1e-5)
    np.testing.assert_allclose(np.asarray(after.nominal), np.concatenate([want[1:], want[-1:]]), atol=1e-5)


# ---- TEB's choice of band and its command -----------------------------------------------------------

def test_teb_switches_to_an_offset_band_only_when_clearly_cheaper_and_drives_its_first_segment(empty_world):
    """TEB's `act` with the optimisation off (0 iterations), so that its bands are the initial ones: the
    centre band on the plan (the warm one: no previous band) and fresh ones pushed 0.6 m to the left and
    to the right (in full: the local goal, the plan point 3 m along at (8.1, 5), lies beyond `lookahead`).
    A known wall of 20 cells along the plan, just below it (row 49): the centre band runs into it and the
    left one is the cheapest by TEB's penalties (`band_along`, `band_residuals`: cost ratio 0.76 < 0.9),
    and wins; the wall just above (row 50): the right one. The wall a cell lower (row 48): the left band is
    only 3 % cheaper, within the hysteresis, and the centre band stays. The command is the chosen band's
    first segment, v = |chord| / dT_0 signed by its direction along the robot's heading and
    omega = (heading of pose 1 - the robot's) / dT_0, clipped to the limits: with the robot facing away
    from the plan (heading pi) it is v 0 (no reverse) and the hardest turn; else v_max (dT_0 is the first
    chord at v_max) and, on an offset band, +-0.518 rad (pose 1's heading, along the second chord) / 0.409 s
    (dT_0) = +-1.265 rad/s."""
    from holonav_jax.baselines import teb

    env = empty_world[0]
    rc, res = env.config.robot, env.config.map.resolution
    cfg = teb.TEBConfig(iterations=0)
    _, init, act = teb.make(env, cfg)
    act, start = jax.jit(act), jax.tree_util.tree_map(lambda x: x[0], init(1))
    window = np.concatenate([AHEAD, np.repeat(AHEAD[-1:], common.PLAN_WINDOW - len(AHEAD), axis=0)])
    end = jnp.array([8.1, 5.0, 0.0])
    initial = jax.jit(lambda pose, offset: teb.band_along(pose, jnp.asarray(window, jnp.float32), end, offset,
                                                          cfg.num_poses, rc.v_max, cfg.min_dt))
    cost_of = jax.jit(lambda band, log_dt, field: jnp.sum(teb.band_residuals(
        teb.pack(band, log_dt), band[0], end[:2], jnp.float32(0.0), jnp.float32(0.0),
        lambda xy: teb.bilinear(field, xy, res), cfg, rc) ** 2))
    offsets = (0.0, cfg.band_offset, -cfg.band_offset)  # warm (here the centre), left, right
    cases = ((49, 0.0, 0.6, (1.0, 1.265)), (50, 0.0, -0.6, (1.0, -1.265)), (48, 0.0, 0.0, (1.0, 0.0)),
             (49, np.pi, 0.6, (0.0, -rc.omega_max)))
    for row, heading, want_offset, want_action in cases:
        _, params, obs, state, ctx = _free_situation(empty_world, (0.0, 0.0), AHEAD, heading)
        grid = np.zeros(ctx.known_distance.shape, bool)  # every level's (one compiled transform, as `prepare`)
        grid[0, row, 56:76] = True  # x from 5.6 to 7.6 m
        ctx = ctx._replace(known_distance=common._known_distances(jnp.asarray(grid), res))
        field = ctx.known_distance[0]
        action, after = act(ctx, start, obs, state, params)
        bands = [initial(state.pose, jnp.float32(o)) for o in offsets]
        costs = np.array([float(cost_of(b, d, field)) for b, d in bands])
        ratio = costs / costs[0]
        best = int(np.argmin(ratio)) if ratio.min() < cfg.switch_hysteresis else 0
        assert offsets[best] == want_offset and abs(ratio.min() - cfg.switch_hysteresis) > 0.05, (row, ratio)
        band, log_dt = (np.asarray(a, np.float64) for a in bands[best])
        np.testing.assert_allclose(np.asarray(after.band), band, atol=1e-5)
        np.testing.assert_allclose(np.asarray(after.log_dt), log_dt, atol=1e-5)
        chord, dt0 = band[1, :2] - band[0, :2], math.exp(log_dt[0])
        forward = chord @ np.array([math.cos(heading), math.sin(heading)])
        turn = (band[1, 2] - heading + math.pi) % (2 * math.pi) - math.pi
        want = [np.clip(np.sign(forward) * np.linalg.norm(chord) / dt0, rc.v_min, rc.v_max),
                np.clip(turn / dt0, -rc.omega_max, rc.omega_max)]
        np.testing.assert_allclose(np.asarray(action), want, atol=1e-4)
        np.testing.assert_allclose(np.asarray(action), want_action, atol=1e-3)
