"""Navigation metrics of recorded episodes (jittable and vmappable: one episode per call, padded).

An episode is given as fixed-length arrays with a `valid` mask (entries 0..n-1 of the episode are True;
entry 0 is the start pose, so n valid entries are n - 1 steps): positions f32[T, 2] (m), speeds f32[T]
(m/s), the collision flag, and the clearance of every entry (m from the robot's centre to the nearest
obstacle at the pose the step attempted; `evaluate` records it exactly for static obstacles up to its
`clearance_reach`, 5 m by default).

Definitions (reference/baselines-metrics.md):
- collisions: rising edges free -> contact (a contact held over several steps counts once);
- path length: sum of |p_{t+1} - p_t| over the episode;
- time to goal: steps x dt (steps = valid entries - 1), successful episodes only (NaN otherwise);
- SPL (Anderson et al. 2018): success x shortest / max(path length, shortest), where `shortest` is the
  length of the shortest path to the goal region (`evaluate` uses the any-angle path of `shortest_path`
  less the goal radius, so that the optimal path scores 1 but for the last step's way into the goal disc:
  up to one step, 0.1 m, so SPL stays slightly below 1: at most 0.995 in the committed episodes);
- jerk: the true third derivative of position along the path, i.e. the second difference of the speed
  divided by dt^2 (arena-evaluation forgets the division), mean of its absolute value, m/s^3;
- curvature: Menger curvature 4 * area / (product of the sides) of consecutive position triples, mean
  over triples whose sides are all longer than `min_segment` (a robot standing still has no curvature);
- minimum clearance over the episode.

`summarize` gives the mean and a 95 % interval over episodes: Wilson for rates, otherwise Student's t
(mean +- t_{0.975, n-1} s / sqrt(n): with few values, e.g. a time to goal over a handful of successes, the
normal 1.96 would be far too narrow) clipped to the metric's range (an SPL interval never passes 1, a
length never goes below 0).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

_Z95 = 1.959964  # two-sided 95 % normal quantile


class Episode(NamedTuple):
    positions: jax.Array  # f32[T, 2] m
    speeds: jax.Array  # f32[T] m/s
    collided: jax.Array  # bool[T] in contact at this step
    clearance: jax.Array  # f32[T] m to the nearest obstacle
    valid: jax.Array  # bool[T] step belongs to the episode
    success: jax.Array  # bool reached the goal within the limits
    shortest: jax.Array  # f32 m, shortest path from the start to the goal region (for SPL)


def collision_events(collided: jax.Array, valid: jax.Array) -> jax.Array:
    """int32 number of rising edges free -> contact (contact at the first step counts as one)."""
    c = collided & valid
    previous = jnp.concatenate([jnp.zeros(1, bool), c[:-1]])
    return jnp.sum(c & ~previous).astype(jnp.int32)


def path_length(positions: jax.Array, valid: jax.Array) -> jax.Array:
    """f32 metres driven over the valid steps."""
    seg = jnp.linalg.norm(jnp.diff(positions, axis=0), axis=-1)
    return jnp.sum(jnp.where(valid[1:] & valid[:-1], seg, 0.0))


def spl(success: jax.Array, shortest: jax.Array, length: jax.Array) -> jax.Array:
    """Success weighted by path length in [0, 1]: success * shortest / max(length, shortest)."""
    return jnp.where(success, shortest / jnp.maximum(jnp.maximum(length, shortest), 1e-9), 0.0)


def mean_abs_jerk(speeds: jax.Array, valid: jax.Array, dt: float) -> jax.Array:
    """f32 m/s^3: mean |second difference of speed| / dt^2 over the valid triples (NaN if none)."""
    d2 = (speeds[2:] - 2.0 * speeds[1:-1] + speeds[:-2]) / dt**2
    ok = valid[2:] & valid[1:-1] & valid[:-2]
    return jnp.sum(jnp.where(ok, jnp.abs(d2), 0.0)) / jnp.where(jnp.any(ok), jnp.sum(ok), jnp.nan)


def mean_curvature(positions: jax.Array, valid: jax.Array, min_segment: float = 1e-3) -> jax.Array:
    """f32 1/m: mean Menger curvature of consecutive position triples with sides > `min_segment`."""
    p0, p1, p2 = positions[:-2], positions[1:-1], positions[2:]
    a = jnp.linalg.norm(p1 - p0, axis=-1)
    b = jnp.linalg.norm(p2 - p1, axis=-1)
    c = jnp.linalg.norm(p2 - p0, axis=-1)
    cross = (p1[:, 0] - p0[:, 0]) * (p2[:, 1] - p0[:, 1]) - (p1[:, 1] - p0[:, 1]) * (p2[:, 0] - p0[:, 0])
    ok = valid[2:] & valid[1:-1] & valid[:-2] & (a > min_segment) & (b > min_segment) & (c > min_segment)
    kappa = 2.0 * jnp.abs(cross) / jnp.where(ok, a * b * c, 1.0)  # 4 * area = 2 * |cross|
    return jnp.sum(jnp.where(ok, kappa, 0.0)) / jnp.where(jnp.any(ok), jnp.sum(ok), jnp.nan)


def episode_metrics(ep: Episode, dt: float) -> dict[str, jax.Array]:
    """Every metric of one episode (scalars; NaN where undefined)."""
    steps = jnp.sum(ep.valid) - 1  # entry 0 is the start pose
    length = path_length(ep.positions, ep.valid)
    return {
        "success": ep.success.astype(jnp.float32),
        "collisions": collision_events(ep.collided, ep.valid).astype(jnp.float32),
        "path_length": length,
        "time_to_goal": jnp.where(ep.success, steps * dt, jnp.nan),
        "spl": spl(ep.success, ep.shortest, length),
        "mean_abs_jerk": mean_abs_jerk(ep.speeds, ep.valid, dt),
        "mean_curvature": mean_curvature(ep.positions, ep.valid),
        "min_clearance": jnp.min(jnp.where(ep.valid, ep.clearance, jnp.inf)),
    }


# ------------------------------------------------------------------------------------------ over episodes
class Summary(NamedTuple):
    mean: float
    low: float  # 95 % interval
    high: float
    count: int  # episodes with a defined value


def wilson_interval(successes: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a rate, within [0, 1] (rounding would leave 0 of n at -3e-17)."""
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1 + _Z95**2 / n
    centre = (p + _Z95**2 / (2 * n)) / denom
    half = _Z95 * math.sqrt(p * (1 - p) / n + _Z95**2 / (4 * n * n)) / denom
    return max(centre - half, 0.0), min(centre + half, 1.0)


