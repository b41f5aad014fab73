"""Cheap per-element random numbers from one threefry draw.

Threefry (JAX's default PRNG) is costly on a CPU when every environment draws dozens of small arrays
every step (the auto-reset path runs in every step under `vmap`). Here one 32-bit seed is drawn with
`jax.random.bits` and expanded by an integer hash of (seed, counter): "lowbias32" by C. Wellons, a
well-mixed 32-bit finaliser. Good enough for spawning levels and crowd targets; not for cryptography.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_GOLDEN = 0x9E3779B9


def seed(key: jax.Array) -> jax.Array:
    """A uint32 seed from a JAX key."""
    return jax.random.bits(key, (), jnp.uint32)


def _lowbias32(x: jax.Array) -> jax.Array:
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)


def bits(s: jax.Array, counter: jax.Array) -> jax.Array:
    """uint32 hash of `(s, counter)` (counter: any int array; the result has its shape)."""
    return _lowbias32(s ^ (jnp.asarray(counter).astype(jnp.uint32) * jnp.uint32(_GOLDEN)))


def uniform(s: jax.Array, counter: jax.Array, low=0.0, high=1.0) -> jax.Array:
    """f32 uniform in [low, high) for every element of `counter`."""
    unit = (bits(s, counter) >> 8).astype(jnp.float32) * jnp.float32(2.0**-24)
    return low + unit * (high - low)


def randint(s: jax.Array, counter: jax.Array, n) -> jax.Array:
    """int32 uniform in [0, n) for every element of `counter` (n < 2^24; negligible bias)."""
    return jnp.minimum(jnp.floor(uniform(s, counter) * n).astype(jnp.int32), jnp.asarray(n, jnp.int32) - 1)
