"""Simulated LiDAR scans: the static world, the humans, noise, dropouts and the Scan-BIM
overlap, in one jitted kernel per chunk of scans.

Per beam: the range to the static world (``cast_rays`` on the world's LiDAR grid, unknown
cells see-through) and to the nearest human cross-section (:func:`.agents.ray_shapes_distance`)
are combined by their minimum.  Then, with :class:`LidarNoise`:

* Gaussian range noise of standard deviation ``range_sigma + range_sigma_per_m * r``
  (default 1 cm at 0 m to 3 cm at 10 m, the spread of a UST-10LX-class scanner);
* a dropout with probability ``dropout`` per beam;
* no return (``inf``) where nothing lies within ``range_max``, the noisy range falls outside
  ``[range_min, range_max]`` or the beam dropped out.

The world is cast to ``range_max + 0.2`` m so that noise can bring a surface just beyond the
range into it, as on a real scanner.  The kernel also counts, per scan, the valid beams and
those whose endpoint lies within the overlap tolerance of a BIM obstacle
(:func:`.world.overlap_mask`).  Scans are processed in chunks of a fixed size (the last one
padded), so every sequence length reuses one compiled kernel per map.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, fields
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ParameterError
from ..maps.grid import OccupancyGrid, world_to_grid
from ..sensors.lidar import LidarSpec
from ..sensors.raycast import RayCastMap, cast_rays, ray_cast_map
from .agents import ray_shapes_distance

_CAST_MARGIN = 0.2  # metres cast beyond range_max
DEFAULT_CHUNK = 256


@dataclass(frozen=True)
class LidarNoise:
    """Range noise and dropouts (module docstring); all zero = exact ranges."""

    range_sigma: float = 0.01
    range_sigma_per_m: float = 0.002
    dropout: float = 0.005

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v < 0:
                raise ParameterError(f"lidar noise {f.name} must be >= 0, got {v!r}")
        if self.dropout >= 1:
            raise ParameterError(f"lidar noise dropout must be < 1, got {self.dropout!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class OverlapMap(NamedTuple):
    """Device-side BIM overlap mask: (H, W) bool, origin (3,), resolution ()."""

    mask: jax.Array
    origin: jax.Array
    resolution: jax.Array


def overlap_map(bim: OccupancyGrid, mask: np.ndarray) -> OverlapMap:
    return OverlapMap(jnp.asarray(mask), jnp.asarray(bim.origin, jnp.float32),
                      jnp.asarray(bim.resolution, jnp.float32))


@functools.partial(jax.jit, static_argnames=("range_min", "range_max"))
def scan_chunk(key: jax.Array, rcm: RayCastMap, ovm: OverlapMap, poses: jax.Array,
               angles: jax.Array, shapes: jax.Array, noise: jax.Array, *,
               range_min: float, range_max: float):
    """One chunk of scans.

    Args:
        key: PRNG key of this chunk.
        rcm: the world's LiDAR grid; ovm: the BIM overlap mask.
        poses: (C, 3) laser poses in the map frame.
        angles: (B,) beam angles.
        shapes: (C, K, 6) human shape slots (K may be 0).
        noise: (3,) ``range_sigma, range_sigma_per_m, dropout``.
        range_min, range_max: metres (static).

    Returns:
        ``(ranges (C, B) float32 with inf = no return, valid (C,) int32,
        inlier (C,) int32)``.
    """
    cast_max = range_max + _CAST_MARGIN
    # The barrier keeps XLA from fusing the noise and overlap code into the ray marcher's
    # loops (measured: that slows both compilation and the run by half).
    static = jax.lax.optimization_barrier(cast_rays(rcm, poses, angles, cast_max))
    r = jnp.where(static < cast_max, static, jnp.inf)
    if shapes.shape[1]:
        r = jnp.minimum(r, ray_shapes_distance(poses[:, :2], poses[:, 2], angles, shapes))
    k_noise, k_drop = jax.random.split(key)
    sigma = noise[0] + noise[1] * jnp.where(jnp.isfinite(r), r, 0.0)
    noisy = r + sigma * jax.random.normal(k_noise, r.shape, r.dtype)
    drop = jax.random.uniform(k_drop, r.shape) < noise[2]
    valid = jnp.isfinite(noisy) & (noisy >= range_min) & (noisy <= range_max) & ~drop
    out = jnp.where(valid, noisy, jnp.inf).astype(jnp.float32)
    theta = poses[:, 2:3] + angles[None, :]
    rr = jnp.where(valid, out, 0.0)
    ends = jnp.stack([poses[:, 0:1] + rr * jnp.cos(theta), poses[:, 1:2] + rr * jnp.sin(theta)],
                     -1)
    u, v = world_to_grid(ends, ovm.origin, ovm.resolution)
    h, w = ovm.mask.shape
    col = jnp.floor(u).astype(jnp.int32)
    row = jnp.floor(v).astype(jnp.int32)
    inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
    flat = jnp.where(inside, row * w + col, h * w)
    near = ovm.mask.reshape(-1).at[flat].get(mode="fill", fill_value=False)
    inlier = valid & near
    return out, valid.sum(axis=1, dtype=jnp.int32), inlier.sum(axis=1, dtype=jnp.int32)


def simulate_scans(key: jax.Array, lidar_grid: OccupancyGrid, overlap: OverlapMap,
                   laser_poses: np.ndarray, lidar: LidarSpec, shapes: np.ndarray,
                   noise: LidarNoise, chunk: int = DEFAULT_CHUNK, rcm: RayCastMap | None = None,
                   progress=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scans at ``laser_poses`` (S, 3) among the humans ``shapes`` (S, K, 6).

    Returns ``(ranges (S, B) float32, valid (S,), inlier (S,))`` (see :func:`scan_chunk`).
    """
    rcm = rcm if rcm is not None else ray_cast_map(lidar_grid, "pass")
    n = len(laser_poses)
    angles = jnp.asarray(lidar.angles, jnp.float32)
    nz = jnp.asarray([noise.range_sigma, noise.range_sigma_per_m, noise.dropout], jnp.float32)
    out = np.empty((n, lidar.num_beams), np.float32)
    valid = np.empty(n, np.int64)
    inlier = np.empty(n, np.int64)
    # Every call has ``chunk`` scans (the last padded): one compiled kernel serves sequences
    # of any length.
    starts = list(range(0, n, chunk))
    pending = []
    for i, s0 in enumerate(starts):
        s1 = min(s0 + chunk, n)
        idx = np.minimum(np.arange(s0, s0 + chunk), n - 1)   # pad with the last scan
        res = scan_chunk(jax.random.fold_in(key, i), rcm, overlap,
                         jnp.asarray(laser_poses[idx], jnp.float32), angles,
                         jnp.asarray(shapes[idx], jnp.float32), nz,
                         range_min=float(lidar.range_min), range_max=float(lidar.range_max))
        pending.append((s0, s1, res))
        # Keep one chunk in flight while the previous one is copied back.
        if len(pending) > 1:
            _collect(pending.pop(0), out, valid, inlier)
        if progress is not None:
            progress(s1 / n)
    for p in pending:
        _collect(p, out, valid, inlier)
    return out, valid, inlier


def _collect(item, out, valid, inlier) -> None:
    s0, s1, (r, v, i) = item
    m = s1 - s0
    out[s0:s1] = np.asarray(r)[:m]
    valid[s0:s1] = np.asarray(v)[:m]
    inlier[s0:s1] = np.asarray(i)[:m]
