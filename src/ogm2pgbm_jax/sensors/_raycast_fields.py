"""Helpers of the ray-casting kernel: per-quadrant clearance (host) and a cheap sincos (JAX).

*Quadrant clearance.*  A ray whose direction has signs ``(sx, sy)`` and which is somewhere in
cell ``(r, c)`` can only ever enter cells with ``sx * (col - c) >= 0`` and
``sy * (row - r) >= 0``.  Only obstacles in that quadrant can stop it, so it may jump as far as
the smallest distance from any point of its cell to any obstacle cell *of that quadrant*.  A
ray running along a wall it moves away from, or parallel to a wall on its other side, then
takes long jumps where the isotropic clearance (the wall one cell away) would make it walk
cell by cell.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

# Quadrant index of a direction: q = (dx < 0) + 2 (dy < 0).
QUADRANTS = 4


def _clearance_up_right(stop: np.ndarray, reach: int) -> np.ndarray:
    """For each cell (r, c): the distance (cells) between the cell square and the nearest
    ``stop`` cell square with row >= r and col >= c, exact up to ``reach``, else ``reach + 1``
    (a lower bound of the true value)."""
    h, w = stop.shape
    # Square-to-square distance of (r, c) and (r', c') >= (r, c) is
    # hypot(max(r' - r - 1, 0), max(c' - c - 1, 0)): the centre distance to the obstacle set
    # grown by one cell towards lower rows / columns.
    grown = stop.copy()
    grown[:-1] |= stop[1:]
    grown[:, :-1] |= stop[:, 1:]
    grown[:-1, :-1] |= stop[1:, 1:]
    cols = np.arange(w)
    nearest_col = np.where(grown, cols[None, :], w + reach + 2)
    nearest_col = np.minimum.accumulate(nearest_col[:, ::-1], axis=1)[:, ::-1]
    gap = np.minimum(nearest_col - cols[None, :], reach + 1).astype(np.float32)
    out = gap.copy()
    for dr in range(1, min(reach, h - 1) + 1):
        np.minimum(out[:-dr], np.sqrt(np.float32(dr * dr) + gap[dr:] * gap[dr:]), out=out[:-dr])
    return np.minimum(out, np.float32(reach + 1))


def quadrant_clearance(stop: np.ndarray, reach: int = 16) -> np.ndarray:
    """(4, H, W) float32 clearance per direction quadrant ``q = (dx < 0) + 2 (dy < 0)``.

    ``[q, r, c]`` is the smallest distance (cells) from any point of cell (r, c) to any point
    of a ``stop`` cell that a ray of quadrant q leaving cell (r, c) could reach (rows are
    grid ``v``, columns grid ``u``).  Exact up to ``reach`` cells, ``reach + 1`` beyond (a
    valid lower bound); cells outside the array count as free.
    """
    stop = np.asarray(stop, bool)
    out = np.empty((QUADRANTS, *stop.shape), np.float32)
    for q in range(QUADRANTS):
        flip_cols, flip_rows = q & 1, q >> 1
        s = stop[::-1] if flip_rows else stop
        s = s[:, ::-1] if flip_cols else s
        d = _clearance_up_right(np.ascontiguousarray(s), reach)
        d = d[::-1] if flip_rows else d
        out[q] = d[:, ::-1] if flip_cols else d
    return out


def sincos(x):
    """``(sin(x), cos(x))`` in float32: Cody-Waite reduction by pi/2 and the Cephes sinf/cosf
    polynomials (error below 1e-7 for ``|x| < 1e5``).

    XLA's CPU ``cos`` and ``sin`` cost ~7 ns each per element on this machine, a sixth of the
    whole ray-casting budget when every ray has its own pose; this costs ~2 ns for both.
    """
    x = jnp.asarray(x, jnp.float32)
    q = jnp.round(x * np.float32(2 / np.pi))
    r = x - q * np.float32(1.5703125)
    r = r - q * np.float32(4.837512969970703125e-4)
    r = r - q * np.float32(7.54978995489188216e-8)
    z = r * r
    s = ((np.float32(-1.9515295891e-4) * z + np.float32(8.3321608736e-3)) * z
         - np.float32(1.6666654611e-1)) * z * r + r
    c = ((np.float32(2.443315711809948e-5) * z - np.float32(1.388731625493765e-3)) * z
         + np.float32(4.166664568298827e-2)) * z * z - np.float32(0.5) * z + np.float32(1.0)
    n = q.astype(jnp.int32) & 3
    odd = (n & 1) == 1
    sin = jnp.where(odd, c, s)
    cos = jnp.where(odd, s, c)
    return jnp.where(n >= 2, -sin, sin), jnp.where((n == 1) | (n == 2), -cos, cos)
