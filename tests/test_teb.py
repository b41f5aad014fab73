"""The TEB-like planner's pieces against hand-computed values (its driving is checked in test_evaluate)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from holonav_jax.baselines import common, teb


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
