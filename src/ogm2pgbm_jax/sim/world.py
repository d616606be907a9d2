"""Worlds with Scan-BIM deviations, generated from a BIM map and a seed.

A :class:`World` holds two grids on the BIM map's lattice: ``lidar`` (what stops LiDAR rays)
and ``solid`` (what stops the robot and the humans: ``lidar`` plus glass and the parts of
furniture above the scan plane, e.g. table tops).  Three kinds (:data:`WORLDS`):

* ``empty``: the BIM map itself.
* ``reality``: an office as it is: cabinets, shelves and desks (a drawer pedestal, two legs,
  a modesty panel) along the walls, tables with four legs and chairs with four legs in the
  rooms, boxes, bins and plants; walls shifted by a few centimetres, partitions added and
  removed; full-height glass panels that the LiDAR does not see.
* ``disaster``: a sparser, partly toppled furnishing plus large deviations: interior walls
  partly collapsed or missing, rubble piles, fallen furniture, scattered debris, corridors
  partly blocked.

What the LiDAR sees is drawn at the scan plane (about 0.3 m above the floor): a table is its
legs, a chair its legs, a cabinet its body.  Every generated object keeps out of a
*keep-clear band*: the shortest paths (for the robot's footprint, on the BIM map) from the
start room to every room goal and to the main door, widened by the robot's radius and a
margin.  So the robot can always reach every room it could reach in the BIM map, and the
humans every exit, however much clutter there is.

Scan-BIM overlap (:func:`overlap_mask`): a valid beam's endpoint is *in the BIM* when its cell
centre lies within 10 cm of the centre of an occupied BIM cell.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import cv2
import numpy as np

from ..configfiles import from_mapping
from ..errors import ParameterError
from ..maps.distance import distance_field
from ..maps.grid import FREE, OCCUPIED, OccupancyGrid, world_to_grid
from .planning import Planner, inflated_cost, lethal_clearance, nearest_passable
from .rooms import Rooms, find_rooms

WORLDS = ("empty", "reality", "disaster")

_WORLD_STREAM = 0x57  # SeedSequence entropy tag of the world generator


@dataclass(frozen=True)
class WorldConfig:
    """Densities and sizes of the generated deviations (metres, m^2, counts).

    The defaults give Scan-BIM overlaps of about 0.6 (``reality``) and 0.3 (``disaster``)
    on office maps; see the package README for measured values.

    Attributes:
        wall_furniture: fraction of the wall length of each room lined with cabinets,
            shelves and desks (reality; disaster uses ``disaster_upright`` of it).
        table_area: m^2 of room per table with chairs (rooms above 12 m^2).
        clutter_area: m^2 of room per box / bin / plant.
        wall_shifts: number of wall pieces shifted per 100 m^2 of floor.
        shift_cm: (min, max) shift in centimetres (at least one cell).
        partitions_added, partitions_removed: per 100 m^2 of floor.
        glass_pieces: wall pieces turned to glass per 100 m^2 of floor.
        keep_margin: metres added to the robot radius around the keep-clear paths.
        disaster_upright: fraction of the reality furniture still standing in disaster
            (the fallen pieces come on top, see ``fallen_area``).
        collapse_fraction: fraction of the interior wall length where disaster tries to
            collapse a piece (1.2-3 m each).
        rubble_area: m^2 of floor per rubble pile (radius 0.4-1.1 m).
        fallen_area: m^2 of floor per fallen piece of furniture.
        debris_density: debris fragments (5-35 cm) per m^2 of floor.
        blocker_area: m^2 of corridor (a room with three doors or more) per rubble pile
            placed right beside the keep-clear band.
        disaster_keep_margin: keep-clear margin in disaster (narrower: blocked corridors).
    """

    wall_furniture: float = 0.15
    table_area: float = 14.0
    clutter_area: float = 14.0
    wall_shifts: float = 3.0
    shift_cm: tuple[float, float] = (3.0, 8.0)
    partitions_added: float = 1.0
    partitions_removed: float = 0.7
    glass_pieces: float = 1.0
    keep_margin: float = 0.15
    disaster_upright: float = 1.0
    collapse_fraction: float = 0.35
    rubble_area: float = 6.0
    fallen_area: float = 6.0
    debris_density: float = 1.2
    blocker_area: float = 8.0
    disaster_keep_margin: float = 0.06

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            for x in vals:
                if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) \
                        or x < 0:
                    raise ParameterError(f"world config {f.name} must be >= 0, got {v!r}")
        if self.table_area <= 0 or self.clutter_area <= 0 or self.rubble_area <= 0 \
                or self.fallen_area <= 0 or self.blocker_area <= 0:
            raise ParameterError("world config *_area fields must be > 0 m^2")
        if len(self.shift_cm) != 2 or self.shift_cm[0] > self.shift_cm[1]:
            raise ParameterError(f"world config shift_cm must be (min, max), got {self.shift_cm!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "world") -> WorldConfig:
        return from_mapping(cls, d, where, "world field")


@dataclass(frozen=True, eq=False)
class World:
    """A generated world (module docstring).

    Attributes:
        name: ``empty``, ``reality`` or ``disaster``.
        seed: the seed it was generated from.
        bim: the BIM map it was generated from.
        lidar: grid of what stops LiDAR rays (100 = obstacle; unknown as in the BIM map).
        solid: grid of what stops the robot and the humans (free cells are the only ones they
            may stand on).
        rooms: the room segmentation of the BIM map.
        start_room: the room the robot starts in (its goal is the start position).
        reachable: room ids the robot can reach from the start in the BIM map.
        counts: number of generated objects per kind.
    """

    name: str
    seed: int
    bim: OccupancyGrid
    lidar: OccupancyGrid
    solid: OccupancyGrid
    rooms: Rooms
    start_room: int
    reachable: tuple[int, ...]
    counts: dict = field(default_factory=dict)

    @property
    def start_xy(self) -> np.ndarray:
        return self.rooms.goal_xy[self.start_room]


# --------------------------------------------------------------------------------------
# Geometry helpers
# --------------------------------------------------------------------------------------
def rect(cx: float, cy: float, yaw: float, length: float, depth: float) -> np.ndarray:
    """(4, 2) corners of a rectangle centred at (cx, cy), ``length`` along ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    hl, hd = 0.5 * length, 0.5 * depth
    local = np.array([[-hl, -hd], [hl, -hd], [hl, hd], [-hl, hd]])
    return np.stack([cx + c * local[:, 0] - s * local[:, 1],
                     cy + s * local[:, 0] + c * local[:, 1]], axis=1)


