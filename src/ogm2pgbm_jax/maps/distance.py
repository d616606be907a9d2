"""Distance fields of an occupancy grid (host side, OpenCV's exact Euclidean transform)."""

from __future__ import annotations

import cv2
import numpy as np

from ..errors import ParameterError
from .grid import OccupancyGrid


def _edt_cells(obstacle: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance (cells, centre to centre) to the nearest ``True`` cell.

    OpenCV's ``DIST_L2`` with ``DIST_MASK_PRECISE`` is the exact (Felzenszwalb-Huttenlocher)
    transform.  Without any obstacle every distance is ``inf``.
    """
    if not obstacle.any():
        return np.full(obstacle.shape, np.inf, dtype=np.float32)
    src = np.where(obstacle, 0, 1).astype(np.uint8)
    return cv2.distanceTransform(src, cv2.DIST_L2, cv2.DIST_MASK_PRECISE).astype(np.float32)


def distance_field(grid: OccupancyGrid, max_dist: float = np.inf) -> np.ndarray:
    """Metres from each cell centre to the centre of the nearest occupied cell.

    Exact Euclidean distance, clamped at ``max_dist`` (also the value everywhere when the map
    has no occupied cell).  This is the field AMCL's likelihood model reads.

    Args:
        grid: the map; occupied = value 100.
        max_dist: clamp in metres (> 0).

    Returns:
        (H, W) float32, metres.
    """
    if not (max_dist > 0):
        raise ParameterError(f"max_dist must be > 0 metres, got {max_dist!r}")
    d = _edt_cells(grid.occupied) * np.float32(grid.resolution)
    return np.minimum(d, np.float32(max_dist)).astype(np.float32)


def clearance_field(obstacle: np.ndarray) -> np.ndarray:
    """Free radius of each cell, in cells: the smallest distance from *any point* of the cell
    to *any point* of an obstacle cell (0 for obstacle cells and their 8 neighbours).

    Two cells ``(dr, dc)`` apart are ``hypot(max(|dr|-1, 0), max(|dc|-1, 0))`` cells apart as
    squares; that minimum over obstacle cells equals the centre-to-centre EDT of the obstacles
    dilated by one cell (3 x 3), which is what is computed.  A ray may therefore advance by this
    radius from any point of the cell without touching an obstacle.
    """
    dilated = cv2.dilate(obstacle.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    return _edt_cells(dilated)
