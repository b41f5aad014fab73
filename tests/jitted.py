"""Jitted library functions, one compiled copy per environment (or laser setting) for the whole session.

Run eagerly, every operation and loop of a function is compiled on its own: the first `env.reset` of an
environment takes ~15 s on a 2-core CPU against ~1.5 s jitted, and an eager laser scan compiles ~60
small programs. A fresh `jax.jit(...)` per test would trace again.
"""

from __future__ import annotations

import functools

import jax

from holonav_jax import lidar

_CACHE: dict = {}


def _cached(kind: str, env, make):
    if (kind, env) not in _CACHE:
        _CACHE[(kind, env)] = make()
    return _CACHE[(kind, env)]


def reset(env):
    """jitted `env.reset(key, params) -> (obs, state)`."""
    return _cached("reset", env, lambda: jax.jit(env.reset))


def reset_on_level(env):
    """jitted `env.reset_on_level(key, params, level id) -> (obs, state)`."""
    return _cached("reset_on_level", env, lambda: jax.jit(env.reset_on_level))


def batch_reset_on_level(env):
    """jitted `env.reset_on_level` vmapped over keys and level ids (params shared):
    `(keys [n, 2], params, level ids [n]) -> (obs [n, ...], state [n, ...])`."""
    return _cached("batch_reset_on_level", env,
                   lambda: jax.jit(jax.vmap(env.reset_on_level, in_axes=(0, None, 0))))


def reset_level_ids(env):
    """jitted `(keys [n, 2], params) -> level ids [n]` of `env.reset`."""
    return _cached("reset_level_ids", env,
                   lambda: jax.jit(jax.vmap(lambda k, p: env.reset(k, p)[1].level_id, in_axes=(0, None))))


def batch_reset(env):
    """jitted `env.reset` vmapped over keys: `(keys [n, 2], params) -> (obs [n, ...], state [n, ...])`."""
    return _cached("batch_reset", env, lambda: jax.jit(jax.vmap(env.reset, in_axes=(0, None))))


def batch_step(env):
    """jitted `env.step` vmapped over keys, states and actions (params shared)."""
    return _cached("batch_step", env, lambda: jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None))))


def step(env):
    """jitted `env.step(key, state, action, params)` (auto-resets at episode ends)."""
    return _cached("step", env, lambda: jax.jit(env.step))


def step_env(env):
    """jitted `env.step_env(key, state, action, params)` (no auto-reset)."""
    return _cached("step_env", env, lambda: jax.jit(env.step_env))


@functools.lru_cache(maxsize=None)
def scan(resolution: float, num_beams: int, max_range: float, with_circles: bool):
    """jitted `lidar.scan`: `(grid, pose[, circles]) -> ranges [num_beams]` in metres."""
    if with_circles:
        return jax.jit(lambda g, p, c: lidar.scan(g, resolution, p, num_beams, max_range, c))
    return jax.jit(lambda g, p: lidar.scan(g, resolution, p, num_beams, max_range))
