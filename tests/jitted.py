"""Jitted environment functions, one compiled copy per environment for the whole test session.

Run eagerly, the first `env.reset` of an environment takes ~15 s on a 2-core CPU (every operation and
loop of it compiled on its own) against ~1.5 s jitted; a fresh `jax.jit(...)` per test would trace again.
"""

from __future__ import annotations

import jax

_CACHE: dict = {}


def _cached(kind: str, env, make):
    if (kind, env) not in _CACHE:
        _CACHE[(kind, env)] = make()
    return _CACHE[(kind, env)]


def reset(env):
    """jitted `env.reset(key, params) -> (obs, state)`."""
    return _cached("reset", env, lambda: jax.jit(env.reset))


def step(env):
    """jitted `env.step(key, state, action, params)` (auto-resets at episode ends)."""
    return _cached("step", env, lambda: jax.jit(env.step))


def step_env(env):
    """jitted `env.step_env(key, state, action, params)` (no auto-reset)."""
    return _cached("step_env", env, lambda: jax.jit(env.step_env))
