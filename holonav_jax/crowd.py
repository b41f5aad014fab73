"""Dynamic obstacles: a social-force crowd walking between random targets.

Each member is a circle driven towards its target at its desired speed (relaxation time tau), pushed
away from the other members and from static obstacles (through the level's distance transform). A move
that would bring a member closer to a static obstacle than its radius is refused (it stops and takes a
new target), so members never pass through walls. The crowd ignores the robot, as pedsim's robot factor
0 does in arena-rosnav.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from holonav_jax import hashrng
from holonav_jax.config import CrowdConfig

# `distance_at(rows, cols) -> metres` reads the level's distance transform at integer cells.
DistanceLookup = Callable[[jax.Array, jax.Array], jax.Array]


class CrowdNumbers(NamedTuple):
    """The crowd settings that may change without recompiling (part of `EnvParams`): `CrowdConfig`'s
    numbers except the member count (an array shape), as traced scalars."""

    radius_min: jax.Array  # f32 m
    radius_max: jax.Array  # f32 m
    relaxation_time: jax.Array  # f32 s
    agent_strength: jax.Array  # f32 m/s^2
    agent_range: jax.Array  # f32 m
    wall_strength: jax.Array  # f32 m/s^2
    wall_range: jax.Array  # f32 m
    target_tolerance: jax.Array  # f32 m
    stuck_steps: jax.Array  # int32 steps
    robot_clearance: jax.Array  # f32 m (read by the level pool: spawn points away from the robot's start)

    @classmethod
    def from_config(cls, cfg: CrowdConfig) -> "CrowdNumbers":
        return cls(**{name: jnp.asarray(getattr(cfg, name), jnp.int32 if name == "stuck_steps" else jnp.float32)
                      for name in cls._fields})


class CrowdState(NamedTuple):
    position: jax.Array  # f32[M, 2] metres
    velocity: jax.Array  # f32[M, 2] m/s
    radius: jax.Array  # f32[M] metres
    speed: jax.Array  # f32[M] desired speed, m/s
    target: jax.Array  # f32[M, 2] metres
    active: jax.Array  # bool[M]
    steps_on_target: jax.Array  # int32[M] steps since the current target was drawn

    def circles(self) -> jax.Array:
        """f32[M, 3] (x, y, radius) for the laser; inactive members get radius 0 (absent)."""
        return jnp.concatenate([self.position, jnp.where(self.active, self.radius, 0.0)[..., None]], axis=-1)


def spawn(key: jax.Array, max_dynamic: int, numbers: CrowdNumbers, spawn_points: jax.Array, count: jax.Array,
          speed_min: jax.Array, speed_max: jax.Array) -> CrowdState:
    """`count` members (of `max_dynamic` slots) on distinct entries of `spawn_points` (f32[P, 2], P >=
    max_dynamic; the level pool draws them independently, free and away from the robot's start, so two
    entries can lie close together and members can start overlapping; their repulsion parts them unless
    they start on the very same point, where it has no direction and only their diverging targets do)."""
    m, p = max_dynamic, spawn_points.shape[0]
    s = hashrng.seed(key)
    member = jnp.arange(m)
    # Distinct points without a sort: offset + i * stride (mod P) with a stride coprime to P.
    strides = jnp.asarray([k for k in range(1, p + 1) if math.gcd(k, p) == 1], jnp.int32)
    stride = strides[hashrng.randint(s, 0, strides.shape[0])]
    index = (hashrng.randint(s, 1, p) + stride * member) % p
    target = spawn_points[hashrng.randint(s, 2 + member, p)]
    radius = hashrng.uniform(s, 2 + m + member, numbers.radius_min, numbers.radius_max)
    speed = hashrng.uniform(s, 2 + 2 * m + member, speed_min, speed_max)
    return CrowdState(
        position=spawn_points[index],
        velocity=jnp.zeros((m, 2)),
        radius=radius,
        speed=speed,
        target=target,
        active=jnp.arange(m) < count,
        steps_on_target=jnp.zeros(m, jnp.int32),
    )


def _cells(xy: jax.Array, resolution: float) -> tuple[jax.Array, jax.Array]:
    return jnp.floor(xy[..., 1] / resolution).astype(jnp.int32), jnp.floor(xy[..., 0] / resolution).astype(jnp.int32)


def static_clearance(xy: jax.Array, distance_at: DistanceLookup, resolution: float) -> jax.Array:
    """A lower bound (metres) of the distance from points `xy` to the nearest static obstacle: the cell
    centre's exact value minus half a cell diagonal."""
    r, c = _cells(xy, resolution)
    return distance_at(r, c) - resolution * math.sqrt(0.5)