def student_t_central(t: float, dof: int) -> float:
    """P(|T| <= t) for Student's t with `dof` (an integer >= 1) degrees of freedom: the finite series of
    Abramowitz & Stegun 26.7.3 (odd dof) and 26.7.4 (even). 1 - this is the two-sided p of a t statistic."""
    theta = math.atan(abs(t) / math.sqrt(dof))
    c2, sin = math.cos(theta) ** 2, math.sin(theta)
    if dof % 2:
        term = total = math.cos(theta) if dof > 1 else 0.0
        for k in range(1, (dof - 3) // 2 + 1):
            term *= c2 * (2 * k) / (2 * k + 1)
            total += term
        return 2.0 / math.pi * (theta + sin * total)
    term = total = 1.0
    for k in range(1, (dof - 2) // 2 + 1):
        term *= c2 * (2 * k - 1) / (2 * k)
        total += term
    return sin * total


@functools.lru_cache(maxsize=None)
def student_t_95(dof: int) -> float:
    """t_{0.975, dof}: the half-width factor of a two-sided 95 % interval (12.71 for 1, 1.976 for 149)."""
    low, high = 0.0, 1e3
    for _ in range(100):  # bisection on the central probability (increasing in t) to float precision
        mid = 0.5 * (low + high)
        low, high = (mid, high) if student_t_central(mid, dof) < 0.95 else (low, mid)
    return 0.5 * (low + high)


def summarize(values: np.ndarray, rate: bool = False,
              bounds: tuple[float, float] = (-math.inf, math.inf)) -> Summary:
    """Mean and 95 % interval over episodes, ignoring NaN.

    Rates (0/1 values) get the Wilson interval. Other metrics get Student's t interval
    mean +- t_{0.975, n-1} s / sqrt(n) (1.976 at 150 values, 2.78 at 5), clipped to `bounds` (the range
    the metric can take): near a bound, e.g. an SPL of 0.98 over 30 episodes, the unclipped interval
    would claim values the metric cannot have.
    """
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    n = len(v)
    if n == 0:
        return Summary(math.nan, math.nan, math.nan, 0)
    mean = float(v.mean())
    if rate:
        low, high = wilson_interval(int(round(v.sum())), n)
    else:
        half = student_t_95(n - 1) * float(v.std(ddof=1)) / math.sqrt(n) if n > 1 else math.nan
        low, high = max(mean - half, bounds[0]), min(mean + half, bounds[1])
    return Summary(mean, low, high, n)
