"""The robot: unicycle kinematics and exact collision / clearance against the static grid."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class RobotLimits(NamedTuple):
    """Numbers of the robot that may change without recompiling (part of `EnvParams`)."""

    v_min: jax.Array  # m/s
    v_max: jax.Array  # m/s
    omega_max: jax.Array  # rad/s, |omega| <= omega_max
    goal_radius: jax.Array  # m
    dt: jax.Array  # s per step
    # m, the robot's circle: collisions and the planner's inflation (starts and goals keep
    # `MapNumbers.start_clearance`, which the config sets to this + map.spawn_margin)
    radius: jax.Array


def wrap_angle(a: jax.Array) -> jax.Array:
    """Angle wrapped to [-pi, pi)."""
    return (a + jnp.pi) % (2.0 * jnp.pi) - jnp.pi


def clip_action(action: jax.Array, limits: RobotLimits) -> jax.Array:
    """(v, omega) clipped to the limits."""
    return jnp.stack([jnp.clip(action[0], limits.v_min, limits.v_max),
                      jnp.clip(action[1], -limits.omega_max, limits.omega_max)])


# Turn per step (rad) below which `integrate` moves along the chord at the mid heading: there the arc
# formula's differences of sines cancel in float32 (centimetres wrong at 1e-5 rad), while the chord's
# relative error, (omega dt)^2 / 24, is below float32's resolution.
STRAIGHT_TURN_RAD = 1e-3


def integrate(pose: jax.Array, action: jax.Array, dt: jax.Array) -> jax.Array:
    """Pose `[x m, y m, heading rad]` after driving `action = (v m/s, omega rad/s)` for `dt` seconds along
    the exact arc (to float32 precision, at any omega)."""
    x, y, th = pose[0], pose[1], pose[2]
    v, w = action[0], action[1]
    turning = jnp.abs(w * dt) > STRAIGHT_TURN_RAD
    w_safe = jnp.where(turning, w, 1.0)
    th_new = th + w * dt
    arc_x = v / w_safe * (jnp.sin(th_new) - jnp.sin(th))
    arc_y = -v / w_safe * (jnp.cos(th_new) - jnp.cos(th))
    mid = th + 0.5 * w * dt
    dx = jnp.where(turning, arc_x, v * dt * jnp.cos(mid))
    dy = jnp.where(turning, arc_y, v * dt * jnp.sin(mid))
    return jnp.stack([x + dx, y + dy, wrap_angle(th_new)])


def static_clearance(window: jax.Array, origin_rc: jax.Array, xy: jax.Array, resolution: float,
                     reach: float) -> jax.Array:
    """Exact distance (m) from point `xy` to the nearest occupied cell of `window`, capped at `reach`.

    `window` is bool[n, n], a slice of the occupancy grid whose cell (0, 0) is grid cell `origin_rc`. The
    window must cover every cell within `reach` of `xy` (see `EnvConfig.window_cells`).
    """
    n = window.shape[0]
    idx = jnp.arange(n, dtype=jnp.float32)
    x_lo = (origin_rc[1] + idx) * resolution
    y_lo = (origin_rc[0] + idx) * resolution
    gx = jnp.maximum(jnp.maximum(x_lo - xy[0], xy[0] - (x_lo + resolution)), 0.0)  # [n] per column
    gy = jnp.maximum(jnp.maximum(y_lo - xy[1], xy[1] - (y_lo + resolution)), 0.0)  # [n] per row
    d2 = gy[:, None] ** 2 + gx[None, :] ** 2
    d2 = jnp.where(window, d2, jnp.inf)  # (not reach**2: its float32 root can round to 1 ulp below reach)
    return jnp.minimum(jnp.sqrt(jnp.min(d2)), reach)


def crowd_clearance(xy: jax.Array, circles: jax.Array) -> jax.Array:
    """Distance (m) from point `xy` to the nearest crowd circle's edge (negative inside; inf if none)."""
    d = jnp.hypot(circles[:, 0] - xy[0], circles[:, 1] - xy[1]) - circles[:, 2]
    return jnp.min(jnp.where(circles[:, 2] > 0, d, jnp.inf), initial=jnp.inf)
