"""The DWA planner's velocity samples (its driving is checked in test_evaluate)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from holonav_jax.baselines import dwa


def test_window_samples_include_zero_when_the_window_spans_it():
    # An even grid around 0 (40 samples, as arena's vth_samples) skips 0: DWA could never drive straight.
    ws = np.asarray(dwa.window_samples(jnp.float32(-0.32), jnp.float32(0.32), 40))
    assert ws.shape == (41,) and np.count_nonzero(ws == 0.0) == 1
    np.testing.assert_allclose(ws[:40], np.linspace(-0.32, 0.32, 40), atol=1e-6)
    # A window away from 0: the extra sample repeats the end nearest 0, nothing outside the window.
    ws = np.asarray(dwa.window_samples(jnp.float32(0.2), jnp.float32(0.7), 6))
    np.testing.assert_allclose(ws, [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.2], atol=1e-6)
    ws = np.asarray(dwa.window_samples(jnp.float32(-0.9), jnp.float32(-0.4), 3))
    np.testing.assert_allclose(ws, [-0.9, -0.65, -0.4, -0.4], atol=1e-6)
