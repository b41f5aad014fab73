"""Several uniform draws from one compiled threefry evaluation.

On a CPU, XLA compiles each `jax.random` call site into its own threefry loop, ~0.4 s of compile time
apiece; level generation has a few dozen of them, about 2/3 of its compile time. Under
`jax_threefry_partitionable` (JAX's default since 0.5) element i of a draw depends only on the key and
on i, so draws of different keys, shapes and ranges can share one vmapped evaluation of a flat array and
still give the very numbers separate `jax.random.uniform` calls would (tests/test_maps.py checks it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp


def uniforms(keys: Sequence[jax.Array], shapes: Sequence[tuple[int, ...]], minvals: Sequence,
             maxvals: Sequence) -> list[jax.Array]:
    """`[jax.random.uniform(k, s, minval=lo, maxval=hi) for each (k, s, lo, hi)]`, f32, from one
    threefry evaluation (jittable; the ranges may be traced)."""
    sizes = [math.prod(shape) for shape in shapes]
    flat = jax.vmap(lambda k, lo, hi: jax.random.uniform(k, (max(sizes),), minval=lo, maxval=hi))(
        jnp.stack(keys), jnp.asarray(minvals, jnp.float32), jnp.asarray(maxvals, jnp.float32))
    return [flat[i, :size].reshape(shape) for i, (size, shape) in enumerate(zip(sizes, shapes))]
