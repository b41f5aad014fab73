"""The network's input encoding (`networks.preprocess`), by hand for the layouts of agents 1 and 3."""

from __future__ import annotations

import math

import numpy as np
import pytest

from holonav_jax import networks, observations

BEAMS, WAYPOINTS, RANGE, SCALE = 8, 2, 3.5, 10.0


@pytest.mark.parametrize("agent", [1, 3])
def test_scan_over_range_points_as_rho_cos_sin_and_plan_length_scaled(agent):
    idx = observations.layout(agent, BEAMS, WAYPOINTS)
    obs = np.zeros(max(i.stop for i in idx.values()), np.float32)
    obs[idx["scan"]] = np.linspace(0.0, 3.5, BEAMS)
    obs[idx["goal"]] = [5.0, math.pi]  # straight behind: cos -1, sin 0 (no jump at +-pi)
    want = {"goal": [0.5, -1.0, 0.0]}
    if "subgoal" in idx:
        obs[idx["subgoal"]] = [2.0, math.pi / 2]
        want["subgoal"] = [0.2, 0.0, 1.0]
    if "waypoints" in idx:
        obs[idx["waypoints"]] = [1.0, 0.0, 3.0, -math.pi / 6]
        want["waypoints"] = [0.1, 1.0, 0.0, 0.3, math.cos(math.pi / 6), -0.5]
    if "plan_length" in idx:
        obs[idx["plan_length"]] = 12.5
        want["plan_length"] = [1.25]
    scan, features = networks.preprocess(obs, agent, BEAMS, WAYPOINTS, RANGE, SCALE)
    np.testing.assert_allclose(scan, np.linspace(0.0, 1.0, BEAMS), atol=1e-6)
    expected = np.concatenate([want[name] for name in idx if name != "scan"])
    np.testing.assert_allclose(features, expected, atol=1e-6)
