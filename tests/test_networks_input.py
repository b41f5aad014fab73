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


@pytest.mark.parametrize("agent", [1, 3])
def test_the_distance_scale_is_a_number_of_the_call(agent):
    """The whole network at distance scale 2 s on distances twice as long equals it at scale s: the scale
    reaches the network as an argument (`NetworkHyper`), one jitted function serves both scales, and at
    another scale the same observation gives another output."""
    import jax
    import jax.numpy as jnp

    from holonav_jax.config import EnvConfig
    from holonav_jax.train_config import NetworkConfig

    cfg = NetworkConfig(scan_groups=(4, 2), scan_channels=(4, 8), scan_features=8, joint_features=8, lstm_size=6,
                        head_size=8)
    net = networks.make_network(cfg, EnvConfig().replace(agent=agent, num_beams=BEAMS, num_waypoints=WAYPOINTS))
    idx = observations.layout(agent, BEAMS, WAYPOINTS)
    obs = np.abs(np.random.default_rng(0).normal(size=(3, max(i.stop for i in idx.values())))).astype(np.float32)
    doubled = obs.copy()
    for name, i in idx.items():
        if name == "plan_length":
            doubled[:, i] *= 2
        elif name != "scan":  # (rho, phi) pairs: rho doubled, the bearing kept
            doubled[:, i.start:i.stop:2] *= 2
    carry, start = networks.initial_carry(cfg, (3,)), jnp.zeros(3, bool)
    scale = networks.NetworkHyper(distance_scale=jnp.float32(SCALE))
    params = net.init(jax.random.PRNGKey(1), carry, obs, start, scale)
    step = jax.jit(net.apply)
    base = step(params, carry, obs, start, scale)
    same = step(params, carry, doubled, start, scale._replace(distance_scale=jnp.float32(2 * SCALE)))
    other = step(params, carry, obs, start, scale._replace(distance_scale=jnp.float32(2 * SCALE)))
    assert step._cache_size() == 1
    for a, b in zip(jax.tree_util.tree_leaves(base), jax.tree_util.tree_leaves(same)):
        np.testing.assert_array_equal(a, b)  # doubling a distance and its scale is exact in binary
    assert np.abs(np.asarray(base[3]) - np.asarray(other[3])).min() > 1e-4  # the value moves with the scale