def disc(cx: float, cy: float, r: float, n: int = 16) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)


def local_to_world(cx: float, cy: float, yaw: float, pts: np.ndarray) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    pts = np.asarray(pts, np.float64)
    return np.stack([cx + c * pts[:, 0] - s * pts[:, 1], cy + s * pts[:, 0] + c * pts[:, 1]], 1)


class Canvas:
    """Rasterises map-frame polygons onto a grid's lattice (cells whose centre is inside,
    and always the cell of each polygon's centroid, so thin legs never vanish)."""

    _SHIFT = 4  # sub-pixel bits for cv2.fillPoly

    def __init__(self, grid: OccupancyGrid) -> None:
        self.grid = grid
        self.origin = np.asarray(grid.origin)
        self.res = grid.resolution

    def cells(self, polys: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of the cells covered by any of ``polys`` (clipped to the grid)."""
        uvs = [np.stack(world_to_grid(p, self.origin, self.res), -1) for p in polys]
        allv = np.concatenate(uvs)
        c0 = int(math.floor(allv[:, 0].min())) - 1
        r0 = int(math.floor(allv[:, 1].min())) - 1
        c1 = int(math.ceil(allv[:, 0].max())) + 1
        r1 = int(math.ceil(allv[:, 1].max())) + 1
        h, w = self.grid.shape
        c0, r0, c1, r1 = max(c0, 0), max(r0, 0), min(c1, w), min(r1, h)
        if c1 <= c0 or r1 <= r0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        crop = np.zeros((r1 - r0, c1 - c0), np.uint8)
        scale = 1 << self._SHIFT
        pix = [np.round((uv - 0.5 - [c0, r0]) * scale).astype(np.int32) for uv in uvs]
        cv2.fillPoly(crop, pix, 1, lineType=cv2.LINE_8, shift=self._SHIFT)
        for uv in uvs:
            cu, cv_ = uv.mean(axis=0)
            ci, ri = int(math.floor(cu)) - c0, int(math.floor(cv_)) - r0
            if 0 <= ri < crop.shape[0] and 0 <= ci < crop.shape[1]:
                crop[ri, ci] = 1
        rr, cc = np.nonzero(crop)
        return rr + r0, cc + c0


# --------------------------------------------------------------------------------------
# Objects at the scan plane
# --------------------------------------------------------------------------------------
@dataclass
class Item:
    """A generated object: ``footprint`` stops the robot, ``parts`` stop the LiDAR."""

    kind: str
    footprint: list[np.ndarray]
    parts: list[np.ndarray]


def _cabinet(cx, cy, yaw, length, depth) -> Item:
    body = rect(cx, cy, yaw, length, depth)
    return Item("cabinet", [body], [body])


def _desk(cx, cy, yaw, length, depth, rng) -> Item:
    """Desk against a wall (local +y points into the room): a drawer pedestal at one end,
    two legs at the other, a thin modesty panel along the back."""
    side = rng.choice([-1.0, 1.0])
    ped_w = min(0.42, 0.35 * length)
    ped_x = side * (0.5 * length - 0.5 * ped_w)
    leg = 0.05
    legs_x = -side * (0.5 * length - 0.5 * leg - 0.02)
    parts_local = [
        rect(ped_x, -0.03, 0.0, ped_w, depth - 0.08),
        rect(legs_x, 0.5 * depth - 0.05, 0.0, leg, leg),
        rect(legs_x, -0.5 * depth + 0.05, 0.0, leg, leg),
        rect(0.0, -0.5 * depth + 0.04, 0.0, length - 2 * ped_w * 0 - 0.1, 0.025),
    ]
    parts = [local_to_world(cx, cy, yaw, p) for p in parts_local]
    return Item("desk", [rect(cx, cy, yaw, length, depth)], parts)


def _table(cx, cy, yaw, length, depth) -> Item:
    leg = 0.06
    parts = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            p = rect(sx * (0.5 * length - 0.08), sy * (0.5 * depth - 0.08), 0.0, leg, leg)
            parts.append(local_to_world(cx, cy, yaw, p))
    return Item("table", [rect(cx, cy, yaw, length, depth)], parts)


def _chair(cx, cy, yaw) -> Item:
    size, leg = 0.44, 0.035
    parts = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            p = rect(sx * (0.5 * size - 0.03), sy * (0.5 * size - 0.03), 0.0, leg, leg)
            parts.append(local_to_world(cx, cy, yaw, p))
    return Item("chair", [rect(cx, cy, yaw, size, size)], parts)


def _blob(cx, cy, radius, rng, n=14, rough=0.35) -> np.ndarray:
    a = np.sort(rng.uniform(0, 2 * np.pi, n))
    r = radius * (1.0 + rough * rng.uniform(-1, 1, n))
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)


# --------------------------------------------------------------------------------------
# The generator
# --------------------------------------------------------------------------------------
class _Builder:
    """Mutable state while a world is generated: base grid, glass, items, keep-clear band."""

    def __init__(self, bim: OccupancyGrid, rooms: Rooms, keep: np.ndarray,
                 rng: np.random.Generator) -> None:
        self.bim = bim
        self.rooms = rooms
        self.res = bim.resolution
        self.base = bim.data.copy()          # walls after shifts / removals / partitions
        self.glass = np.zeros(bim.shape, bool)
        self.lidar_items = np.zeros(bim.shape, bool)
        self.solid_items = np.zeros(bim.shape, bool)
        self.keep = keep
        self.rng = rng
        self.canvas = Canvas(bim)
        self.counts: dict[str, int] = {}
        self.inside = rooms.labels >= 0
        grad_r, grad_c = np.gradient(rooms.clearance.astype(np.float64))
        self.normal_angle = np.arctan2(grad_r, grad_c)   # into the free space, grid frame
        self.dominant = _dominant_angle(bim, rooms)
        self._cells: dict[tuple, np.ndarray] = {}   # cell lists of the BIM rooms (cached)

    def count(self, kind: str, n: int = 1) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + n

    # --- occupancy --------------------------------------------------------------------
    def free_at(self, rr, cc) -> np.ndarray:
        """Whether cells are free floor now (no wall, glass or object)."""
        return (self.base[rr, cc] == FREE) & ~self.glass[rr, cc] & ~self.solid_items[rr, cc]

    def place(self, item: Item, room: int | None = None, spacing_cells: int = 0,
              allow_keep: bool = False) -> bool:
        """Draw ``item`` if its footprint lies on free floor (of ``room``), off the
        keep-clear band, ``spacing_cells`` away from other objects (it may touch walls);
        returns whether it was placed."""
        rr, cc = self.canvas.cells(item.footprint)
        if len(rr) == 0:
            return False
        if not allow_keep and self.keep[rr, cc].any():
            return False
        if not self.inside[rr, cc].all() or not self.free_at(rr, cc).all():
            return False
        if room is not None and not (self.rooms.labels[rr, cc] == room).all():
            return False
        if spacing_cells and not self._only_walls(rr, cc, spacing_cells):
            return False
        pr, pc = self.canvas.cells(item.parts)
        self.solid_items[rr, cc] = True
        self.solid_items[pr, pc] |= self.inside[pr, pc]
        self.lidar_items[pr, pc] |= self.inside[pr, pc]
        self.count(item.kind)
        return True

    def _only_walls(self, rr, cc, spacing) -> bool:
        """True when no other object is within ``spacing`` cells of the cells (walls may
        be: furniture stands against them)."""
        r0, r1 = max(rr.min() - spacing, 0), rr.max() + spacing + 1
        c0, c1 = max(cc.min() - spacing, 0), cc.max() + spacing + 1
        items = (self.solid_items[r0:r1, c0:c1]).astype(np.uint8)
        k = 2 * spacing + 1
        grown = cv2.dilate(items, np.ones((k, k), np.uint8)) > 0
        return not grown[rr - r0, cc - c0].any()

    # --- sampling ---------------------------------------------------------------------
    def wall_spots(self, room: int) -> np.ndarray:
        """(n, 2) cells of ``room`` touching a wall (clearance of about one cell)."""
        key = ("wall", room)
        if key not in self._cells:
            c = self.rooms.clearance
            sel = (self.rooms.labels == room) & (c <= 1.5 * self.res) & (c > 0)
            self._cells[key] = np.argwhere(sel)
        return self._cells[key]

    def wall_frame(self, cell) -> tuple[np.ndarray, float]:
        """Wall-surface point (map frame) near ``cell`` and the inward normal's yaw,
        snapped to the building's axes when within 15 degrees."""
        r, c = int(cell[0]), int(cell[1])
        ang = float(self.normal_angle[r, c]) + self.bim.origin[2]
        snapped = self.dominant + round((ang - self.dominant) / (np.pi / 2)) * (np.pi / 2)
        if abs(math.remainder(ang - snapped, 2 * np.pi)) < math.radians(15):
            ang = snapped
        centre = self.bim.cell_centers(r, c)
        back = float(self.rooms.clearance[r, c]) - 0.5 * self.res
        n = np.array([math.cos(ang), math.sin(ang)])
        return centre - n * back, ang

    def room_cells(self, room: int, min_clear: float) -> np.ndarray:
        """(n, 2) cells of ``room`` at least ``min_clear`` metres from the BIM's walls."""
        key = ("room", room, min_clear)
        if key not in self._cells:
            sel = (self.rooms.labels == room) & (self.rooms.clearance >= min_clear)
            self._cells[key] = np.argwhere(sel)
        return self._cells[key]

    # --- wall pieces ------------------------------------------------------------------
    def wall_piece(self, length: float, kind: str, tries: int = 40):
        """A straight piece of BIM wall: (mask of its cells, centre, direction, half
        thickness m, the rooms on its two sides) or None.  ``kind``: ``interior`` (rooms on
        both sides), ``exterior`` (unknown on one side) or ``any``."""
        skel = self._skeleton()
        if len(skel) == 0:
            return None
        res = self.res
        for _ in range(tries):
            p = skel[self.rng.integers(len(skel))]
            d2 = ((skel - p) ** 2).sum(1)
            near = skel[d2 <= (0.5 * length / res) ** 2]
            if len(near) < 0.7 * length / res:
                continue
            cov = np.cov((near - p).T.astype(np.float64))
            evals, evecs = np.linalg.eigh(cov)
            if evals[1] <= 0 or evals[0] / evals[1] > 0.01:
                continue
            u = evecs[:, 1]                         # (drow, dcol) along the wall
            n = np.array([u[1], -u[0]])             # (drow, dcol) across
            half = float(self._wall_edt[p[0], p[1]])  # cells from centre line to the surface
            probe = half + 2.0
            sides = []
            for sgn in (1, -1):
                q = np.round(p + sgn * n * probe).astype(int)
                if not (0 <= q[0] < self.bim.height and 0 <= q[1] < self.bim.width):
                    sides.append(-2)
                    continue
                sides.append(int(self.rooms.labels[q[0], q[1]]) if self.bim.free[q[0], q[1]]
                             else (-2 if self.bim.unknown[q[0], q[1]] else -3))
            interior = sides[0] >= 0 and sides[1] >= 0
            exterior = (sides[0] >= 0) != (sides[1] >= 0) and -2 in sides
            if (kind == "interior" and not interior) or (kind == "exterior" and not exterior):
                continue
            if kind == "any" and not (interior or exterior):
                continue
            mask = self._window(p, u, n, 0.5 * length / res, half + 1.5)
            mask &= self.base == OCCUPIED
            if mask.sum() < 0.5 * length / res:
                continue
            return mask, p, u, n, half * res, tuple(sides)
        return None

    def _window(self, p, u, n, half_len, half_width) -> np.ndarray:
        h, w = self.bim.shape
        ext = int(math.ceil(half_len + half_width)) + 2
        r0, r1 = max(int(p[0]) - ext, 0), min(int(p[0]) + ext + 1, h)
        c0, c1 = max(int(p[1]) - ext, 0), min(int(p[1]) + ext + 1, w)
        rr, cc = np.mgrid[r0:r1, c0:c1]
        dr, dc = rr - p[0], cc - p[1]
        t = dr * u[0] + dc * u[1]
        s = dr * n[0] + dc * n[1]
        mask = np.zeros(self.bim.shape, bool)
        mask[r0:r1, c0:c1] = (np.abs(t) <= half_len) & (np.abs(s) <= half_width)
        return mask

    def _skeleton(self) -> np.ndarray:
        if not hasattr(self, "_skel"):
            from skimage.morphology import skeletonize

            occ = self.bim.occupied
            self._wall_edt = cv2.distanceTransform((occ).astype(np.uint8), cv2.DIST_L2,
                                                   cv2.DIST_MASK_PRECISE)
            self._skel = np.argwhere(skeletonize(occ))
        return self._skel

    def shift_piece(self, mask, n, cells: int) -> None:
        """Move the wall piece ``mask`` by ``cells`` along ``n`` (drow, dcol): every cell of
        a window around it takes the value of the cell ``cells`` behind it.  The unknown
        outside stays where it is, and no wall moves into the keep-clear band."""
        win = cv2.dilate(mask.astype(np.uint8), np.ones((2 * cells + 3,) * 2, np.uint8)) > 0
        rr, cc = np.nonzero(win)
        dr, dc = np.round(np.asarray(n) * cells).astype(int)
        sr = np.clip(rr - dr, 0, self.bim.height - 1)
        sc = np.clip(cc - dc, 0, self.bim.width - 1)
        new = self.base[sr, sc]
        old = self.base[rr, cc]
        ok = (old != -1) & (new != -1) & ((new != OCCUPIED) | ~self.keep[rr, cc])
        self.base[rr[ok], cc[ok]] = new[ok]

    def remove_piece(self, mask) -> int:
        cells = mask & (self.base == OCCUPIED)
        self.base[cells] = FREE
        return int(cells.sum())


def _dominant_angle(bim: OccupancyGrid, rooms: Rooms) -> float:
    """The building's main axis (map frame, radians mod 90 deg) from the wall normals."""
    c = rooms.clearance.astype(np.float64)
    gr, gc = np.gradient(c)
    sel = (c > 0) & (c <= 2.0 * bim.resolution)
    if not sel.any():
        return float(bim.origin[2])
    ang = np.arctan2(gr[sel], gc[sel])
    # Average on the 4-fold circle.
    z = np.exp(4j * ang).mean()
    return float(np.angle(z) / 4 + bim.origin[2])


def keep_clear_band(bim: OccupancyGrid, rooms: Rooms, start_room: int, radius: float,
                    margin: float) -> tuple[np.ndarray, list[int]]:
    """Keep-clear mask around the robot's shortest BIM paths from the start room goal to
    every reachable room goal and the main door; also returns the reachable rooms."""
    res = bim.resolution
    cost = inflated_cost(rooms.clearance, res, radius)
    planner = Planner(cost)
    start = tuple(rooms.goals[start_room])
    targets = [tuple(g) for g in rooms.goals]
    door_target = None
    if rooms.main_door is not None:
        door_target = rooms.doors[rooms.main_door].cell
    cum, trace = planner.from_source(start, targets + ([door_target] if door_target else []))
    band = np.zeros(bim.shape, np.uint8)
    reachable = []
    ends = list(enumerate(targets))
    if door_target is not None:
        ends.append((-1, door_target))
    for k, t in ends:
        if k >= 0 and not np.isfinite(cum[t]):
            continue
        if k >= 0:
            reachable.append(k)
        if k < 0:
            # The robot does not go out; keep the way to the main door clear for a human's
            # footprint, to the nearest place where one fits.
            agent_cost = inflated_cost(rooms.clearance, res, 0.25)
            t = nearest_passable(agent_cost, t, int(math.ceil(1.0 / res)))
            if t is None:
                continue
            c2, tr2 = Planner(agent_cost).from_source(start, [t])
            if not np.isfinite(c2[t]):
                continue
            path = tr2(t)
        else:
            path = trace(t)
        band[path[:, 0], path[:, 1]] = 1
    r = int(math.ceil((radius + margin) / res))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    band = cv2.dilate(band, kernel) > 0
    # Doorways stay open too (a 0.6 m disc on each door centre).
    dr = int(math.ceil(0.6 / res))
    doors = np.zeros(bim.shape, np.uint8)
    for d in rooms.doors:
        cv2.circle(doors, (d.cell[1], d.cell[0]), dr, 1, thickness=-1)
    return band | (doors > 0), sorted(reachable)


def choose_start_room(rooms: Rooms, robot_radius: float, resolution: float) -> int:
    """The room with the main door if the robot fits there, else the largest room it fits."""
    need = lethal_clearance(robot_radius, resolution)
    fits = [k for k in range(rooms.num_rooms)
            if rooms.clearance[tuple(rooms.goals[k])] >= need]
    if not fits:
        raise ParameterError(
            f"no room is reachable by the robot (radius {robot_radius:g} m): the widest free "
            f"space has a clearance of {float(rooms.clearance.max()):.2f} m, the robot needs "
            f"{need:.2f} m"
        )
    if rooms.main_door is not None and rooms.doors[rooms.main_door].a in fits:
        return rooms.doors[rooms.main_door].a
    return fits[0]


def make_world(
    bim: OccupancyGrid,
    name: str = "empty",
    seed: int = 0,
    config: WorldConfig | None = None,
    robot_radius: float = 0.35,
    rooms: Rooms | None = None,
    where: str = "map",
) -> World:
    """Generate the world ``name`` from the BIM map ``bim`` and ``seed``.

    Args:
        bim: the BIM map (free = 0 inside the building, 100 = structure, -1 outside).
        name: one of :data:`WORLDS`.
        seed: the same seed gives the same world.
        config: densities of the deviations (default :class:`WorldConfig`).
        robot_radius: metres; the keep-clear band leaves room for this robot.
        rooms: a room segmentation of ``bim`` to reuse (default: computed).
        where: the map's name for messages.

    Raises:
        ParameterError: unknown world name, or no room the robot can reach.
    """
    if name not in WORLDS:
        raise ParameterError(f"unknown world {name!r}; expected one of {', '.join(WORLDS)}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError(f"seed must be an integer >= 0, got {seed!r}")
    config = config or WorldConfig()
    try:
        rooms = rooms or find_rooms(bim)
    except ParameterError as exc:
        raise ParameterError(f"{where}: no room is reachable by the robot ({exc})") from None
    try:
        start_room = choose_start_room(rooms, robot_radius, bim.resolution)
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None
    margin = config.disaster_keep_margin if name == "disaster" else config.keep_margin
    keep, reachable = keep_clear_band(bim, rooms, start_room, robot_radius, margin)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _WORLD_STREAM,
                                                        WORLDS.index(name)]))
    b = _Builder(bim, rooms, keep, rng)
    if name == "reality":
        _as_built(b, config)
        _furnish(b, config, upright=1.0)
    elif name == "disaster":
        _as_built(b, config, shifts=False)
        _collapse(b, config)
        _furnish(b, config, upright=config.disaster_upright, fallen=True)
        _rubble(b, config)
    lidar = b.base.copy()
    lidar[b.glass] = FREE
    lidar[b.lidar_items] = OCCUPIED
    solid = b.base.copy()
    solid[b.glass | b.solid_items] = OCCUPIED
    return World(
        name=name, seed=int(seed), bim=bim,
        lidar=OccupancyGrid(lidar, bim.resolution, bim.origin),
        solid=OccupancyGrid(solid, bim.resolution, bim.origin),
        rooms=rooms, start_room=start_room, reachable=tuple(reachable),
        counts=dict(sorted(b.counts.items())),
    )


