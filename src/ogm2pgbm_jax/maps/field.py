"""Smooth target fields on an occupancy grid, sampled by bilinear interpolation in JAX.

A :class:`Field` is a pytree of the cell values and the grid's origin and resolution, so a
loss built on :func:`sample` is differentiable with respect to the query points *and* the map
origin and resolution (the world -> grid transform is :func:`~ogm2pgbm_jax.maps.grid.world_to_grid`,
the only one in the package).  Outside the grid the field takes its ``outside`` value with a
zero gradient, so points far away give finite losses and gradients.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ParameterError
from .distance import distance_field
from .grid import OccupancyGrid, world_to_grid


class Field(NamedTuple):
    """Values at cell centres of a grid, and where the grid lies (a JAX pytree).

    Attributes:
        values: (H, W) float32, row 0 = lowest y.
        origin: (3,) float32 pose of the lower-left corner of cell (0, 0).
        resolution: () float32 metres per cell.
        outside: () float32 value beyond the grid.
    """

    values: jax.Array
    origin: jax.Array
    resolution: jax.Array
    outside: jax.Array


def distance_target(grid: OccupancyGrid, max_dist: float = 2.0) -> Field:
    """The grid's distance field (metres to the nearest occupied cell, clamped at
    ``max_dist``); beyond the grid: ``max_dist``."""
    if not max_dist > 0:
        raise ParameterError(f"max_dist must be > 0 m, got {max_dist!r}")
    if not grid.occupied.any():
        raise ParameterError("target map has no occupied cell to align to")
    d = distance_field(grid, max_dist=max_dist).astype(np.float32)
    return Field(jnp.asarray(d), jnp.asarray(grid.origin, jnp.float32),
                 jnp.float32(grid.resolution), jnp.float32(max_dist))


def surface_distance_target(grid: OccupancyGrid, max_dist: float = 2.0) -> Field:
    """Signed distance to the obstacle *surface*: positive outside obstacles, negative inside,
    zero on the cell faces between them (cell centres hold +-(EDT to the other kind - half a
    cell), so bilinear interpolation crosses zero at the faces); clamped to +-``max_dist``,
    ``max_dist`` beyond the grid.  ``abs`` of it is the distance of a point to the nearest wall
    surface from either side, which an unsigned distance field (zero everywhere inside a thick
    wall) cannot give."""
    if not max_dist > 0:
        raise ParameterError(f"max_dist must be > 0 m, got {max_dist!r}")
    occ = grid.occupied
    if not occ.any():
        raise ParameterError("target map has no occupied cell")
    r = grid.resolution
    outside = distance_field(grid) - 0.5 * r
    inv = OccupancyGrid(np.where(occ, 0, 100).astype(np.int8), r, grid.origin)
    inside = distance_field(inv) - 0.5 * r if (~occ).any() else np.full(grid.shape, max_dist)
    signed = np.where(occ, -inside, outside).clip(-max_dist, max_dist).astype(np.float32)
    return Field(jnp.asarray(signed), jnp.asarray(grid.origin, jnp.float32), jnp.float32(r),
                 jnp.float32(max_dist))


def occupancy_target(grid: OccupancyGrid, sigma: float = 0.1) -> Field:
    """A Gaussian-blurred occupancy (1 on walls, falling off with ``sigma`` metres); beyond the
    grid: 0.  For losses that reward overlap rather than penalise distance."""
    if not sigma > 0:
        raise ParameterError(f"sigma must be > 0 m, got {sigma!r}")
    occ = grid.occupied.astype(np.float32)
    s = sigma / grid.resolution
    blurred = cv2.GaussianBlur(occ, (0, 0), s, borderType=cv2.BORDER_CONSTANT)
    blurred /= max(float(blurred.max()), 1e-12)
    return Field(jnp.asarray(blurred), jnp.asarray(grid.origin, jnp.float32),
                 jnp.float32(grid.resolution), jnp.float32(0.0))


def sample(field: Field, xy: jax.Array) -> jax.Array:
    """Bilinear interpolation of ``field`` at map-frame points ``xy`` (..., 2) -> (...)."""
    h, w = field.values.shape
    u, v = world_to_grid(xy, field.origin, field.resolution)
    # Cell centres sit at half-integers; clip far-away points (zero gradient there) so the
    # integer cell index cannot overflow.
    x = jnp.clip(u - 0.5, -2.0, w + 1.0)
    y = jnp.clip(v - 0.5, -2.0, h + 1.0)
    x0 = jnp.floor(x)
    y0 = jnp.floor(y)
    fx = x - x0
    fy = y - y0
    i = x0.astype(jnp.int32)
    j = y0.astype(jnp.int32)
    flat = field.values.reshape(-1)

    def at(jj, ii):
        inside = (ii >= 0) & (ii < w) & (jj >= 0) & (jj < h)
        idx = jnp.where(inside, jj * w + ii, h * w)  # out of bounds -> fill
        val = flat.at[idx].get(mode="fill", fill_value=0.0)
        return jnp.where(inside, val, field.outside)

    return ((1 - fy) * ((1 - fx) * at(j, i) + fx * at(j, i + 1))
            + fy * ((1 - fx) * at(j + 1, i) + fx * at(j + 1, i + 1)))
