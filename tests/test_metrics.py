"""Navigation metrics on hand-made trajectories."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from holonav_jax import metrics

DT = 0.1


def _episode(positions, speeds=None, collided=None, clearance=None, steps=None, success=True, shortest=1.0, pad=5):
    positions = np.asarray(positions, np.float32)
    n = len(positions)
    speeds = np.zeros(n) if speeds is None else np.asarray(speeds)
    collided = np.zeros(n, bool) if collided is None else np.asarray(collided, bool)
    clearance = np.ones(n) if clearance is None else np.asarray(clearance)
    valid = np.arange(n + pad) < (n if steps is None else steps)
    padded = lambda a, fill: np.concatenate([a, np.full((pad, *a.shape[1:]), fill, a.dtype)])  # noqa: E731
    return metrics.Episode(positions=jnp.asarray(padded(positions, 99.0)), speeds=jnp.asarray(padded(speeds, 99.0)),
                           collided=jnp.asarray(padded(collided, True)), clearance=jnp.asarray(padded(clearance, -1.0)),
                           valid=jnp.asarray(valid), success=jnp.asarray(success), shortest=jnp.float32(shortest))


def test_collisions_count_rising_edges_only():
    ep = _episode(np.zeros((8, 2)), collided=[False, True, True, False, True, False, False, True])
    assert int(metrics.collision_events(ep.collided, ep.valid)) == 3  # the padding (all True) is ignored
    ep = _episode(np.zeros((3, 2)), collided=[True, True, False])
    assert int(metrics.collision_events(ep.collided, ep.valid)) == 1  # contact from the first step


def test_straight_line_at_constant_speed():
    xs = np.arange(11) * 0.05
    ep = _episode(np.stack([xs, np.zeros(11)], 1), speeds=np.full(11, 0.5), shortest=0.4)
    m = jax.jit(metrics.episode_metrics, static_argnums=1)(ep, DT)
    assert float(m["path_length"]) == pytest.approx(0.5, abs=1e-6)
    assert float(m["mean_curvature"]) == pytest.approx(0.0, abs=1e-6)
    assert float(m["mean_abs_jerk"]) == pytest.approx(0.0, abs=1e-5)
    assert float(m["time_to_goal"]) == pytest.approx(1.0, abs=1e-6)  # 11 poses = 10 steps of 0.1 s
    assert float(m["spl"]) == pytest.approx(0.4 / 0.5, abs=1e-6)
    assert float(m["min_clearance"]) == 1.0


def test_circle_has_curvature_one_over_radius():
    radius = 2.0
    t = np.linspace(0, 1.5, 40)
    ep = _episode(np.stack([radius * np.cos(t), radius * np.sin(t)], 1))
    assert float(metrics.mean_curvature(ep.positions, ep.valid)) == pytest.approx(1 / radius, rel=1e-3)


def test_jerk_is_the_true_derivative():
    """Speed v(t) = 3 t^2 along the path -> jerk d^2v/dt^2 = 6 m/s^3 (not 6 * dt^2 per sample)."""
    t = np.arange(12) * DT
    ep = _episode(np.zeros((12, 2)), speeds=3 * t**2)
    assert float(metrics.mean_abs_jerk(ep.speeds, ep.valid, DT)) == pytest.approx(6.0, rel=1e-3)


def test_standing_still_has_no_curvature_and_failures_no_time():
    ep = _episode(np.zeros((6, 2)), success=False, clearance=[1.0, 0.5, 0.2, 0.4, 0.9, 1.0])
    m = metrics.episode_metrics(ep, DT)
    assert math.isnan(float(m["mean_curvature"])) and math.isnan(float(m["time_to_goal"]))
    assert float(m["spl"]) == 0.0 and float(m["min_clearance"]) == pytest.approx(0.2)


def test_spl_hand_cases():
    assert float(metrics.spl(jnp.array(True), 5.0, 6.25)) == pytest.approx(0.8)
    assert float(metrics.spl(jnp.array(True), 5.0, 4.0)) == pytest.approx(1.0)  # shorter than the shortest path: capped
    assert float(metrics.spl(jnp.array(False), 5.0, 5.0)) == 0.0


# t_{0.975, dof} from the tables
T95 = {1: 12.706205, 2: 4.302653, 3: 3.182446, 4: 2.776445, 10: 2.228139, 29: 2.045230, 149: 1.976013}


def test_student_t_quantiles_and_p_values_are_the_tables():
    for dof, t in T95.items():
        assert metrics.student_t_95(dof) == pytest.approx(t, abs=2e-6), dof
        assert metrics.student_t_central(t, dof) == pytest.approx(0.95, abs=1e-6), dof  # tables: 6 decimals
    # closed forms: dof 1 (Cauchy) 2 atan(t) / pi, dof 2 t / sqrt(2 + t^2); a two-sided p of t = 2 at 10 dof
    assert metrics.student_t_central(1.5, 1) == pytest.approx(2 * math.atan(1.5) / math.pi)
    assert metrics.student_t_central(1.5, 2) == pytest.approx(1.5 / math.sqrt(2 + 1.5**2))
    assert 1 - metrics.student_t_central(2.0, 10) == pytest.approx(0.073388, abs=1e-6)
    assert metrics.student_t_central(-2.0, 10) == metrics.student_t_central(2.0, 10)


def test_wilson_and_t_intervals():
    low, high = metrics.wilson_interval(8, 10)
    assert (low, high) == pytest.approx((0.4902, 0.9433), abs=1e-4)  # textbook value
    assert metrics.wilson_interval(0, 7)[0] == 0.0 and metrics.wilson_interval(20, 20)[1] == 1.0  # not -3e-17
    s = metrics.summarize(np.array([1.0, 2.0, 3.0, np.nan]))
    assert s.count == 3 and s.mean == pytest.approx(2.0)
    assert s.high - s.mean == pytest.approx(T95[2] * 1.0 / math.sqrt(3), rel=1e-6)
    r = metrics.summarize(np.array([1, 1, 0, 1, 1, 1, 1, 0, 1, 1.0]), rate=True)
    assert (r.low, r.high) == pytest.approx((0.4902, 0.9433), abs=1e-4)


def test_t_interval_is_clipped_to_the_metric_range():
    spl = np.array([1.0] * 28 + [0.6, 0.5])  # mean 0.97, half-width 2.045 * 0.1149 / sqrt(30) = 0.0429
    s = metrics.summarize(spl, bounds=(0.0, 1.0))
    half = T95[29] * np.std(spl, ddof=1) / math.sqrt(30)
    assert s.mean + half > 1.0  # the unclipped interval would pass SPL's maximum ...
    assert s.high == 1.0 and s.low == pytest.approx(s.mean - half, rel=1e-6)  # ... the clipped one stops there
    lengths = np.array([0.0, 0.0, 0.0, 3.0])  # mean 0.75, half-width 1.47: would go below 0 m
    s = metrics.summarize(lengths, bounds=(0.0, math.inf))
    assert s.low == 0.0 and s.high == pytest.approx(0.75 + T95[3] * 1.5 / 2, rel=1e-6)
    inside = metrics.summarize(np.array([0.4, 0.5, 0.6]), bounds=(0.0, 1.0))  # far from the bounds: untouched
    assert inside.high - inside.mean == pytest.approx(inside.mean - inside.low, rel=1e-9)
    assert math.isnan(metrics.summarize(np.array([0.5]), bounds=(0.0, 1.0)).high)  # one value: no interval


def test_metrics_vmap_over_episodes():
    eps = [_episode(np.stack([np.arange(6) * s, np.zeros(6)], 1), speeds=np.full(6, s / DT)) for s in (0.01, 0.02)]
    batch = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *eps)
    m = jax.vmap(lambda e: metrics.episode_metrics(e, DT))(batch)
    np.testing.assert_allclose(m["path_length"], [0.05, 0.10], atol=1e-6)
