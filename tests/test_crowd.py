"""The crowd (social force, `crowd.py`): spawn draws and one step's forces worked out by hand, and the
built-in scenarios' crowds as the paper's Sec. V describes them."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from holonav_jax import crowd, evaluate, scenarios
from holonav_jax.config import CrowdConfig
from tests import jitted

CFG = CrowdConfig()
NUMBERS = crowd.CrowdNumbers.from_config(CFG)
RES, DT = 0.1, 0.1
# One compiled step per distance field and crowd size (run eagerly, each of its operations compiles on its own).
jit_step = jax.jit(crowd.step, static_argnums=(4, 5, 6))


def _open_space(r, c):
    """The distance field of a world without static obstacles (near enough: 100 m everywhere)."""
    return jnp.full(jnp.shape(r), 100.0)


def _wall_to_the_west(r, c):
    """The distance field of a wall along x = 0: m from each cell centre to it."""
    return (jnp.asarray(c, jnp.float32) + 0.5) * RES + 0.0 * r


def _members(position, target, radius, speed):
    n = len(position)
    return crowd.CrowdState(position=jnp.asarray(position, jnp.float32), velocity=jnp.zeros((n, 2)),
                            radius=jnp.asarray(radius, jnp.float32), speed=jnp.asarray(speed, jnp.float32),
                            target=jnp.asarray(target, jnp.float32), active=jnp.ones(n, bool),
                            steps_on_target=jnp.zeros(n, jnp.int32))


def test_spawn_draws_within_the_ranges_on_distinct_points():
    points = jnp.asarray(np.random.default_rng(0).uniform(1.0, 19.0, (40, 2)), jnp.float32)
    for seed in range(4):
        members = jax.device_get(crowd.spawn(jax.random.PRNGKey(seed), CFG.max_dynamic, NUMBERS, points,
                                             jnp.int32(10), 0.6, 1.0))
        assert members.active.sum() == 10 and members.active[:10].all()
        assert ((0.6 <= members.speed) & (members.speed <= 1.0)).all()
        assert ((CFG.radius_min <= members.radius) & (members.radius <= CFG.radius_max)).all()
        assert len({tuple(p) for p in members.position}) == CFG.max_dynamic  # distinct spawn points
        assert all(any(np.array_equal(t, p) for p in np.asarray(points)) for t in members.target)
        np.testing.assert_array_equal(members.velocity, 0.0)


def test_one_member_at_rest_accelerates_towards_its_target():
    """No neighbour, no wall: dv = (desired - v) / tau x dt, desired = speed towards the target."""
    start = _members([[5.0, 5.0]], [[8.0, 9.0]], [0.3], [0.5])
    moved = jit_step(jax.random.PRNGKey(0), start, NUMBERS, jnp.zeros((4, 2)), _open_space, RES, DT)
    want_v = 0.5 * np.array([3.0, 4.0]) / 5.0 / CFG.relaxation_time * DT
    np.testing.assert_allclose(moved.velocity[0], want_v, atol=1e-6)
    np.testing.assert_allclose(moved.position[0], np.array([5.0, 5.0]) + want_v * DT, atol=1e-6)


def test_two_members_walking_at_each_other_push_each_other_back():
    """Head on, 0.9 m apart centre to centre (gap 0.4 m between radii of 0.25 m): each one's step is its
    drive to the target less the repulsion strength x exp(-gap / range), along the line between them."""
    start = _members([[5.0, 5.0], [5.9, 5.0]], [[9.0, 5.0], [1.0, 5.0]], [0.25, 0.25], [0.5, 0.5])
    moved = jit_step(jax.random.PRNGKey(0), start, NUMBERS, jnp.zeros((4, 2)), _open_space, RES, DT)
    drive = 0.5 / CFG.relaxation_time
    push = CFG.agent_strength * math.exp(-0.4 / CFG.agent_range)
    np.testing.assert_allclose(moved.velocity[0], [(drive - push) * DT, 0.0], atol=1e-6)
    np.testing.assert_allclose(moved.velocity[1], [-(drive - push) * DT, 0.0], atol=1e-6)

    def closest(cfg):  # the smallest gap between the two while they walk on
        state, gap = start, np.inf
        for t in range(40):
            state = jit_step(jax.random.PRNGKey(t), state, crowd.CrowdNumbers.from_config(cfg), jnp.zeros((4, 2)),
                               _open_space, RES, DT)
            gap = min(gap, float(jnp.linalg.norm(state.position[0] - state.position[1])) - 0.5)
        return gap
    with_repulsion = closest(CFG)
    assert 0.0 < with_repulsion < 0.4  # they never overlap
    assert closest(dataclasses.replace(CFG, agent_strength=0.0)) < with_repulsion


def test_a_wall_pushes_a_member_away_along_the_distance_field():
    """0.5 m from a wall on its west, walking north: the wall adds strength x exp(-gap / range) eastwards,
    the gap being the clearance (cell centre's distance less half a cell diagonal) less the radius."""
    start = _members([[0.55, 5.05]], [[0.55, 9.05]], [0.2], [0.5])
    moved = jit_step(jax.random.PRNGKey(0), start, NUMBERS, jnp.zeros((4, 2)), _wall_to_the_west, RES, DT)
    gap = 0.55 - RES * math.sqrt(0.5) - 0.2
    np.testing.assert_allclose(moved.velocity[0, 0], CFG.wall_strength * math.exp(-gap / CFG.wall_range) * DT,
                               rtol=1e-5)
    np.testing.assert_allclose(moved.velocity[0, 1], 0.5 / CFG.relaxation_time * DT, atol=1e-6)


def test_a_move_into_a_wall_is_refused_and_the_member_takes_a_new_target():
    """Without the wall's push (strength 0), a member 0.42 m from a wall on its west walking at it at
    0.5 m/s: the step would end 0.37 m from it, in a cell whose clearance bound (0.35 m less half a cell
    diagonal) is below its 0.3 m radius, so it stays, stops and draws a new target from the spawn points."""
    start = _members([[0.42, 5.05]], [[0.0, 5.05]], [0.3], [0.5])._replace(velocity=jnp.array([[-0.5, 0.0]]))
    spawn_points = jnp.full((4, 2), 3.0)
    numbers = crowd.CrowdNumbers.from_config(dataclasses.replace(CFG, wall_strength=0.0))
    moved = jit_step(jax.random.PRNGKey(0), start, numbers, spawn_points, _wall_to_the_west, RES, DT)
    np.testing.assert_array_equal(moved.position, start.position)
    np.testing.assert_array_equal(moved.velocity, 0.0)
    np.testing.assert_array_equal(moved.target, [[3.0, 3.0]])
    assert int(moved.steps_on_target[0]) == 0
    # Heading away from the wall, the same member walks on.
    away = start._replace(velocity=jnp.array([[0.5, 0.0]]), target=jnp.array([[5.0, 5.05]]))
    moved = jit_step(jax.random.PRNGKey(0), away, numbers, spawn_points, _wall_to_the_west, RES, DT)
    assert float(moved.position[0, 0]) == pytest.approx(0.42 + 0.5 * DT, abs=1e-6)


def test_members_that_are_not_active_neither_push_nor_move():
    """The head-on pair above with the second member inactive: the first one's step is its drive alone,
    as if it were alone, and the second stays where it is."""
    pair = _members([[5.0, 5.0], [5.9, 5.0]], [[9.0, 5.0], [1.0, 5.0]], [0.25, 0.25], [0.5, 0.5])
    pair = pair._replace(active=jnp.array([True, False]))
    moved = jit_step(jax.random.PRNGKey(0), pair, NUMBERS, jnp.zeros((4, 2)), _open_space, RES, DT)
    np.testing.assert_allclose(moved.velocity[0], [0.5 / CFG.relaxation_time * DT, 0.0], atol=1e-6)
    np.testing.assert_array_equal(moved.position[1], pair.position[1])
    np.testing.assert_array_equal(moved.velocity[1], 0.0)


@pytest.mark.xdist_group("evaluation")
@pytest.mark.parametrize("name, count, low, high", [("obs5", 5, 0.3, 0.6), ("obs20", 20, 0.3, 0.6),
                                                     ("running", 10, 0.6, 1.0)])
def test_a_scenario_s_crowd_is_the_one_its_row_describes(name, count, low, high):
    """"5 / 20 moving obstacles" at the training speeds, "10 running obstacles (0.6-1.0 m/s)": every
    episode starts with that many active members, each at a desired speed in the range."""
    scenario = scenarios.SCENARIOS[name]
    env = evaluate.env_for(2, 200)
    params = scenarios.build_params(env, scenario)
    keys = scenarios.episode_keys(scenario, 4)
    _, state = jitted.batch_reset_on_level(env)(keys, params, scenarios.episode_levels(scenario, 4))
    members = jax.device_get(state.crowd)
    np.testing.assert_array_equal(members.active.sum(axis=1), count)
    speeds = members.speed[members.active]
    assert ((low <= speeds) & (speeds <= high)).all()


@pytest.mark.xdist_group("evaluation")
def test_an_evaluation_episode_is_the_same_whatever_the_episode_count():
    """Episode e of a scenario starts from the same state in an evaluation of 2 episodes and of 4 (what
    `experiments/paired_eval.py --shared-episodes` pairs on): same map, start, goal and crowd."""
    scenario = scenarios.SCENARIOS["obs5"]
    env = evaluate.env_for(2, 200)
    params = scenarios.build_params(env, scenario)
    states = []
    for episodes in (2, 4):
        keys = scenarios.episode_keys(scenario, episodes)
        levels = scenarios.episode_levels(scenario, episodes)
        states.append(jax.device_get(jitted.batch_reset_on_level(env)(keys, params, levels)))
    (obs2, state2), (obs4, state4) = states
    jax.tree.map(lambda a, b: np.testing.assert_array_equal(a, b[:2]), (obs2, state2), (obs4, state4))
    assert not np.array_equal(state4.crowd.position[0], state4.crowd.position[1])  # the episodes do differ
