"""The occupancy grid and the one world <-> grid transform of the package.

Conventions (ROS ``nav_msgs/OccupancyGrid``):

* ``data[row, col]`` is int8: ``-1`` unknown, ``0`` free, ``100`` occupied; ``1..99`` only
  appear in maps loaded in map_server's ``scale`` / ``raw`` modes.
* Row 0 is the *lowest* y (the image is flipped on load), column 0 the lowest x.
* ``origin = (x, y, yaw)`` is the pose, in the world (map) frame, of the lower-left corner of
  cell (0, 0); the grid's x axis points along ``yaw``.
* Continuous **grid coordinates** ``(u, v)`` are measured in cells from that corner along the
  grid's own axes: cell ``(row, col)`` covers ``col <= u < col + 1`` and ``row <= v < row + 1``.

Which cells count as what follows AMCL's reading of a map: 100 is an obstacle, 0 is free,
everything else (``-1`` and the intermediate values of scale maps) is unknown.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .._arrays import array_module as _xp
from ..errors import MapError

FREE = 0
OCCUPIED = 100
UNKNOWN = -1


def world_to_grid(
    xy: Any, origin: Any, resolution: Any, yaw: Any | None = None
) -> tuple[Any, Any] | tuple[Any, Any, Any]:
    """Map-frame points (or poses) -> continuous grid coordinates (cells).

    This is the only place where the map origin (including its yaw) and the resolution turn
    world coordinates into grid coordinates; everything else calls it or :func:`grid_to_world`.
    Works on numpy and on JAX arrays (differentiable in ``origin`` and ``resolution``).

    Args:
        xy: (..., 2) points in the map frame, metres.
        origin: (3,) ``(x, y, yaw)`` of the lower-left corner of cell (0, 0).
        resolution: metres per cell.
        yaw: optional (...) headings in the map frame, radians.

    Returns:
        ``(u, v)`` each (...), in cells; with ``yaw`` also the heading in the grid frame.
    """
    xp = _xp(xy, origin, resolution, yaw)
    xy = xp.asarray(xy)
    origin = xp.asarray(origin)
    c, s = xp.cos(origin[2]), xp.sin(origin[2])
    dx = xy[..., 0] - origin[0]
    dy = xy[..., 1] - origin[1]
    u = (c * dx + s * dy) / resolution
    v = (-s * dx + c * dy) / resolution
    if yaw is None:
        return u, v
    return u, v, xp.asarray(yaw) - origin[2]


def grid_to_world(uv: Any, origin: Any, resolution: Any) -> Any:
    """Continuous grid coordinates (..., 2) in cells -> map-frame points (..., 2) in metres.

    The exact inverse of :func:`world_to_grid`.
    """
    xp = _xp(uv, origin, resolution)
    uv = xp.asarray(uv)
    origin = xp.asarray(origin)
    c, s = xp.cos(origin[2]), xp.sin(origin[2])
    gx = uv[..., 0] * resolution
    gy = uv[..., 1] * resolution
    return xp.stack([origin[0] + c * gx - s * gy, origin[1] + s * gx + c * gy], axis=-1)


@dataclasses.dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A 2D occupancy grid map in ROS conventions (see the module docstring).

    Attributes:
        data: (H, W) int8, row 0 = lowest y.
        resolution: metres per cell (> 0).
        origin: ``(x, y, yaw)`` of the lower-left corner of cell (0, 0), metres / radians.
    """

    data: np.ndarray
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        data = np.asarray(self.data)
        if data.ndim != 2 or data.shape[0] == 0 or data.shape[1] == 0:
            raise MapError(f"occupancy grid data must be a non-empty 2D array, got shape {data.shape}")
        if data.dtype != np.int8:
            if not np.issubdtype(data.dtype, np.integer):
                raise MapError(f"occupancy grid data must be integer, got dtype {data.dtype}")
            if data.min() < -1 or data.max() > 100:
                raise MapError("occupancy grid values must lie in -1..100")
            data = data.astype(np.int8)
        res = self.resolution
        if isinstance(res, bool) or not isinstance(res, (int, float, np.floating, np.integer)):
            raise MapError(f"resolution must be a number, got {res!r}")
        if not math.isfinite(float(res)) or float(res) <= 0:
            raise MapError(f"resolution must be a finite number > 0 m/cell, got {res!r}")
        origin = tuple(float(o) for o in self.origin)
        if len(origin) != 3 or not all(math.isfinite(o) for o in origin):
            raise MapError(f"origin must be three finite numbers (x, y, yaw), got {self.origin!r}")
        data = np.ascontiguousarray(data)
        data.setflags(write=False)
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "resolution", float(res))
        object.__setattr__(self, "origin", origin)

    # --- shape ---------------------------------------------------------------------------
    @property
    def height(self) -> int:
        return int(self.data.shape[0])

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the map in metres."""
        return (self.width * self.resolution, self.height * self.resolution)

    # --- cell classes (AMCL's reading) ---------------------------------------------------
    @property
    def occupied(self) -> np.ndarray:
        return self.data == OCCUPIED

    @property
    def free(self) -> np.ndarray:
        return self.data == FREE

    @property
    def unknown(self) -> np.ndarray:
        return (self.data != FREE) & (self.data != OCCUPIED)

    # --- transforms ----------------------------------------------------------------------
    def world_to_grid(self, xy: Any) -> tuple[Any, Any]:
        """(..., 2) map-frame points -> continuous grid coordinates (u, v) in cells."""
        return world_to_grid(xy, np.asarray(self.origin), self.resolution)

    def world_to_cell(self, xy: Any) -> tuple[np.ndarray, np.ndarray]:
        """(..., 2) map-frame points -> integer (row, col); may lie outside the grid."""
        u, v = self.world_to_grid(np.asarray(xy, dtype=np.float64))
        return np.floor(v).astype(np.int64), np.floor(u).astype(np.int64)

    def cell_centers(self, rows: Any, cols: Any) -> np.ndarray:
        """Map-frame (..., 2) centres of the cells (row, col)."""
        uv = np.stack([np.asarray(cols, np.float64) + 0.5, np.asarray(rows, np.float64) + 0.5], -1)
        return grid_to_world(uv, np.asarray(self.origin), self.resolution)

    def contains(self, xy: Any) -> np.ndarray:
        rows, cols = self.world_to_cell(xy)
        return (rows >= 0) & (rows < self.height) & (cols >= 0) & (cols < self.width)

    def replace(self, **changes: Any) -> OccupancyGrid:
        return dataclasses.replace(self, **changes)

    def __repr__(self) -> str:
        return (
            f"OccupancyGrid({self.width}x{self.height} cells, {self.resolution:g} m/cell, "
            f"origin={self.origin})"
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, OccupancyGrid):
            return NotImplemented
        return (
            self.resolution == other.resolution
            and self.origin == other.origin
            and np.array_equal(self.data, other.data)
        )

    __hash__ = None  # type: ignore[assignment]
