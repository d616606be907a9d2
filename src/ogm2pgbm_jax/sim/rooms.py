"""Rooms and doors of a building map: the places the robot visits and the humans leave.

A *door* is a narrow passage of the free space.  Rooms are found as in a watershed room
segmentation (Bormann et al., "Room segmentation: survey, implementation, and analysis",
ICRA 2016, the distance-transform variant):

1. ``clearance``: distance from each free cell centre to the nearest cell that is not free
   (walls, unknown space and the map border alike), in metres.
2. Room *cores* are the 8-connected components of the cells with clearance above half the
   widest door (``max_door_width / 2``): a doorway's clearance is at most half its width, so
   the cores of two rooms never touch through a door.  Cores smaller than ``min_core_area``
   are noise (a wide spot in a corridor) and seed nothing.
3. Every free cell joins the core it reaches by descending the clearance (watershed on
   ``-clearance``).
4. Two regions whose common border is longer than ``max_door_width`` are one room seen as
   two cores (a corridor split by columns, an L-shaped office): they are merged.

Doors are the pieces of border between two rooms; *exterior doors* are the pieces of free
space that touch the unknown outside of a BIM map (or, when the envelope is closed, as in a
map cut with its doors shut, the free cells nearest to the outside); the widest exterior door
is the *main door*.  Each room's *goal* is its most open cell within a short walk of its
doors (``goal_depth``), so that a tour of every room stays short.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import ParameterError
from ..maps.grid import OccupancyGrid

OUTSIDE = -1  # room id of the outside of the building in a Door


@dataclass(frozen=True)
class Door:
    """A passage between two rooms, or between a room and the outside (``b == OUTSIDE``).

    Attributes:
        a, b: room ids (``a < b`` for interior doors).
        cell: (row, col) of the door's centre (its cell of largest clearance).
        xy: map-frame centre, metres.
        width: metres, twice the clearance at the centre (interior doors) or the length of
            the free cells touching the outside (exterior doors).
    """

    a: int
    b: int
    cell: tuple[int, int]
    xy: tuple[float, float]
    width: float

    @property
    def exterior(self) -> bool:
        return self.b == OUTSIDE


@dataclass(frozen=True)
class Rooms:
    """The room segmentation of a map.

    Attributes:
        labels: (H, W) int32, room id of each free cell, -1 elsewhere (and for free pockets
            that reach no room core).
        clearance: (H, W) float32 metres from each cell centre to the nearest non-free cell
            centre (0 outside the free space).
        areas: (R,) m^2 per room.
        goals: (R, 2) int (row, col) of each room's cell of largest clearance.
        goal_xy: (R, 2) map-frame goal points.
        doors: interior doors, then exterior doors.
        main_door: index into ``doors`` of the widest exterior door, or None.
    """

    labels: np.ndarray
    clearance: np.ndarray
    areas: np.ndarray
    goals: np.ndarray
    goal_xy: np.ndarray
    doors: tuple[Door, ...]
    main_door: int | None

    @property
    def num_rooms(self) -> int:
        return int(len(self.areas))

    def room_doors(self, room: int) -> list[int]:
        """Indices of the doors of ``room``."""
        return [i for i, d in enumerate(self.doors) if room in (d.a, d.b)]

    def room_of(self, grid: OccupancyGrid, xy: np.ndarray) -> np.ndarray:
        """Room id (-1 outside every room) of map-frame points (..., 2)."""
        rows, cols = grid.world_to_cell(xy)
        inside = (rows >= 0) & (rows < grid.height) & (cols >= 0) & (cols < grid.width)
        out = np.full(rows.shape, -1, np.int64)
        out[inside] = self.labels[rows[inside], cols[inside]]
        return out


def free_clearance(free: np.ndarray, resolution: float) -> np.ndarray:
    """Metres from each free cell centre to the nearest non-free cell centre; the map border
    counts as non-free (0 outside the free space)."""
    padded = np.pad(free, 1, constant_values=False).astype(np.uint8)
    d = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    return (d * np.float32(resolution)).astype(np.float32)


class _UnionFind:
    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, i: int) -> int:
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return i

    def union(self, i: int, j: int) -> None:
        a, b = self.find(i), self.find(j)
        if a != b:
            self.parent[max(a, b)] = min(a, b)


def _border_pairs(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cells on a border between two labels (>= 0): (rows, cols, other label) of the cell on
    the lower-label side of each 4-neighbour pair with different labels."""
    rows, cols, others = [], [], []
    for axis in (0, 1):
        a = labels[:-1, :] if axis == 0 else labels[:, :-1]
        b = labels[1:, :] if axis == 0 else labels[:, 1:]
        r, c = np.nonzero((a >= 0) & (b >= 0) & (a != b))
        la, lb = a[r, c], b[r, c]
        # Report the cell of the lower label and the higher label as "other".
        low_is_a = la < lb
        rr = np.where(low_is_a, r, r + (axis == 0))
        cc = np.where(low_is_a, c, c + (axis == 1))
        rows.append(rr)
        cols.append(cc)
        others.append(np.maximum(la, lb))
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(others)


