"""What the graph-based localizer measures: the prior map as a probability field, the scans
as points, and the residuals of the window's scan and odometry factors."""

from __future__ import annotations

from typing import Any

import cv2
import jax.numpy as jnp
import numpy as np

from .. import se2
from ..errors import ParameterError
from ..maps.field import Field, sample
from .config import GBLParams


def probability_field(pgbm: Any, blur_cells: float = 1.0, unknown: float = 0.1) -> Field:
    """The PGBM's submaps merged into one probability field (mean log-odds where several
    submaps know a cell; ``unknown`` elsewhere), blurred by ``blur_cells`` for smooth
    Gauss-Newton steps.  The submaps must share one lattice (as the builder makes them)."""
    subs = pgbm.submaps
    if not subs:
        raise ParameterError("the pose-graph map has no submaps")
    res = subs[0].resolution
    lo = np.min([s.grid_origin for s in subs], axis=0)
    hi = np.max([s.grid_origin + np.array(s.shape[::-1]) * s.resolution for s in subs], axis=0)
    shape = tuple(np.ceil((hi - lo) / res - 1e-6).astype(int)[::-1])
    total = np.zeros(shape)
    count = np.zeros(shape)
    for s in subs:
        off = (s.grid_origin - lo) / res
        if s.resolution != res or np.abs(off - np.round(off)).max() > 1e-6:
            raise ParameterError("submaps are not on one lattice; render them with "
                                 "pgbm.submaps_to_grid first")
        c0, r0 = np.round(off).astype(int)
        p = s.probability.astype(np.float64)
        known = ~np.isnan(p)
        pk = np.clip(np.where(known, p, 0.5), 1e-6, 1 - 1e-6)
        h, w = s.shape
        total[r0:r0 + h, c0:c0 + w] += np.where(known, np.log(pk / (1 - pk)), 0.0)
        count[r0:r0 + h, c0:c0 + w] += known
    prob = np.full(shape, unknown)
    seen = count > 0
    prob[seen] = 1.0 / (1.0 + np.exp(-total[seen] / count[seen]))
    if blur_cells > 0:
        prob = cv2.GaussianBlur(prob, (0, 0), blur_cells, borderType=cv2.BORDER_REPLICATE)
    return Field(jnp.asarray(prob, jnp.float32), jnp.asarray([lo[0], lo[1], 0.0], jnp.float32),
                 jnp.float32(res), jnp.float32(unknown))


#: In ``surface`` sampling a jump from one surface to the next (a door, the end of a piece of
#: furniture) counts as at most this far (m): the gap is not surface.
SURFACE_GAP = 0.25


