"""Unicycle kinematics, action clipping, exact clearance, reward terms, goal in polar form."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

import holonav_jax
from holonav_jax import observations, rewards, robot
from holonav_jax.config import RewardConfig
from tests import oracles

LIMITS = robot.RobotLimits(*(jnp.float32(v) for v in (0.0, 1.0, 2.0, 0.3, 0.1, 0.3)))


def test_straight_and_arc_integration():
    pose = robot.integrate(jnp.array([1.0, 2.0, math.pi / 2]), jnp.array([0.5, 0.0]), 0.1)
    np.testing.assert_allclose(pose, [1.0, 2.05, math.pi / 2], atol=1e-6)
    # A quarter circle of radius v / omega = 1 m in pi/2 seconds, starting at the origin facing +x.
    pose = jnp.array([0.0, 0.0, 0.0])
    for _ in range(10):
        pose = robot.integrate(pose, jnp.array([1.0, 1.0]), math.pi / 20)
    np.testing.assert_allclose(pose, [1.0, 1.0, math.pi / 2], atol=1e-5)


def test_integration_matches_the_exact_arc_at_every_turn_rate():
    """Against the arc in float64, for turn rates from 1e-7 to 3 rad/s: near straight the float32 arc
    formula cancels (4 cm wrong at 2e-6 rad/s before the chord rule took that range)."""
    rng = np.random.default_rng(0)
    rates = np.concatenate([np.logspace(-7, np.log10(3.0), 60), -np.logspace(-7, np.log10(3.0), 60)])
    for w in rates:
        x, y, th = rng.uniform(0.0, 20.0), rng.uniform(0.0, 20.0), rng.uniform(-math.pi, math.pi)
        v, dt = rng.uniform(0.1, 1.0), 0.1
        got = np.asarray(robot.integrate(jnp.array([x, y, th], jnp.float32), jnp.array([v, w], jnp.float32),
                                         jnp.float32(dt)), np.float64)
        # The exact arc (float64), the chord of length 2 v / w sin(w dt / 2) at the mid heading.
        w64 = float(np.float32(w))
        chord = 2.0 * v / w64 * math.sin(w64 * dt / 2.0)
        want = [x + chord * math.cos(th + w64 * dt / 2.0), y + chord * math.sin(th + w64 * dt / 2.0)]
        np.testing.assert_allclose(got[:2], want, atol=1e-5, err_msg=f"omega {w}")


def test_heading_wraps_to_minus_pi_pi():
    pose = robot.integrate(jnp.array([0.0, 0.0, 3.1]), jnp.array([0.0, 2.0]), 0.1)
    assert -math.pi <= float(pose[2]) < math.pi
    assert float(pose[2]) == pytest.approx(3.3 - 2 * math.pi, abs=1e-5)


def test_clip_action():
    np.testing.assert_allclose(robot.clip_action(jnp.array([2.0, -5.0]), LIMITS), [1.0, -2.0])
    np.testing.assert_allclose(robot.clip_action(jnp.array([-1.0, 0.5]), LIMITS), [0.0, 0.5])


def test_static_clearance_is_exact_in_window():
    rng = np.random.default_rng(0)
    grid = rng.random((9, 9)) < 0.1
    grid[4, 4] = False
    for _ in range(20):
        # In the window's centre cell (4, 4): grid cell (30, 50), the window starting at (26, 46).
        x, y = 5.0 + rng.uniform(0.0, 0.1), 3.0 + rng.uniform(0.0, 0.1)
        got = float(robot.static_clearance(jnp.asarray(grid), jnp.array([26, 46]), jnp.array([x, y]), 0.1, 0.3))
        # The window starts at grid cell (26, 46): shift the oracle's coordinates accordingly.
        want = min(oracles.point_clearance(grid, 0.1, x - 4.6, y - 2.6), 0.3)
        assert got == pytest.approx(want, abs=1e-5)


def test_crowd_clearance():
    circles = jnp.array([[1.0, 0.0, 0.3], [0.0, 0.5, 0.0], [-2.0, 0.0, 0.5]])
    assert float(robot.crowd_clearance(jnp.zeros(2), circles)) == pytest.approx(0.7)


W = rewards.RewardParams.from_config(RewardConfig())


def terms(prev=5.0, now=5.0, success=False, collision=False, nearest=2.0, prev_plan=0.2, plan=0.2,
          v=0.0, omega=0.0, prev_omega=0.0, alignment=1.0, w=W):
    out = rewards.reward_terms(w, jnp.float32(prev), jnp.float32(now), jnp.bool_(success), jnp.bool_(collision),
                               jnp.float32(nearest), jnp.float32(prev_plan), jnp.float32(plan),
                               jnp.array([v, omega], jnp.float32), jnp.float32(prev_omega), jnp.float32(alignment))
    return {k: float(x) for k, x in out.items()}


def test_goal_and_collision_terms():
    assert terms(success=True)["goal"] == 45.0 and terms()["goal"] == 0.0
    assert terms(collision=True)["collision"] == -50.0 and terms()["collision"] == 0.0


def test_goal_approach_closer_and_farther():
    assert terms(prev=5.0, now=4.9)["approach"] == pytest.approx(0.8 * 0.1, rel=1e-4)
    assert terms(prev=5.0, now=5.1)["approach"] == pytest.approx(-0.6 * 0.1, rel=1e-4)
    assert terms(prev=5.0, now=5.0)["approach"] == 0.0


def test_safe_distance_threshold():
    assert terms(nearest=0.344)["safe_distance"] == -1.25
    assert terms(nearest=0.346)["safe_distance"] == 0.0


def test_time_cost_defaults_to_zero_and_is_configurable():
    assert terms()["time"] == 0.0
    assert terms(w=W._replace(time_cost=jnp.float32(0.01)))["time"] == pytest.approx(-0.01)


def test_follow_plan_inside_and_outside_half_a_metre():
    assert terms(plan=0.49, v=0.8)["follow_plan"] == pytest.approx(0.1 * 0.8)
    assert terms(plan=0.51, v=0.8)["follow_plan"] == 0.0


def test_follow_plan_is_weighted_by_the_heading_along_the_plan():
    # Default: v * cos(heading - plan direction); backwards along the plan costs as much as forwards earns.
    assert terms(plan=0.2, v=0.8, alignment=0.5)["follow_plan"] == pytest.approx(0.1 * 0.8 * 0.5)
    assert terms(plan=0.2, v=0.8, alignment=-1.0)["follow_plan"] == pytest.approx(-0.1 * 0.8)
    paper = W._replace(follow_plan_heading=jnp.bool_(False))  # the paper's plain 0.1 v
    assert terms(plan=0.2, v=0.8, alignment=-1.0, w=paper)["follow_plan"] == pytest.approx(0.1 * 0.8)


def test_approach_plan_only_when_getting_closer():
    assert terms(prev_plan=0.9, plan=0.6)["approach_plan"] == pytest.approx(0.2 * 0.3, rel=1e-5)
    assert terms(prev_plan=0.6, plan=0.9)["approach_plan"] == 0.0


def test_abrupt_angular_change_penalty():
    # |delta omega| = 1.5 rad/s -> -(1.5^4) / 1000
    assert terms(omega=1.0, prev_omega=-0.5)["abrupt_turn"] == pytest.approx(-(1.5 ** 4) / 1000, rel=1e-5)
    assert terms(omega=0.7, prev_omega=0.7)["abrupt_turn"] == 0.0


def test_arena_gating_switches_plan_distance_and_smoothness_terms_off_near_obstacles():
    """As arena-rosnav's gating: distance to the plan and abrupt turns, not following the plan."""
    gated = W._replace(gate_near_obstacles=jnp.bool_(True))
    near = terms(w=gated, nearest=0.6, plan=0.1, v=1.0, prev_plan=0.3, omega=1.0)  # 0.6 < 0.345 + 0.35
    assert near["approach_plan"] == near["abrupt_turn"] == 0.0
    far = terms(w=gated, nearest=0.8, plan=0.1, v=1.0, prev_plan=0.3, omega=1.0)
    assert far["approach_plan"] == pytest.approx(0.2 * 0.2) and far["abrupt_turn"] < 0
    ungated = terms(nearest=0.6, plan=0.1, v=1.0, prev_plan=0.3, omega=1.0)
    assert near["follow_plan"] == far["follow_plan"] == ungated["follow_plan"] > 0
    assert ungated["approach_plan"] == far["approach_plan"] and ungated["abrupt_turn"] == far["abrupt_turn"]