def _envelope_door(grid: OccupancyGrid, labels: np.ndarray, clearance: np.ndarray,
                   unknown: np.ndarray) -> Door | None:
    """Where the free space comes closest to the unknown outside (through the envelope).

    A BIM map cut with its doors closed has no free cell touching the outside; its exterior
    doors are then the places where the envelope is thinnest.  The largest group of free
    cells within one cell of the smallest distance to the outside is taken as the door.
    """
    inside = labels >= 0
    d = cv2.distanceTransform((~unknown).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    if not inside.any():
        return None
    dmin = float(d[inside].min())
    near = inside & (d <= dmin + 1.0)
    m, dl, st, _ = cv2.connectedComponentsWithStats(near.astype(np.uint8), connectivity=8)
    if m <= 1:
        return None
    j = 1 + int(np.argmax(st[1:, cv2.CC_STAT_AREA]))
    rr, cc = np.nonzero(dl == j)
    best = int(np.argmax(clearance[rr, cc]))
    cell = (int(rr[best]), int(cc[best]))
    extent = max(st[j, cv2.CC_STAT_WIDTH], st[j, cv2.CC_STAT_HEIGHT]) * grid.resolution
    return Door(int(labels[cell]), OUTSIDE, cell,
                tuple(float(v) for v in grid.cell_centers(*cell)), float(extent))


def _room_goals(grid: OccupancyGrid, labels: np.ndarray, clearance: np.ndarray,
                doors: list[Door], num_rooms: int, depth: float | None) -> np.ndarray:
    """(R, 2) goal cell per room: largest clearance within ``depth`` of a door (raster
    order breaks ties)."""
    from skimage.graph import MCP_Geometric

    res = grid.resolution
    goals = np.zeros((num_rooms, 2), np.int64)
    seed_r = 3   # cells: the door centre and its neighbourhood seed the walk
    for k in range(num_rooms):
        room = labels == k
        allowed = room
        if depth is not None:
            seeds = []
            for d in doors:
                if k not in (d.a, d.b):
                    continue
                r, c = d.cell
                r0, c0 = max(r - seed_r, 0), max(c - seed_r, 0)
                rr, cc = np.nonzero(room[r0:r + seed_r + 1, c0:c + seed_r + 1])
                seeds.extend(zip((rr + r0).tolist(), (cc + c0).tolist()))
            if seeds:
                cost = np.where(room, 1.0, np.inf)
                cum, _ = MCP_Geometric(cost, fully_connected=True).find_costs(seeds)
                near = room & (cum * res <= depth)
                if near.any():
                    allowed = near
        flat = np.where(allowed, clearance, -1.0).reshape(-1)
        goals[k] = divmod(int(np.argmax(flat)), grid.width)
    return goals


def find_rooms(
    grid: OccupancyGrid,
    max_door_width: float = 1.6,
    min_core_area: float = 0.5,
    min_room_area: float = 2.0,
    min_exterior_door: float = 0.5,
    goal_depth: float | None = 1.5,
) -> Rooms:
    """Segment the free space of ``grid`` into rooms and find the doors (module docstring).

    Args:
        max_door_width: metres; passages up to this wide separate rooms.
        min_core_area: m^2; smaller room cores seed no room.
        min_room_area: m^2; smaller rooms are dropped (their cells get label -1).
        min_exterior_door: metres; shorter contacts of the free space with the unknown
            outside are rasterisation noise, not doors.
        goal_depth: metres; each room's goal is its cell of largest clearance among those
            at most this far (walking inside the room) from one of its doors; None: the
            room's cell of largest clearance.

    Raises:
        ParameterError: the map has no free space wide enough to hold a room.
    """
    if not max_door_width > 0:
        raise ParameterError(f"max_door_width must be > 0 m, got {max_door_width!r}")
    res = grid.resolution
    free = grid.free
    if not free.any():
        raise ParameterError("the map has no free cell")
    clearance = free_clearance(free, res)
    core = clearance > 0.5 * max_door_width
    n, lab, stats, _ = cv2.connectedComponentsWithStats(core.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] * res * res >= min_core_area
    if not keep.any():
        raise ParameterError(
            f"no free space is wider than a door ({max_door_width:g} m; the widest is "
            f"{2 * float(clearance.max()):.2f} m)"
        )
    from skimage.segmentation import watershed

    markers = np.where(keep[lab], lab, 0).astype(np.int32)
    ws = watershed(-clearance, markers, mask=free, connectivity=1).astype(np.int32)
    labels = np.where(ws > 0, ws, -1)

    # Merge regions that share a border longer than a door.
    uf = _UnionFind(n)
    r, c, other = _border_pairs(labels)
    if len(r):
        low = labels[r, c]
        pair = low.astype(np.int64) * n + other
        for key in np.unique(pair):
            sel = pair == key
            cells = np.unique(r[sel] * grid.width + c[sel])
            if len(cells) * res > max_door_width:
                uf.union(int(key // n), int(key % n))
    root = np.array([uf.find(i) for i in range(n)])
    labels = np.where(labels >= 0, root[np.maximum(labels, 0)], -1)

    # Renumber: rooms by decreasing area, dropping small ones.
    ids, counts = np.unique(labels[labels >= 0], return_counts=True)
    areas = counts * res * res
    order = [i for i in np.argsort(-areas, kind="stable") if areas[i] >= min_room_area]
    if not order:
        raise ParameterError(f"no room of at least {min_room_area:g} m^2")
    lut = np.full(n, -1, np.int32)
    lut[ids[order]] = np.arange(len(order), dtype=np.int32)
    labels = np.where(labels >= 0, lut[np.maximum(labels, 0)], -1).astype(np.int32)
    areas = areas[order]

    doors: list[Door] = []
    r, c, other = _border_pairs(labels)
    if len(r):
        low = labels[r, c]
        pair = low.astype(np.int64) * len(order) + other
        for key in np.unique(pair):
            sel = pair == key
            mask = np.zeros(grid.shape, np.uint8)
            mask[r[sel], c[sel]] = 1
            m, dl = cv2.connectedComponents(mask, connectivity=8)
            for j in range(1, m):
                rr, cc = np.nonzero(dl == j)
                best = int(np.argmax(clearance[rr, cc]))
                cell = (int(rr[best]), int(cc[best]))
                doors.append(Door(int(key // len(order)), int(key % len(order)), cell,
                                  tuple(float(v) for v in grid.cell_centers(*cell)),
                                  2.0 * float(clearance[cell])))
    # Exterior doors: free cells 4-adjacent to unknown cells.
    unknown = grid.unknown
    touch = np.zeros(grid.shape, bool)
    touch[:-1] |= unknown[1:]
    touch[1:] |= unknown[:-1]
    touch[:, :-1] |= unknown[:, 1:]
    touch[:, 1:] |= unknown[:, :-1]
    touch &= labels >= 0
    m, dl, st, _ = cv2.connectedComponentsWithStats(touch.astype(np.uint8), connectivity=8)
    exterior = []
    for j in range(1, m):
        extent = max(st[j, cv2.CC_STAT_WIDTH], st[j, cv2.CC_STAT_HEIGHT]) * res
        if extent < min_exterior_door:
            continue
        rr, cc = np.nonzero(dl == j)
        best = int(np.argmax(clearance[rr, cc]))
        cell = (int(rr[best]), int(cc[best]))
        exterior.append(Door(int(labels[cell]), OUTSIDE, cell,
                             tuple(float(v) for v in grid.cell_centers(*cell)), float(extent)))
    if not exterior and unknown.any():
        door = _envelope_door(grid, labels, clearance, unknown)
        if door is not None:
            exterior.append(door)
    main = None
    if exterior:
        main = len(doors) + int(np.argmax([d.width for d in exterior]))
    doors.extend(exterior)
    goals = _room_goals(grid, labels, clearance, doors, len(order), goal_depth)
    goal_xy = grid.cell_centers(goals[:, 0], goals[:, 1])
    return Rooms(labels=labels, clearance=clearance, areas=areas, goals=goals, goal_xy=goal_xy,
                 doors=tuple(doors), main_door=main)
