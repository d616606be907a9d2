"""The built-in map: a synthetic single-storey office drawn in code.

A 30 m x 18 m building with a corridor, nine rooms of several sizes with doorways, a main
entrance, columns, a one-cell-thick diagonal partition and a round pillar; outside the
building is unknown, as in a map made from a BIM model.  Deterministic (no randomness), so
tests and benchmarks that fall back on it always see the same map.
"""

from __future__ import annotations

import cv2
import numpy as np

from .grid import OCCUPIED, UNKNOWN, OccupancyGrid

_WALL = 0.15  # m, interior and exterior wall thickness


def builtin_map(resolution: float = 0.05) -> OccupancyGrid:
    """The built-in office map at ``resolution`` m/cell (default 0.05 m, 640 x 400 cells)."""
    margin = 1.0
    width_m, height_m = 30.0, 18.0
    w = int(round((width_m + 2 * margin) / resolution))
    h = int(round((height_m + 2 * margin) / resolution))
    walls = np.zeros((h, w), np.uint8)

    def cell(x: float, y: float) -> tuple[int, int]:
        # Drawing happens in grid order (row 0 = lowest y), so y maps to the row directly.
        return int(round((x + margin) / resolution)), int(round((y + margin) / resolution))

    def wall(x0: float, y0: float, x1: float, y1: float, thickness: float = _WALL) -> None:
        t = max(int(round(thickness / resolution)), 1)
        cv2.line(walls, cell(x0, y0), cell(x1, y1), 1, thickness=t, lineType=cv2.LINE_8)

    def opening(x0: float, y0: float, x1: float, y1: float) -> None:
        cv2.rectangle(walls, cell(x0, y0), cell(x1, y1), 0, thickness=-1)

    # Exterior walls.
    wall(0, 0, width_m, 0)
    wall(width_m, 0, width_m, height_m)
    wall(width_m, height_m, 0, height_m)
    wall(0, height_m, 0, 0)
    # Corridor between y = 7.5 and y = 10.
    wall(0, 7.5, width_m, 7.5)
    wall(0, 10.0, width_m, 10.0)
    # North rooms (five, 6 m wide) and south rooms (four, of different widths).
    for x in (6.0, 12.0, 18.0, 24.0):
        wall(x, 10.0, x, height_m)
    for x in (8.0, 16.0, 23.0):
        wall(x, 0.0, x, 7.5)
    # A small office carved out of the north-east room.
    wall(24.0, 14.0, 27.0, 14.0)
    wall(27.0, 14.0, 27.0, height_m)
    # Doorways (0.9 m) from the corridor into every room, and between two south rooms.
    for x in (2.0, 8.5, 14.0, 20.5, 25.0):
        opening(x, 9.8, x + 0.9, 10.2)
    for x in (3.0, 11.5, 19.0, 26.0):
        opening(x, 7.3, x + 0.9, 7.7)
    opening(25.0, 13.8, 25.9, 14.2)
    opening(15.8, 3.0, 16.2, 3.9)
    # Main entrance on the west side of the corridor, a back door on the east.
    opening(-0.2, 8.2, 0.2, 9.4)
    opening(width_m - 0.2, 8.4, width_m + 0.2, 9.2)
    # Structural columns along the corridor.
    for x in (6.0, 12.0, 18.0, 24.0):
        c = cell(x, 8.75)
        r = int(round(0.15 / resolution))
        cv2.rectangle(walls, (c[0] - r, c[1] - r), (c[0] + r, c[1] + r), 1, thickness=-1)
    # A one-cell-thick diagonal partition (a hard case for ray casting) and a round pillar.
    cv2.line(walls, cell(9.0, 1.0), cell(13.0, 5.0), 1, thickness=1, lineType=cv2.LINE_8)
    cv2.circle(walls, cell(3.0, 14.0), int(round(0.3 / resolution)), 1, thickness=-1)

    # Inside = the building's footprint; everything else is unknown.
    inside = np.zeros((h, w), np.uint8)
    cv2.rectangle(inside, cell(0, 0), cell(width_m, height_m), 1, thickness=-1)
    data = np.where(inside > 0, 0, UNKNOWN).astype(np.int8)
    data[walls > 0] = OCCUPIED
    return OccupancyGrid(data=data, resolution=resolution, origin=(-margin, -margin, 0.0))
