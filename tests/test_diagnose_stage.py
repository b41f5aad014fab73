"""experiments/diagnose_stage.py: per-episode numbers and detour bins on a hand-made rollout record."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from holonav_jax.evaluate import Record

_spec = importlib.util.spec_from_file_location(
    "diagnose_stage", Path(__file__).resolve().parents[1] / "experiments" / "diagnose_stage.py")
diagnose = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(diagnose)


def _record():
    """Episode 0 drives +x at 1 m/s and reaches the goal at step 3 of 200; episode 1 stands still for
    200 steps (a timeout); episode 2 moves 0.5 m/s and collides at step 2."""
    T, E = 200, 3
    pos = np.zeros((T, E, 2))
    pos[:, 0, 0] = np.minimum(np.arange(1, T + 1), 3) * 0.1
    pos[:, 2, 1] = np.minimum(np.arange(1, T + 1), 2) * 0.05
    speed = np.zeros((T, E))
    speed[:, 0], speed[:, 2] = 1.0, 0.5
    valid = np.zeros((T, E), bool)
    valid[:3, 0], valid[:, 1], valid[:2, 2] = True, True, True
    reached = np.zeros((T, E), bool)
    reached[2, 0] = True
    collided = np.zeros((T, E), bool)
    collided[1, 2] = True
    return Record(position=pos, speed=speed, collided=collided, clearance=np.ones((T, E)), valid=valid,
                  reached=reached, crowd=np.zeros((T, E, 1, 2)), crowd_active=np.zeros((E, 1), bool),
                  crowd_radius=np.zeros((E, 1)))


def test_episode_summary_and_detour_bins():
    start = np.zeros((3, 2))
    goal = np.array([[0.3, 0.0], [4.0, 3.0], [0.0, 2.0]])
    geodesic = np.array([0.3, 7.5, 2.1])
    s = diagnose.episode_summary(start, goal, geodesic, _record(), dt=0.1)
    np.testing.assert_array_equal(s["success"], [True, False, False])
    np.testing.assert_array_equal(s["timeout"], [False, True, False])
    np.testing.assert_array_equal(s["collision"], [False, False, True])
    np.testing.assert_allclose(s["detour"], [1.0, 1.5, 1.05])
    np.testing.assert_allclose(s["mean_speed"], [1.0, 0.0, 0.5])
    np.testing.assert_allclose(s["slow_share"], [0.0, 1.0, 0.0])
    np.testing.assert_allclose(s["path"], [0.3, 0.0, 0.1])  # from the start pose
    np.testing.assert_allclose(s["tail_displacement"][1], 0.0)
    np.testing.assert_allclose(s["seconds"], [0.3, 20.0, 0.2])
    rows = diagnose.detour_table(s, [1.1, 1.3])
    assert [r[:2] for r in rows] == [("0.00-1.10", 2), ("1.30-inf", 1)]
    assert rows[0][2:] == pytest.approx((0.5, 0.5, 0.0))
    assert rows[1][2:] == pytest.approx((0.0, 0.0, 1.0))


@pytest.mark.parametrize("args, message", [
    (["--stage", "9"], "--stage: must be in 1..7"),
    (["--episodes", "0"], "--episodes: must be >= 1"),
    (["--bins", "1.1,x"], "--bins: must be increasing numbers"),
    (["--bins", "2,1.5"], "--bins: must be increasing numbers"),
    (["--plot", "maps.pdf"], "--plot: must name a .png file"),
])
def test_bad_arguments_exit_2_before_any_rollout(args, message, tmp_path, capsys):
    """Checked before the run is even read (a missing run folder here): no minutes of rollouts first."""
    assert diagnose.main([str(tmp_path / "no_run"), *args]) == 2
    assert message in capsys.readouterr().err
