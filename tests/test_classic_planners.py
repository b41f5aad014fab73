"""The classic planners' decisions on hand-built situations (their driving is checked in test_evaluate):
the local goal while a re-plan is traced, DWA's dynamic window and which way it turns."""

from __future__ import annotations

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


def _free_situation(empty_world, velocity, plan_points):
    """DWA's inputs with nothing in sight: a scan of misses and a known map free within 5 m; the robot at
    (5, 5) heading +x with `velocity` (v, omega), following `plan_points` [N, 2] (their end the goal)."""
    env, params, obs, state = empty_world
    max_points = state.plan.points.shape[0]
    n = len(plan_points)
    padded = np.concatenate([plan_points, np.repeat(plan_points[-1:], max_points - n, axis=0)]).astype(np.float32)
    plan = planner.full_plan(jnp.asarray(padded), n)
    goals = params.pool.levels.goal.at[0].set(jnp.asarray(plan_points[-1], jnp.float32))
    params = params._replace(pool=params.pool._replace(levels=params.pool.levels._replace(goal=goals)))
    state = state._replace(pose=jnp.array([5.0, 5.0, 0.0]), velocity=jnp.asarray(velocity, jnp.float32), plan=plan,
                           plan_index=jnp.int32(0), level_id=jnp.int32(0))
    obs = obs.at[: env.config.laser.num_beams].set(env.config.laser.max_range)
    ctx = common.prepare(env, params)
    return env, params, obs, state, ctx._replace(known_distance=jnp.full_like(ctx.known_distance, 5.0))


@pytest.mark.parametrize("preset", ["arena", "ros"])
def test_dwa_chooses_within_its_dynamic_window_and_turns_towards_a_plan_to_its_left(empty_world, preset):
    """The plan leaves to the robot's left at a right angle: DWA turns left (omega > 0), as fast as its
    window allows, and never outside the window of reachable velocities around the last command."""
    cfg = dwa.PRESETS[preset]
    _, init, act = dwa.make(empty_world[0], cfg)
    act = jax.jit(act)  # the three situations share one compiled step (run eagerly, every operation compiles)
    left = np.stack([np.full(40, 5.0), 5.0 + 0.1 * np.arange(1, 41)], axis=1)  # from (5, 5.1) to (5, 9)
    for v0, w0 in ((0.5, 0.0), (0.3, 0.2), (0.2, -0.3)):
        env, params, obs, state, ctx = _free_situation(empty_world, (v0, w0), left)
        action = np.asarray(act(ctx, init(1), obs, state, params)[0])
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