# --------------------------------------------------------------------------------------
# Deviations
# --------------------------------------------------------------------------------------
def _floor_area(b: _Builder) -> float:
    return float(b.rooms.areas.sum())


def _as_built(b: _Builder, cfg: WorldConfig, shifts: bool = True) -> None:
    """Small deviations: shifted walls, partitions added / removed, glass."""
    per100 = _floor_area(b) / 100.0
    rng, res = b.rng, b.res
    if shifts:
        for _ in range(int(round(cfg.wall_shifts * per100))):
            piece = b.wall_piece(rng.uniform(1.5, 4.0), "any")
            if piece is None:
                continue
            mask, _, _, n, _, _ = piece
            cells = max(1, int(round(rng.uniform(*cfg.shift_cm) / 100.0 / res)))
            b.shift_piece(mask, n * rng.choice([-1, 1]), cells)
            b.count("wall_shift")
    for _ in range(int(round(cfg.partitions_removed * per100))):
        piece = b.wall_piece(rng.uniform(1.0, 2.5), "interior")
        if piece is not None:
            b.remove_piece(piece[0])
            b.count("partition_removed")
    for _ in range(int(round(cfg.glass_pieces * per100))):
        piece = b.wall_piece(rng.uniform(1.0, 3.0), "any")
        if piece is not None:
            b.glass |= piece[0] & (b.base == OCCUPIED)
            b.count("glass")
    for _ in range(int(round(cfg.partitions_added * per100))):
        for _try in range(20):
            room = int(rng.integers(b.rooms.num_rooms))
            spots = b.wall_spots(room)
            if not len(spots):
                continue
            p, ang = b.wall_frame(spots[rng.integers(len(spots))])
            length = rng.uniform(1.0, 2.5)
            n = np.array([math.cos(ang), math.sin(ang)])
            c = p + n * (0.5 * length - 0.02)
            item = Item("partition", [rect(c[0], c[1], ang, length, 0.1)], [])
            item.parts = item.footprint
            if b.place(item, room):
                break


