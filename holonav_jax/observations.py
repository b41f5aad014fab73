"""Observation layouts of the agents (paper Table I).

Until the holistic stack lands only agent 2 exists: the scan followed by the global goal as
(rho, phi) in the robot frame. The table below is the single place that defines index layouts.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from holonav_jax.robot import wrap_angle

# agent -> ordered (block name, size) pairs; sizes of "scan" follow the beam count.
LAYOUTS: dict[int, tuple[tuple[str, int], ...]] = {
    2: (("scan", -1), ("goal", 2)),
}
SUPPORTED_AGENTS = tuple(sorted(LAYOUTS))


def layout(agent: int, num_beams: int) -> dict[str, slice]:
    """Index slice of every block of `agent`'s observation."""
    out, start = {}, 0
    for name, size in LAYOUTS[agent]:
        size = num_beams if size < 0 else size
        out[name] = slice(start, start + size)
        start += size
    return out


def size(agent: int, num_beams: int) -> int:
    return max(s.stop for s in layout(agent, num_beams).values())


def polar(pose: jax.Array, point: jax.Array) -> jax.Array:
    """(rho, phi): distance (m) and bearing (rad, [-pi, pi)) of `point` in the robot frame of `pose`."""
    dx, dy = point[0] - pose[0], point[1] - pose[1]
    return jnp.stack([jnp.hypot(dx, dy), wrap_angle(jnp.arctan2(dy, dx) - pose[2])])


def observe(agent: int, scan: jax.Array, pose: jax.Array, goal: jax.Array) -> jax.Array:
    """f32 observation vector of `agent` (layout from `LAYOUTS`)."""
    blocks = {"scan": scan, "goal": polar(pose, goal)}
    return jnp.concatenate([blocks[name] for name, _ in LAYOUTS[agent]]).astype(jnp.float32)