def scan_points(ranges: np.ndarray, angles: np.ndarray, range_min: float, range_max: float,
                num_points: int, surface: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(T, B) ranges -> (T, P, 2) sensor-frame points of P chosen beams, and (T, P) validity
    (finite, within the range limits).

    ``surface`` 0 chooses P evenly spaced beams: near surfaces then get most of the points
    (a line of debris 1 m away gets ten times the points of a wall as long 10 m away).
    ``surface`` 1 chooses, per scan, P valid beams evenly spaced along the length of
    surface the scan sees (the distance between consecutive hits, a jump counting as at most
    :data:`SURFACE_GAP`), so every metre of surface weighs the same; in between, evenly
    spaced in that blend of beam count and length.  Unused slots are invalid."""
    b = ranges.shape[1]
    if not 0.0 <= surface <= 1.0:
        raise ParameterError(f"surface must be within [0, 1], got {surface!r}")
    if surface == 0.0:
        sel = np.unique(np.linspace(0, b - 1, min(num_points, b)).round().astype(int))
        if len(sel) < num_points:   # fewer beams than points: pad with invalid slots
            sel = np.r_[sel, np.full(num_points - len(sel), sel[-1])]
        r = ranges[:, sel].astype(np.float64)
        valid = np.isfinite(r) & (r >= range_min) & (r < range_max)
        valid[:, len(np.unique(sel)):] = False
        r = np.where(valid, r, 0.0)
        pts = np.stack([r * np.cos(angles[sel]), r * np.sin(angles[sel])], -1)
        return pts.astype(np.float32), valid
    r = ranges.astype(np.float64)
    ok = np.isfinite(r) & (r >= range_min) & (r < range_max)
    r = np.where(ok, r, 0.0)
    x, y = r * np.cos(angles), r * np.sin(angles)
    t, beams = np.arange(len(r))[:, None], np.arange(b)[None]
    # Each beam's position along the scan: its valid predecessors' count and the surface
    # length up to it (invalid beams repeat the last valid one's position).
    last = np.maximum.accumulate(np.where(ok, beams, -1), axis=1)
    lx, ly = np.take_along_axis(x, last.clip(0), 1), np.take_along_axis(y, last.clip(0), 1)
    step = np.minimum(np.hypot(np.diff(lx, axis=1), np.diff(ly, axis=1)), SURFACE_GAP)
    step = np.where(last[:, :-1] >= 0, step, 0.0)
    length = np.concatenate([np.zeros((len(r), 1)), np.cumsum(step, axis=1)], 1)
    count = np.cumsum(ok, axis=1) - 1.0
    n = ok.sum(1, keepdims=True)
    pos = surface * length / np.maximum(length[:, -1:], 1e-12) + \
        (1.0 - surface) * count / np.maximum(n - 1.0, 1.0)
    pos = np.where(last >= 0, pos, -1.0)          # before the first valid beam: never chosen
    # The first beam at or past each of P evenly spaced positions, per scan (one sorted
    # search over all scans: scan i's positions, within [-1, 1], are shifted by 3 i).
    target = np.linspace(0.0, 1.0 - 1e-9, num_points)[None] + 3.0 * t
    flat = np.searchsorted((pos + 3.0 * t).ravel(), target.ravel()).reshape(target.shape)
    sel = np.minimum(flat - t * b, b - 1)          # past a scan's end: its last beam
    take = lambda a: np.take_along_axis(a, sel, 1)
    valid = take(ok)
    # A beam chosen twice (fewer valid beams than points) counts once.
    valid[:, 1:] &= sel[:, 1:] != sel[:, :-1]
    pts = np.stack([np.where(valid, take(x), 0.0), np.where(valid, take(y), 0.0)], -1)
    return pts.astype(np.float32), valid


def _move(pose, pts):
    """Scan points (..., P, 2) of the poses (..., 3) in the map frame."""
    return se2.transform_points(pose, pts)


def _scan_residual(field: Field, mode: str, poses, pts, valid, p: GBLParams):
    v = sample(field, _move(poses, pts))
    r = (1.0 - v) / p.sigma_p if mode == "probability" else v / p.sigma_d
    return jnp.where(valid, r, 0.0)


def _local_residual(field: Field, local: Field, pose, pts, valid, p: GBLParams):
    """The newest node's scan residual on the prior map *or* the local map of the window's
    older scans, whichever explains a point better."""
    xy = _move(pose[None], pts[None])[0]
    v = jnp.maximum(sample(field, xy), sample(local, xy))
    return jnp.where(valid, (1.0 - v) / p.sigma_p, 0.0)


def _odom_residual(a, b, meas, p: GBLParams, yaw_per_m: bool):
    rel = se2.relative_position(a, b)
    dist = jnp.hypot(meas[:, 0], meas[:, 1])
    s_xy = p.odom_sigma_xy[0] + p.odom_sigma_xy[1] * dist
    s_yaw = p.odom_sigma_yaw[0] + p.odom_sigma_yaw[1] * jnp.abs(meas[:, 2])
    if yaw_per_m:
        s_yaw = s_yaw + p.odom_sigma_yaw_per_m * dist
    r_xy = (rel - meas[:, :2]) / s_xy[:, None]
    r_yaw = jnp.sin(b[:, 2] - a[:, 2] - meas[:, 2]) / s_yaw
    return jnp.concatenate([r_xy, r_yaw[:, None]], -1)