def _furnish(b: _Builder, cfg: WorldConfig, upright: float, fallen: bool = False) -> None:
    rng, res = b.rng, b.res
    for room in range(b.rooms.num_rooms):
        area = float(b.rooms.areas[room])
        spots = b.wall_spots(room)
        if len(spots) == 0:
            continue
        wall_len = len(spots) * res
        target = cfg.wall_furniture * upright * wall_len
        lined, tries = 0.0, 0
        while lined < target and tries < 200:
            tries += 1
            p, ang = b.wall_frame(spots[rng.integers(len(spots))])
            kind = rng.choice(["cabinet", "shelf", "desk"], p=[0.35, 0.3, 0.35])
            yaw = ang - np.pi / 2   # local +y (into the room) = the wall normal
            n = np.array([math.cos(ang), math.sin(ang)])
            if kind == "cabinet":
                length, depth = rng.uniform(0.8, 2.0), rng.uniform(0.4, 0.6)
            elif kind == "shelf":
                length, depth = rng.uniform(0.8, 2.4), rng.uniform(0.3, 0.4)
            else:
                length, depth = rng.uniform(1.2, 1.8), rng.uniform(0.7, 0.8)
            c = p + n * (0.5 * depth + 0.03)
            if kind == "desk":
                item = _desk(c[0], c[1], yaw, length, depth, rng)
            else:
                item = _cabinet(c[0], c[1], yaw, length, depth)
                item.kind = kind
            if b.place(item, room, spacing_cells=max(1, int(0.1 / res))):
                lined += length
                if kind == "desk":
                    cc = c + n * (0.5 * depth + 0.2) + rng.normal(0, 0.08, 2)
                    b.place(_chair(cc[0], cc[1], yaw + rng.normal(0, 0.4)), room)
        if area >= 12.0:
            for _ in range(int(round(upright * area / cfg.table_area))):
                cells = b.room_cells(room, 1.2)
                for _try in range(10):
                    if not len(cells):
                        break
                    cell = cells[rng.integers(len(cells))]
                    xy = b.bim.cell_centers(*cell)
                    yaw = b.dominant + rng.integers(2) * np.pi / 2 + rng.normal(0, 0.03)
                    length, depth = rng.uniform(1.2, 2.4), rng.uniform(0.8, 1.2)
                    if b.place(_table(xy[0], xy[1], yaw, length, depth), room,
                               spacing_cells=max(1, int(0.6 / res))):
                        for _c in range(int(rng.integers(2, 7))):
                            side = rng.choice([-1, 1])
                            along = rng.uniform(-0.4, 0.4) * length
                            off = side * (0.5 * depth + 0.3)
                            q = local_to_world(xy[0], xy[1], yaw, np.array([[along, off]]))[0]
                            b.place(_chair(q[0], q[1], yaw + rng.normal(0, 0.3)), room)
                        break
        for _ in range(int(round(area / cfg.clutter_area))):
            for _try in range(10):
                p, ang = b.wall_frame(spots[rng.integers(len(spots))])
                n = np.array([math.cos(ang), math.sin(ang)])
                kind = rng.choice(["box", "bin", "plant"])
                if kind == "box":
                    s = rng.uniform(0.3, 0.6)
                    c = p + n * (0.5 * s + 0.03)
                    poly = rect(c[0], c[1], ang + rng.normal(0, 0.2), s, s)
                else:
                    r = rng.uniform(0.12, 0.2) if kind == "bin" else rng.uniform(0.18, 0.3)
                    c = p + n * (r + 0.03)
                    poly = disc(c[0], c[1], r)
                if b.place(Item(kind, [poly], [poly]), room, spacing_cells=1):
                    break
    # Fallen furniture (disaster): lying cabinets and shelves anywhere.
    if fallen:
        for _ in range(int(round(_floor_area(b) / cfg.fallen_area))):
            for _try in range(10):
                room = int(rng.choice(b.rooms.num_rooms, p=b.rooms.areas / b.rooms.areas.sum()))
                cells = b.room_cells(room, 0.3)
                if not len(cells):
                    break
                xy = b.bim.cell_centers(*cells[rng.integers(len(cells))])
                body = rect(xy[0], xy[1], rng.uniform(0, np.pi), rng.uniform(0.8, 2.2),
                            rng.uniform(0.3, 0.6))
                if b.place(Item("fallen_furniture", [body], [body]), room):
                    break


