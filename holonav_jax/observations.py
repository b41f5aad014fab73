"""Observation layouts of the six agents (paper Table I) — the one place that defines index layouts.

| agent | scan  | global goal | subgoal  | waypoints | plan length |
|-------|-------|-------------|----------|-----------|-------------|
| 1     | 0-359 | 360, 361    | 362, 363 | 364-463   | -           |
| 2     | 0-359 | 360, 361    | -        | -         | -           |
| 3     | 0-359 | 360, 361    | 362, 363 | -         | 364         |
| 4     | 0-359 | 360, 361    | 362, 363 | -         | -           |
| 5     | 0-359 | 360, 361    | -        | -         | 362         |
| 6     | 0-359 | 360, 361    | -        | 362-461   | -           |

Every point is (rho, phi) in the robot frame; waypoints are interleaved rho0, phi0, rho1, phi1, ...
(indices shown for 360 beams and 50 waypoints).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from holonav_jax.robot import wrap_angle

# Block sizes: -1 = the beam count, -2 = two per waypoint.
_SCAN, _WAYPOINTS = -1, -2
LAYOUTS: dict[int, tuple[tuple[str, int], ...]] = {
    1: (("scan", _SCAN), ("goal", 2), ("subgoal", 2), ("waypoints", _WAYPOINTS)),
    2: (("scan", _SCAN), ("goal", 2)),
    3: (("scan", _SCAN), ("goal", 2), ("subgoal", 2), ("plan_length", 1)),
    4: (("scan", _SCAN), ("goal", 2), ("subgoal", 2)),
    5: (("scan", _SCAN), ("goal", 2), ("plan_length", 1)),
    6: (("scan", _SCAN), ("goal", 2), ("waypoints", _WAYPOINTS)),
}
SUPPORTED_AGENTS = tuple(sorted(LAYOUTS))
POINT_BLOCKS = ("goal", "subgoal", "waypoints")  # blocks of (rho, phi) pairs


class PlanFeatures(NamedTuple):
    """What the planners decided, in world coordinates (see planner.py)."""

    subgoal: jax.Array  # f32[2]
    waypoints: jax.Array  # f32[num_waypoints, 2]
    plan_length: jax.Array  # f32 metres of plan left


def layout(agent: int, num_beams: int, num_waypoints: int) -> dict[str, slice]:
    """Index slice of every block of `agent`'s observation."""
    out, start = {}, 0
    for name, size in LAYOUTS[agent]:
        size = {_SCAN: num_beams, _WAYPOINTS: 2 * num_waypoints}.get(size, size)
        out[name] = slice(start, start + size)
        start += size
    return out


def size(agent: int, num_beams: int, num_waypoints: int) -> int:
    """Length of agent `agent`'s observation vector."""
    return max(s.stop for s in layout(agent, num_beams, num_waypoints).values())


def uses_plan(agent: int) -> bool:
    """Whether `agent` observes anything of the global plan."""
    return any(name in ("subgoal", "waypoints", "plan_length") for name, _ in LAYOUTS[agent])


def polar(pose: jax.Array, point: jax.Array) -> jax.Array:
    """(rho, phi) of `point` (f32[..., 2]) in the robot frame of `pose`: metres and radians in [-pi, pi)."""
    dx, dy = point[..., 0] - pose[0], point[..., 1] - pose[1]
    return jnp.stack([jnp.hypot(dx, dy), wrap_angle(jnp.arctan2(dy, dx) - pose[2])], axis=-1)


def observe(agent: int, scan: jax.Array, pose: jax.Array, goal: jax.Array,
            plan: PlanFeatures | None = None) -> jax.Array:
    """f32 observation vector of `agent` (layout from `LAYOUTS`); `plan` is needed if `uses_plan(agent)`."""
    blocks = {"scan": lambda: scan, "goal": lambda: polar(pose, goal),
              "subgoal": lambda: polar(pose, plan.subgoal),
              "waypoints": lambda: polar(pose, plan.waypoints).reshape(-1),
              "plan_length": lambda: plan.plan_length[None]}
    return jnp.concatenate([blocks[name]() for name, _ in LAYOUTS[agent]]).astype(jnp.float32)
