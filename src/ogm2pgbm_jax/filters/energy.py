"""GMCL's Similar Energy Region (SER): where in the map a scan like this one could be taken.

The *energy* of a scan is the mean over its used beams of ``1 - r / range_max`` (a beam
without a return within ``range_max`` contributes 0): near walls it is high, in big open
rooms low.  The energy map holds the energy of the scan the map predicts at every cell of
a coarse grid (``energy_map_resolution``, 0.2 m) - one batched ray cast of all cells x
headings x used beams - and the SER of a scan is the set of cells (and headings) whose
energy differs from the scan's by less than ``energy_threshold``.  Global localization and
recovery draw their particles from the SER instead of from all free space.

Improvements over the original GMCL (REFERENCE section 4): only cells whose centre is free
in the map enter (not occupied or unknown ones); and the energy is computed for
``energy_headings`` headings per cell (36 by default), because with a LiDAR of less than
360 degrees it depends on where the scanner looks (a 360-degree LiDAR needs one).  The SER
is then a set of (cell, heading) pairs; a sample is drawn uniformly from it and jittered
uniformly within its cell and heading sector.

Sampling needs no per-step pass over the map: the entries are sorted by energy once, so the
SER of any scan is one contiguous range, found with two binary searches.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import se2
from ..errors import MapError, ParameterError
from ..maps.grid import OccupancyGrid, grid_to_world
from ..sensors.raycast import cast_rays, ray_cast_map
from . import _random

DEFAULT_HEADINGS = 36


class EnergyMap(NamedTuple):
    """Energies of the map's coarse cells x headings, sorted (a pytree).

    Attributes:
        energy: (E,) float32, ascending.
        poses: (E, 3) float32 base poses ``(x, y, yaw)`` of the entries (cell centre, sector
            centre).
        cell_size: () metres (the coarse cell).
        sector: () radians (the heading sector, 2 pi / headings).
    """

    energy: jax.Array
    poses: jax.Array
    cell_size: jax.Array
    sector: jax.Array


def scan_energy(ranges: jax.Array, valid: jax.Array, range_max: Any) -> jax.Array:
    """Energy of a scan: mean over beams of ``1 - min(r, range_max) / range_max``.

    ``valid`` (B,) marks the beams that count; a beam without a return (``inf``) should be
    counted with ``r = range_max`` (energy 0), as the energy map counts it.
    """
    r = jnp.minimum(jnp.where(valid, ranges, range_max), range_max)
    e = jnp.where(valid, 1.0 - r / range_max, 0.0)
    return jnp.sum(e) / jnp.maximum(jnp.sum(valid), 1)


def energy_valid(ranges: jax.Array, range_min: Any) -> tuple[jax.Array, jax.Array]:
    """Beams that enter a scan's energy and their ranges: NaN and readings at or below
    ``range_min`` are left out; ``+inf`` (no return) counts as ``range_max``."""
    r = jnp.asarray(ranges, jnp.float32)
    ok = ~jnp.isnan(r) & (r > range_min)
    return r, ok


def default_headings(fov: float) -> int:
    """1 for a LiDAR that sees all around, else :data:`DEFAULT_HEADINGS`."""
    return 1 if fov >= 2 * math.pi - 1e-6 else DEFAULT_HEADINGS


@jax.jit
def _energies(rcm, laser_poses, angles, range_max):
    """Energy of the scan the map predicts at each laser pose (one batched ray cast)."""
    r = cast_rays(rcm, laser_poses, angles, range_max)
    valid = jnp.ones(angles.shape, bool)
    return jax.vmap(lambda rr: scan_energy(rr, valid, range_max))(r)


def build_energy_map(
    grid: OccupancyGrid, angles: Any, range_max: float, T_base_laser: Any = (0.0, 0.0, 0.0),
    resolution: float = 0.2, num_headings: int = DEFAULT_HEADINGS, unknown: str = "pass",
    chunk_rays: int = 1 << 22,
) -> EnergyMap:
    """Ray-cast the energy map (host call; the casting runs batched in JAX).

    Args:
        grid: the map.
        angles: (B,) angles of the used beams in the laser frame.
        range_max: metres (the filter's effective range limit).
        T_base_laser: (3,) laser pose on the base.
        resolution: coarse cell size in metres.
        num_headings: headings per cell (>= 1), evenly spaced from -pi.
        unknown: whether unknown cells stop rays (``"pass"``: like the LiDAR simulation).
        chunk_rays: rays per ray-casting call (memory only).
    """
    if not resolution > 0:
        raise ParameterError(f"energy_map_resolution must be > 0 m, got {resolution!r}")
    if num_headings < 1:
        raise ParameterError(f"energy map headings must be >= 1, got {num_headings!r}")
    angles = np.asarray(angles, np.float32)
    w_m, h_m = grid.size_m
    nx, ny = max(int(math.ceil(w_m / resolution)), 1), max(int(math.ceil(h_m / resolution)), 1)
    # Coarse cell centres in grid coordinates (cells), then the map cell under each centre.
    gx = (np.arange(nx) + 0.5) * resolution / grid.resolution
    gy = (np.arange(ny) + 0.5) * resolution / grid.resolution
    uu, vv = np.meshgrid(gx, gy)
    rows, cols = np.floor(vv).astype(int), np.floor(uu).astype(int)
    inside = (rows < grid.height) & (cols < grid.width)
    free = np.zeros_like(inside)
    free[inside] = grid.free[rows[inside], cols[inside]]
    if not free.any():
        raise MapError("the map has no free cell for the energy map (global localization "
                       "needs free space)")
    xy = grid_to_world(np.stack([uu[free], vv[free]], -1), np.asarray(grid.origin),
                       grid.resolution)
    sector = 2 * math.pi / num_headings
    yaws = -math.pi + sector * (np.arange(num_headings) + 0.5)
    base = np.concatenate([np.repeat(xy, num_headings, 0),
                           np.tile(yaws, len(xy))[:, None]], -1).astype(np.float32)
    laser = np.asarray(se2.compose(base, np.asarray(T_base_laser, np.float32)), np.float32)
    rcm = ray_cast_map(grid, unknown)
    # Chunks of a power-of-two number of poses (padded): few compiled shapes across maps.
    pow2 = lambda n: 1 << int(math.ceil(math.log2(max(n, 1))))  # noqa: E731
    per_call = min(pow2(chunk_rays // max(len(angles), 1)), pow2(len(laser)))
    energies = []
    ang = jnp.asarray(angles)
    for i in range(0, len(laser), per_call):
        part = laser[i:i + per_call]
        if len(part) < per_call:
            part = np.concatenate([part, np.repeat(part[-1:], per_call - len(part), 0)])
        e = _energies(rcm, jnp.asarray(part), ang, jnp.float32(range_max))
        energies.append(np.asarray(e)[: min(per_call, len(laser) - i)])
    energy = np.concatenate(energies).astype(np.float32)
    order = np.argsort(energy, kind="stable")
    return EnergyMap(
        energy=jnp.asarray(energy[order]),
        poses=jnp.asarray(base[order]),
        cell_size=jnp.asarray(resolution, jnp.float32),
        sector=jnp.asarray(sector, jnp.float32),
    )


def ser_range(emap: EnergyMap, energy: Any, threshold: Any) -> tuple[jax.Array, jax.Array]:
    """``(lo, hi)``: the SER is ``emap`` entries ``lo .. hi - 1`` (|E - energy| < threshold)."""
    lo = jnp.searchsorted(emap.energy, energy - threshold, side="right")
    hi = jnp.searchsorted(emap.energy, energy + threshold, side="left")
    return lo.astype(jnp.int32), jnp.maximum(hi, lo).astype(jnp.int32)


def sample_ser(key: jax.Array, emap: EnergyMap, energy: Any, threshold: Any, num: int
               ) -> tuple[jax.Array, jax.Array]:
    """``num`` poses drawn uniformly from the SER of ``energy``, and whether it is non-empty."""
    lo, hi = ser_range(emap, energy, threshold)
    u = _random.uniform(key, (num, 4))
    count = hi - lo
    idx = jnp.minimum(lo + jnp.floor(u[:, 0] * count).astype(jnp.int32), emap.energy.shape[0] - 1)
    pose = emap.poses[idx]
    jitter = jnp.stack([(u[:, 1] - 0.5) * emap.cell_size, (u[:, 2] - 0.5) * emap.cell_size,
                        (u[:, 3] - 0.5) * emap.sector], -1)
    out = pose + jitter
    return out.at[:, 2].set(se2.wrap_angle(out[:, 2])), count > 0
