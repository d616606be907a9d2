"""Submaps rendered into one ROS occupancy grid (log-odds averaged over the submaps)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .. import se2
from ..errors import ParameterError
from ..maps.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from .model import Submap

__all__ = ["submaps_to_grid"]


def submaps_to_grid(submaps: Sequence[Submap], resolution: float | None = None,
                    threshold_occupied: float = 0.65, threshold_free: float = 0.196,
                    local_poses: np.ndarray | None = None) -> OccupancyGrid:
    """Render submaps into one ROS occupancy grid in the map frame.

    The output is axis-aligned (origin yaw 0) and covers the union of the submaps' bounding
    boxes; ``resolution`` defaults to the finest submap resolution.  Each output cell takes,
    from every submap whose grid knows the point at the cell centre (nearest cell), that
    cell's probability, and **averages their log-odds** (every submap weighs the same, so a
    wall seen by a few submaps and free in none stays a wall; Cartographer's own
    ``pbstream_to_ros_map`` alpha-blends the submap images instead, which this does not
    reproduce bit for bit).  The result is ``100`` where ``p > threshold_occupied``, ``0``
    where ``p < threshold_free``, ``-1`` otherwise and where no submap knows the cell.

    Args:
        submaps: the submaps; their grids are taken to be axis-aligned in the map frame.
        local_poses: optional (S, 3) local poses of the submaps (Cartographer files): submap
            ``k``'s grid is then in its local frame and mapped by
            ``submaps[k].pose * local_poses[k]^-1`` (the global pose of a read file's submap).
    """
    submaps = tuple(submaps)
    if not submaps:
        raise ParameterError("submaps_to_grid: no submaps")
    if not 0.0 <= threshold_free <= threshold_occupied <= 1.0:
        raise ParameterError(f"thresholds must satisfy 0 <= free ({threshold_free}) <= "
                             f"occupied ({threshold_occupied}) <= 1")
    res = min(s.resolution for s in submaps) if resolution is None else float(resolution)
    if not (math.isfinite(res) and res > 0):
        raise ParameterError(f"resolution must be > 0, got {resolution!r}")
    if local_poses is None:
        transforms = np.zeros((len(submaps), 3))
    else:
        local = np.asarray(local_poses, np.float64).reshape(-1, 3)
        if len(local) != len(submaps):
            raise ParameterError(f"{len(local)} local poses for {len(submaps)} submaps")
        poses = np.array([s.pose for s in submaps])
        transforms = se2.compose(poses, se2.inverse(local))
        transforms[(poses == local).all(axis=1)] = 0.0   # same frame: exactly the identity

    corners = []
    for s, tf in zip(submaps, transforms):
        h, w = s.shape
        box = s.grid_origin + np.array([[0, 0], [w, 0], [0, h], [w, h]]) * s.resolution
        corners.append(se2.transform_points(tf, box))
    corners = np.concatenate(corners)
    x0, y0 = corners.min(axis=0)
    x1, y1 = corners.max(axis=0)
    width = max(1, math.ceil((x1 - x0) / res - 1e-6))
    height = max(1, math.ceil((y1 - y0) / res - 1e-6))
    if width * height > 1 << 28:
        raise ParameterError(f"rendered map would have {width} x {height} cells")

    total = np.zeros((height, width))
    count = np.zeros((height, width), np.int32)
    for s, tf, box in zip(submaps, transforms, corners.reshape(-1, 4, 2)):
        c0 = max(0, int(math.floor((box[:, 0].min() - x0) / res)))
        c1 = min(width, int(math.ceil((box[:, 0].max() - x0) / res)))
        r0 = max(0, int(math.floor((box[:, 1].min() - y0) / res)))
        r1 = min(height, int(math.ceil((box[:, 1].max() - y0) / res)))
        if c0 >= c1 or r0 >= r1:
            continue
        xs = x0 + (np.arange(c0, c1) + 0.5) * res
        ys = y0 + (np.arange(r0, r1) + 0.5) * res
        pts = np.stack(np.meshgrid(xs, ys), axis=-1)          # (rows, cols, 2) map frame
        if tf.any():
            pts = se2.transform_points(se2.inverse(tf), pts.reshape(-1, 2)).reshape(pts.shape)
        col = np.floor((pts[..., 0] - s.grid_origin[0]) / s.resolution).astype(np.int64)
        row = np.floor((pts[..., 1] - s.grid_origin[1]) / s.resolution).astype(np.int64)
        h, w = s.shape
        inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        p = np.full(row.shape, np.nan, np.float64)
        p[inside] = s.probability[row[inside], col[inside]]
        known = ~np.isnan(p)
        pk = np.clip(p[known], 1e-6, 1 - 1e-6)
        total[r0:r1, c0:c1][known] += np.log(pk / (1.0 - pk))
        count[r0:r1, c0:c1][known] += 1

    data = np.full((height, width), UNKNOWN, np.int8)
    seen = count > 0
    prob = np.full((height, width), np.nan)
    prob[seen] = 1.0 / (1.0 + np.exp(-total[seen] / count[seen]))
    with np.errstate(invalid="ignore"):
        data[seen & (prob > threshold_occupied)] = OCCUPIED
        data[seen & (prob < threshold_free)] = FREE
    return OccupancyGrid(data, res, (float(x0), float(y0), 0.0))
