"""Plain numpy references for the simulator: human cross-sections, ray hits on them, and the
exact clearance of a disc against an occupancy grid.

Written independently of ``ogm2pgbm_jax.sim`` (float64, loops over shapes, closest-approach
geometry instead of the quadratic formula).
"""

from __future__ import annotations

import numpy as np


def leg_discs(xy, yaw, phase, leg_spread, swing, leg_radius):
    """Two leg discs per human from the documented gait: centres (..., A, 2, 2) and radius.

    Leg ``side`` (+1 left, -1 right) sits ``leg_spread`` to that side of the walking line and
    ``side * swing * sin(phase)`` ahead of the body centre.
    """
    xy = np.asarray(xy, np.float64)
    fwd = np.stack([np.cos(yaw), np.sin(yaw)], -1)
    left = np.stack([-np.sin(yaw), np.cos(yaw)], -1)
    legs = []
    for side in (1.0, -1.0):
        legs.append(xy + (side * swing * np.sin(phase))[..., None] * fwd
                    + side * leg_spread * left)
    return np.stack(legs, -2), leg_radius


def ray_ellipse(origin, theta, centre, heading, a, b):
    """Distance from ``origin`` along direction ``theta`` to the ellipse (semi-axis ``a``
    along ``heading``, ``b`` across); inf if missed or the origin is inside.

    Closest approach in the frame where the ellipse is the unit circle.
    """
    c, s = np.cos(heading), np.sin(heading)
    rel = np.asarray(origin, np.float64) - np.asarray(centre, np.float64)
    # Into the ellipse frame, then scaled so the ellipse is the unit circle.
    m = np.array([(c * rel[0] + s * rel[1]) / a, (-s * rel[0] + c * rel[1]) / b])
    d = np.array([np.cos(theta), np.sin(theta)])
    e = np.array([(c * d[0] + s * d[1]) / a, (-s * d[0] + c * d[1]) / b])
    if m @ m <= 1.0:
        return np.inf
    t0 = -(m @ e) / (e @ e)
    closest = m + t0 * e
    miss2 = closest @ closest
    if miss2 > 1.0 or t0 <= 0:
        return np.inf
    half = np.sqrt((1.0 - miss2) / (e @ e))
    t = t0 - half
    return t if t > 0 else np.inf


def ray_humans_ref(origins, yaws, angles, humans, spec) -> np.ndarray:
    """(S, B) nearest distance to any human of ``humans`` = (xy (S, A, 2), yaw (S, A),
    phase (S, A)) along each beam; inf where none is hit."""
    xy, yaw, phase = humans
    num_s, num_b = len(origins), len(angles)
    out = np.full((num_s, num_b), np.inf)
    for i in range(num_s):
        for a in range(xy.shape[1]):
            if spec.shape == "legs":
                legs, r = leg_discs(xy[i, a], yaw[i, a], phase[i, a], spec.leg_spread,
                                    spec.swing, spec.leg_radius)
                shapes = [(legs[k], yaw[i, a], r, r) for k in range(2)]
            else:
                shapes = [(xy[i, a], yaw[i, a], spec.half_depth, spec.half_width)]
            for centre, heading, ax, bx in shapes:
                # Cheap cull: beams that cannot reach the shape's bounding circle.
                for j in range(num_b):
                    t = ray_ellipse(origins[i], yaws[i] + angles[j], centre, heading, ax, bx)
                    if t < out[i, j]:
                        out[i, j] = t
    return out


def disc_clearance(grid_data, resolution, origin, points, radius) -> np.ndarray:
    """(N,) exact distance (metres) from each point to the nearest cell that is not free
    (value != 0), looking at cells within ``radius`` + 2 cells; ``inf`` if none is that near.

    The distance to a cell is to its square, not its centre.  Origin yaw must be 0.
    """
    data = np.asarray(grid_data)
    assert origin[2] == 0.0
    h, w = data.shape
    blocked = data != 0
    u = (np.asarray(points)[:, 0] - origin[0]) / resolution
    v = (np.asarray(points)[:, 1] - origin[1]) / resolution
    k = int(np.ceil(radius / resolution)) + 2
    offs = np.arange(-k, k + 1)
    out = np.full(len(u), np.inf)
    for chunk in range(0, len(u), 2000):
        uu, vv = u[chunk:chunk + 2000], v[chunk:chunk + 2000]
        cols = np.floor(uu).astype(int)[:, None, None] + offs[None, None, :]
        rows = np.floor(vv).astype(int)[:, None, None] + offs[None, :, None]
        rows_b, cols_b = np.broadcast_arrays(rows, cols)
        inside = (rows_b >= 0) & (rows_b < h) & (cols_b >= 0) & (cols_b < w)
        # Outside the map counts as not free.
        blk = np.ones(rows_b.shape, bool)
        blk[inside] = blocked[rows_b[inside], cols_b[inside]]
        dx = np.maximum(np.maximum(cols_b - uu[:, None, None], 0.0),
                        uu[:, None, None] - (cols_b + 1))
        dy = np.maximum(np.maximum(rows_b - vv[:, None, None], 0.0),
                        vv[:, None, None] - (rows_b + 1))
        dist = np.hypot(dx, dy) * resolution
        dist = np.where(blk, dist, np.inf)
        out[chunk:chunk + 2000] = dist.reshape(len(uu), -1).min(axis=1)
    return out