def _collapse(b: _Builder, cfg: WorldConfig) -> None:
    """Partly collapsed / missing interior walls, with rubble beside the gap."""
    rng, res = b.rng, b.res
    interior_len = _floor_area(b) / 100.0 * 25.0  # rough: 25 m of interior wall per 100 m^2
    removed = 0.0
    tries = 0
    while removed < cfg.collapse_fraction * interior_len and tries < 200:
        tries += 1
        length = rng.uniform(1.2, 3.0)
        piece = b.wall_piece(length, "interior")
        if piece is None:
            continue
        mask, p, u, n, half, sides = piece
        b.remove_piece(mask)
        b.count("wall_collapsed")
        removed += length
        # Rubble from the wall on both sides of the gap, and broken wall stubs.
        centre = b.bim.cell_centers(int(p[0]), int(p[1]))
        along = np.array([u[1], u[0]])  # (x, y) from (drow, dcol)
        across = np.array([n[1], n[0]])
        for _k in range(int(rng.integers(2, 5))):
            off = along * rng.uniform(-0.5, 0.5) * length + across * rng.normal(0, 0.5)
            q = centre + off
            poly = _blob(q[0], q[1], rng.uniform(0.2, 0.5), rng)
            b.place(Item("rubble", [poly], [poly]))