def test_polar_goal():
    rho, phi = observations.polar(jnp.array([1.0, 1.0, math.pi / 2]), jnp.array([0.0, 1.0]))
    assert float(rho) == pytest.approx(1.0) and float(phi) == pytest.approx(math.pi / 2)
    rho, phi = observations.polar(jnp.array([0.0, 0.0, 0.0]), jnp.array([-1.0, -1e-7]))
    assert -math.pi <= float(phi) < math.pi


@pytest.mark.parametrize("gated", [False, True])
def test_environment_clearance_reaches_the_gate_when_gating_is_on(gated):
    """The gate passes only beyond safe_distance + gate_margin (0.695 m), so gating needs a clearance
    range that reaches farther (0.7 m; config validation refuses less); the default range, 0.4 m, covers
    the safe distance."""
    env, params = holonav_jax.make(agent=1, stage=1, pool_size=8, **{
        "reward.gate_near_obstacles": gated, "robot.clearance_range": 0.7 if gated else 0.4})
    reach = (env.config.window_cells - 1) * env.config.map.resolution
    assert reach == pytest.approx(env.config.robot.clearance_range)
    gate = env.config.reward.safe_distance + env.config.reward.gate_margin
    distance = np.asarray(params.pool.levels.distance[0])
    r, c = np.argwhere(distance > 1.5)[0]
    xy = jnp.array([(c + 0.5) * 0.1, (r + 0.5) * 0.1])
    clearance = float(env.static_clearance(params, jnp.int32(0), xy))
    assert clearance == pytest.approx(reach)  # capped: nothing within the window
    assert (clearance > gate) == gated
