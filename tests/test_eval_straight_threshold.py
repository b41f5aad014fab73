"""experiments/eval_straight_threshold.py: the threshold reaches the compiled step, and bad input exits 2."""

import jax
import jax.numpy as jnp
import numpy as np

from experiments import eval_straight_threshold as script
from holonav_jax import evaluate, robot

POSE = np.array([1.0, 2.0, 0.3], np.float32)
ACTION = np.array([0.3, 1e-5], np.float32)  # 0.3 m/s, 1e-5 rad/s: below the fix's threshold, above the old one
DT = np.float32(0.1)


def _arc_float32():
    """The arc formula in float32, as the step before the fix computed it at this turn rate."""
    x, y, th = POSE
    v, w = ACTION
    th_new = np.float32(th + w * DT)
    return np.array([x + v / w * (np.sin(th_new) - np.sin(th)), y - v / w * (np.cos(th_new) - np.cos(th))],
                    np.float32)


def _chord_float64():
    x, y, th = POSE.astype(np.float64)
    v, w = ACTION.astype(np.float64)
    mid = th + 0.5 * w * float(DT)
    return np.array([x + v * float(DT) * np.cos(mid), y + v * float(DT) * np.sin(mid)])


def test_the_threshold_reaches_the_jitted_step_and_is_put_back(monkeypatch):
    seen = {}

    def fake_main(argv):  # stands in for the evaluator: traces the step while the threshold is set
        seen["argv"] = argv
        step = jax.jit(lambda pose, action, dt: robot.integrate(pose, action, dt))  # a new trace, not a cached one
        seen["xy"] = np.asarray(step(jnp.asarray(POSE), jnp.asarray(ACTION), DT))[:2]
        return 0

    monkeypatch.setattr(evaluate, "main", fake_main)
    assert script.main(["1e-7", "planners=dwa"]) == 0
    assert seen["argv"] == ["planners=dwa"]
    np.testing.assert_allclose(seen["xy"], _arc_float32(), atol=1e-6)
    # the old formula is off by more than half a millimetre here; the fixed step is exact
    assert np.abs(seen["xy"] - _chord_float64()).max() > 5e-4
    assert robot.STRAIGHT_TURN_RAD == 1e-3
    fixed = np.asarray(robot.integrate(jnp.asarray(POSE), jnp.asarray(ACTION), DT))[:2]
    np.testing.assert_allclose(fixed, _chord_float64(), atol=1e-6)


def test_bad_thresholds_exit_2_and_name_the_argument(capsys):
    for bad in ("abc", "0", "-1e-3", "nan"):
        assert script.main([bad, "planners=dwa"]) == 2
        assert "threshold" in capsys.readouterr().err
    assert robot.STRAIGHT_TURN_RAD == 1e-3
