"""Cheap float32 ``sin`` / ``cos`` for the per-particle kernels.

XLA's CPU ``cos`` and ``sin`` cost about 7 ns per element pair (they reduce arbitrary
arguments exactly); particle headings are small angles, for which a Cody-Waite reduction to
``[-pi/4, pi/4]`` and short Taylor polynomials are accurate to about one float32 ulp
(|error| < 2e-7 for |x| < 8, the angles used here; 4e-6 at |x| = 100) at a seventh of the
cost.  Pure ``jnp`` elementwise code:
vectorises on any backend.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

_C1 = np.float32(np.pi / 2)
_C2 = np.float32(np.pi / 2 - float(_C1))


def sincos(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(sin x, cos x)`` for float32 ``x`` of moderate size (see the module docstring)."""
    x = jnp.asarray(x, jnp.float32)
    q = jnp.round(x * np.float32(2 / np.pi))
    r = (x - q * _C1) - q * _C2
    r2 = r * r
    s = r * (1 + r2 * (np.float32(-1 / 6) + r2 * (np.float32(1 / 120) + r2 * (
        np.float32(-1 / 5040) + r2 * np.float32(1 / 362880)))))
    c = 1 + r2 * (np.float32(-0.5) + r2 * (np.float32(1 / 24) + r2 * (
        np.float32(-1 / 720) + r2 * np.float32(1 / 40320))))
    quadrant = q.astype(jnp.int32) & 3
    sin = jnp.where(quadrant == 0, s, jnp.where(quadrant == 1, c, jnp.where(quadrant == 2, -s, -c)))
    cos = jnp.where(quadrant == 0, c, jnp.where(quadrant == 1, -s, jnp.where(quadrant == 2, -c, s)))
    return sin, cos