def step(key: jax.Array, crowd: CrowdState, numbers: CrowdNumbers, spawn_points: jax.Array,
         distance_at: DistanceLookup, resolution: float, dt: float) -> CrowdState:
    """Advance the crowd by `dt` seconds (social force, explicit Euler, speed clipped to the desired one)."""
    pos, vel = crowd.position, crowd.velocity
    to_target = crowd.target - pos
    dist_target = jnp.linalg.norm(to_target, axis=1, keepdims=True)
    desired = crowd.speed[:, None] * to_target / jnp.maximum(dist_target, 1e-6)
    force = (desired - vel) / numbers.relaxation_time

    # Agent-agent repulsion (exponential in the gap between the circles).
    diff = pos[:, None, :] - pos[None, :, :]
    d = jnp.linalg.norm(diff, axis=2)
    pair = crowd.active[:, None] & crowd.active[None, :] & ~jnp.eye(pos.shape[0], dtype=bool)
    gap = d - (crowd.radius[:, None] + crowd.radius[None, :])
    push = jnp.where(pair, numbers.agent_strength * jnp.exp(-gap / numbers.agent_range), 0.0)
    force += jnp.sum(push[:, :, None] * diff / jnp.maximum(d, 1e-6)[:, :, None], axis=1)

    # Wall repulsion along the distance transform's gradient (central differences).
    r, c = _cells(pos, resolution)
    grad = jnp.stack([distance_at(r, c + 1) - distance_at(r, c - 1), distance_at(r + 1, c) - distance_at(r - 1, c)], 1)
    grad = jnp.where(jnp.isfinite(grad), grad, 0.0)
    grad = grad / jnp.maximum(jnp.linalg.norm(grad, axis=1, keepdims=True), 1e-6)
    wall_gap = static_clearance(pos, distance_at, resolution) - crowd.radius
    force += (numbers.wall_strength * jnp.exp(-wall_gap / numbers.wall_range))[:, None] * grad

    new_vel = vel + force * dt
    speed = jnp.linalg.norm(new_vel, axis=1, keepdims=True)
    new_vel = new_vel * jnp.minimum(1.0, crowd.speed[:, None] / jnp.maximum(speed, 1e-6))
    proposed = pos + new_vel * dt
    blocked = static_clearance(proposed, distance_at, resolution) < crowd.radius
    moving = crowd.active & ~blocked
    new_pos = jnp.where(moving[:, None], proposed, pos)
    new_vel = jnp.where(moving[:, None], new_vel, 0.0)

    reached = jnp.linalg.norm(crowd.target - new_pos, axis=1) < numbers.target_tolerance
    retarget = reached | blocked | (crowd.steps_on_target >= numbers.stuck_steps)
    fresh = spawn_points[hashrng.randint(hashrng.seed(key), jnp.arange(pos.shape[0]), spawn_points.shape[0])]
    return crowd._replace(
        position=new_pos,
        velocity=new_vel,
        target=jnp.where(retarget[:, None], fresh, crowd.target),
        steps_on_target=jnp.where(retarget, 0, crowd.steps_on_target + 1),
    )
