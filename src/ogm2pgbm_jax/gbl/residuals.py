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


def scan_points(ranges: np.ndarray, angles: np.ndarray, range_min: float, range_max: float,
                num_points: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, B) ranges -> (T, P, 2) sensor-frame points of P evenly chosen beams, and (T, P)
    validity (finite, within the range limits)."""
    b = ranges.shape[1]
    sel = np.unique(np.linspace(0, b - 1, min(num_points, b)).round().astype(int))
    if len(sel) < num_points:   # fewer beams than points: pad with invalid slots
        sel = np.r_[sel, np.full(num_points - len(sel), sel[-1])]
    r = ranges[:, sel].astype(np.float64)
    valid = np.isfinite(r) & (r >= range_min) & (r < range_max)
    valid[:, len(np.unique(sel)):] = False
    r = np.where(valid, r, 0.0)
    pts = np.stack([r * np.cos(angles[sel]), r * np.sin(angles[sel])], -1)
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