def _rubble(b: _Builder, cfg: WorldConfig) -> None:
    """Rubble piles (some against walls, some in the open) and scattered debris."""
    rng = b.rng
    areas = b.rooms.areas / b.rooms.areas.sum()
    total = _floor_area(b)
    for _ in range(int(round(total / cfg.rubble_area))):
        for _try in range(10):
            room = int(rng.choice(b.rooms.num_rooms, p=areas))
            if rng.random() < 0.5:
                spots = b.wall_spots(room)
                if not len(spots):
                    continue
                p, ang = b.wall_frame(spots[rng.integers(len(spots))])
                r = rng.uniform(0.4, 1.1)
                c = p + np.array([math.cos(ang), math.sin(ang)]) * (0.6 * r)
            else:
                cells = b.room_cells(room, 0.4)
                if not len(cells):
                    continue
                c = b.bim.cell_centers(*cells[rng.integers(len(cells))])
                r = rng.uniform(0.4, 1.0)
            poly = _blob(c[0], c[1], r, rng, n=18, rough=0.4)
            if b.place(Item("rubble_pile", [poly], [poly]), room):
                break
    # Corridors (rooms with three doors or more) partly blocked: piles right beside the
    # keep-clear band, so only the band stays open.
    band_dist = cv2.distanceTransform((~b.keep).astype(np.uint8), cv2.DIST_L2,
                                      cv2.DIST_MASK_PRECISE) * b.res
    for room in range(b.rooms.num_rooms):
        if len(b.rooms.room_doors(room)) < 3:
            continue
        for _ in range(int(round(b.rooms.areas[room] / cfg.blocker_area))):
            r = rng.uniform(0.35, 0.8)
            sel = (b.rooms.labels == room) & (band_dist >= r + 0.02) & (band_dist <= r + 0.1)
            cells = np.argwhere(sel)
            for _try in range(10):
                if not len(cells):
                    break
                c = b.bim.cell_centers(*cells[rng.integers(len(cells))])
                poly = _blob(c[0], c[1], r / 1.3, rng, n=16, rough=0.3)
                if b.place(Item("corridor_blocker", [poly], [poly]), room):
                    break
    free = np.argwhere(b.inside)
    for _ in range(int(round(cfg.debris_density * total))):
        cell = free[rng.integers(len(free))]
        xy = b.bim.cell_centers(*cell)
        s = rng.uniform(0.05, 0.35)
        poly = rect(xy[0], xy[1], rng.uniform(0, np.pi), s, s * rng.uniform(0.3, 1.0))
        b.place(Item("debris", [poly], [poly]))


def overlap_mask(bim: OccupancyGrid, tolerance: float = 0.10) -> np.ndarray:
    """(H, W) bool: cells whose centre lies within ``tolerance`` metres of the centre of an
    occupied BIM cell (the Scan-BIM overlap's "in the BIM" test for beam endpoints)."""
    return distance_field(bim, max_dist=max(2 * tolerance, bim.resolution)) <= tolerance + 1e-6


def world_summary(world: World) -> dict[str, Any]:
    """Counts for the sequence metadata."""
    return {"name": world.name, "seed": world.seed, "objects": dict(world.counts),
            "rooms": world.rooms.num_rooms, "reachable_rooms": list(world.reachable),
            "start_room": world.start_room}

