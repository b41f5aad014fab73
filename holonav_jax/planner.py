"""Wavefront global planner pieces.

`cost_to_go` is the wavefront (an 8-connected grid Dijkstra, computed as a jittable fixed-point
relaxation): the geodesic distance in metres from the goal cell to every cell. A diagonal step costs
sqrt(2) * res and is allowed only when both orthogonal neighbours it cuts past are traversable, so a
path never squeezes between two diagonal obstacles.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

# Relaxation sweeps per while-loop iteration: amortises the convergence test.
_SWEEPS_PER_CHECK = 8

_ORTHOGONAL = ((1, 0), (-1, 0), (0, 1), (0, -1))
_DIAGONAL = ((1, 1), (1, -1), (-1, 1), (-1, -1))


def _shift(a: jax.Array, dr: int, dc: int, fill) -> jax.Array:
    """out[r, c] = a[r + dr, c + dc], `fill` outside the array."""
    h, w = a.shape
    padded = jnp.pad(a, 1, constant_values=fill)
    return jax.lax.dynamic_slice(padded, (1 + dr, 1 + dc), (h, w))


def cost_to_go(traversable: jax.Array, goal_rc: jax.Array, resolution: float) -> jax.Array:
    """f32[H, W]: geodesic distance (metres) from every cell to `goal_rc`, `inf` where unreachable.

    Args:
      traversable: bool[H, W], True where the robot's centre may be (typically the occupancy grid
        inflated by the robot radius, negated).
      goal_rc: int[2], (row, col) of the goal cell. A non-traversable goal makes everything `inf`.
      resolution: metres per cell.
    """
    traversable = jnp.asarray(traversable, bool)
    goal_rc = jnp.asarray(goal_rc, jnp.int32)
    h, w = traversable.shape
    inf = jnp.float32(jnp.inf)
    step = jnp.float32(resolution)
    diag = jnp.float32(resolution * math.sqrt(2.0))
    # Diagonal move (dr, dc) from (r, c) needs (r + dr, c) and (r, c + dc) traversable.
    diag_ok = [(_shift(traversable, dr, 0, False) & _shift(traversable, 0, dc, False)) for dr, dc in _DIAGONAL]

    def relax(d):
        best = d
        for dr, dc in _ORTHOGONAL:
            best = jnp.minimum(best, _shift(d, dr, dc, inf) + step)
        for ok, (dr, dc) in zip(diag_ok, _DIAGONAL):
            best = jnp.minimum(best, jnp.where(ok, _shift(d, dr, dc, inf) + diag, inf))
        return jnp.where(traversable, best, inf)

    def sweeps(state):
        d, _ = state
        new = jax.lax.fori_loop(0, _SWEEPS_PER_CHECK, lambda _, x: relax(x), d)
        return new, jnp.any(new != d)

    inside = (goal_rc[0] >= 0) & (goal_rc[0] < h) & (goal_rc[1] >= 0) & (goal_rc[1] < w)
    goal_ok = inside & traversable[jnp.clip(goal_rc[0], 0, h - 1), jnp.clip(goal_rc[1], 0, w - 1)]
    d0 = jnp.full((h, w), inf).at[goal_rc[0], goal_rc[1]].set(jnp.where(goal_ok, 0.0, inf), mode="drop")
    d, _ = jax.lax.while_loop(lambda s: s[1], sweeps, (d0, goal_ok))
    return d
