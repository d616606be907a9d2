"""IFC model -> one occupancy grid map per storey (the first step of the method).

For every storey the model is cut by a plane ``cut_height`` above the storey's floor (default
:data:`LIDAR_HEIGHT`, the height of the simulated robot's LiDAR), and the cut is classified:

1. **obstacle layer** (``100``): the sections of the permanent structure
   (:data:`~.model.DEFAULT_OBSTACLE_CLASSES`, changed with ``include`` / ``exclude``), with the
   openings subtracted host by host, so doorways are open;
2. **envelope**: the same cut *with* the doorways and window openings closed (the openings a
   door or window fills), the sections of the ``IfcSpace`` elements and of any door or window
   that fills no opening.  The cells that can be reached from the map border without crossing
   the envelope (4-connected flood fill) are outside; the rest is inside the building.  This is
   the contour hierarchy of the method's second cut (outer contours = the building, their
   children = the rooms) computed as a flood fill, which has no trouble with nested courtyards;
3. **free** (``0``): inside and not an obstacle and not a window opening, so a window never
   becomes free space that joins the rooms to the outside; **unknown** (``-1``): the rest.

All storeys of a model share one frame: the XY bounding box of every triangulated element (not
the openings) plus ``margin``, snapped to multiples of the resolution, so the maps overlay
exactly.

**Slanted floors.**  Where a storey's slab or ramp has an upward face inclined by more than
:data:`MIN_TILT_DEG` (and at most :data:`MAX_TILT_DEG`), the region under that face is cut by
the plane parallel to it at ``cut_height`` along its normal (the method's "rotate the model so
that the floor normal is vertical, then cut"); the region applies to the storey that contains
the slab and to every storey whose elevation lies within the face's height range (the level a
ramp arrives at).  ``floor_normal`` cuts whole storeys parallel to a given plane instead.

**Merge.**  ``merge=True`` adds one map of the requested storeys: each storey contributes the
cells of its footprint (the XY projection of its floor slabs' top faces, or its indoor region
when it has no slab); storeys whose footprints overlap are refused.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..errors import ParameterError
from ..maps.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, world_to_grid
from ..maps.io import MAX_CELLS
from .defaults import LIDAR_HEIGHT
from .model import (
    GEOMETRY_LIBRARIES,
    GEOMETRY_LIBRARY,
    ClassRules,
    Element,
    IfcModelError,
    ModelGeometry,
    Storey,
    classify_elements,
    make_storeys,
    open_ifc,
    read_storeys,
    triangulate,
    unit_scale,
    validate_classes,
)
from .section import SectionRaster, cut_triangles


#: A storey map whose known cells are obstacles at least this often gets a warning.
MOSTLY_OCCUPIED = 0.9

#: Floors inclined by more than this (degrees) are cut parallel to themselves.
MIN_TILT_DEG = 0.5
#: Upward faces steeper than this are not floors (roofs, stairs' sloped undersides).
MAX_TILT_DEG = 20.0
#: Smallest planar inclined face (one plane of a floor element) that makes a slanted-floor
#: region, m^2.  Curved ramps are handled facet by facet, facets smaller than this not at all.
MIN_RAMP_AREA = 0.1
#: Faces of a host and its opening that coincide within this (metres) count as one: a wall
#: face that runs across a doorway ends where the opening begins.
OPENING_TOLERANCE = 1e-3
#: A storey takes over the slanted regions whose faces reach its elevation within this, m.
_LEVEL_TOL = 0.05


# --------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class GridFrame:
    """The common frame of a model's maps: lower-left corner, resolution, (H, W)."""

    origin: tuple[float, float]
    resolution: float
    shape: tuple[int, int]

    def to_grid(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World (..., 2) -> grid coordinates (u, v) in cells (the package's one transform)."""
        return world_to_grid(xy, np.array([self.origin[0], self.origin[1], 0.0]),
                             self.resolution)


@dataclasses.dataclass(frozen=True, eq=False)
class RampRegion:
    """A slanted floor face and the region of a storey map cut parallel to it.

    Attributes:
        guid: GlobalId of the slab / ramp element.
        name: its Name.
        ifc_class: its class.
        normal: (3,) unit normal of the face (upwards).
        slope_deg: inclination of the face.
        z_range: lowest and highest z of the face, metres.
        cells: number of map cells cut parallel to the face.
        mask: (H, W) bool, those cells.
    """

    guid: str
    name: str
    ifc_class: str
    normal: tuple[float, float, float]
    slope_deg: float
    z_range: tuple[float, float]
    cells: int
    mask: np.ndarray = dataclasses.field(repr=False)


@dataclasses.dataclass(frozen=True, eq=False)
class StoreyMap:
    """The map of one storey and how it was made.

    Attributes:
        storey: the :class:`~.model.Storey`.
        grid: the occupancy grid (shared frame).
        cut_height: metres above the floor (along the floor normal).
        cut_z: world z of the cutting plane at the storey's placement point, metres.
        floor_normal: (3,) normal of the storey's cutting plane.
        ramps: slanted-floor regions cut parallel to their face.
        cut_elements: number of obstacle elements cut, per IFC class.
        footprint: (H, W) bool, the storey's own floor area (used by the merge).
    """

    storey: Storey
    grid: OccupancyGrid
    cut_height: float
    cut_z: float
    floor_normal: tuple[float, float, float]
    ramps: tuple[RampRegion, ...]
    cut_elements: dict[str, int]
    footprint: np.ndarray

    @property
    def name(self) -> str:
        return self.storey.name

    @property
    def slug(self) -> str:
        return self.storey.slug

    @property
    def elevation(self) -> float:
        return self.storey.elevation

    @property
    def counts(self) -> dict[str, int]:
        d = self.grid.data
        return {"free": int((d == FREE).sum()), "occupied": int((d == OCCUPIED).sum()),
                "unknown": int((d == UNKNOWN).sum())}

    @property
    def occupied_fraction(self) -> float:
        """Share of the storey's known (free or occupied) cells that are obstacles."""
        c = self.counts
        known = c["free"] + c["occupied"]
        return c["occupied"] / known if known else 1.0


@dataclasses.dataclass(frozen=True)
class SkippedStorey:
    """A storey of the model that got no map, and why."""

    storey: Storey
    reason: str


@dataclasses.dataclass(frozen=True, eq=False)
class IfcMaps:
    """Everything :func:`ifc_to_maps` made from one model.

    Attributes:
        source: the IFC file.
        sha256: hex digest of its bytes.
        schema: IFC schema name.
        unit_scale: metres per length unit of the model.
        frame: the common :class:`GridFrame`.
        cut_height: metres above each floor.
        obstacle_classes: classes of the obstacle layer; ``excluded_classes``: left out.
        storeys: the storey maps, in elevation order.
        skipped: storeys without a map (only when all storeys were requested).
        merged: the merged map (``merge=True``), else None; ``merged_from``: its storeys.
        warnings: one line per storey map that is almost all obstacle (see
            :data:`MOSTLY_OCCUPIED`): the cut passed through solid elements there.
        timings: seconds per stage: open (read the file, storeys, classes), geometry
            (roles + triangulation), storeys (everything per storey, of which cut = plane
            sections, raster = cells, classify = indoor / outdoor), merge, total.
    """

    source: Path
    sha256: str
    schema: str
    unit_scale: float
    frame: GridFrame
    cut_height: float
    obstacle_classes: tuple[str, ...]
    excluded_classes: tuple[str, ...]
    storeys: tuple[StoreyMap, ...]
    skipped: tuple[SkippedStorey, ...]
    merged: OccupancyGrid | None
    merged_from: tuple[str, ...]
    timings: dict[str, float]
    warnings: tuple[str, ...] = ()

    def __getitem__(self, name: str) -> StoreyMap:
        """The map of a storey by name, slug or GlobalId."""
        for m in self.storeys:
            if name in (m.name, m.slug, m.storey.guid):
                return m
        raise KeyError(name)

    def __iter__(self):
        return iter(self.storeys)

    def __len__(self) -> int:
        return len(self.storeys)

    def write(self, out_dir: str | os.PathLike, preview: bool = False) -> list[Path]:
        """Write the maps, ``storeys.json`` and PNGs (see :func:`.output.write_maps`)."""
        from .output import write_maps

        return write_maps(self, out_dir, preview=preview)


# --------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------
def _positive(value: Any, what: str, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterError(f"{what} must be a number of {unit}, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise ParameterError(f"{what} must be a finite number > 0 {unit}, got {value!r}")
    return v


def _unit_normal(value: Any) -> np.ndarray:
    try:
        n = np.asarray(value, np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ParameterError(
            f"floor normal must be three numbers nx ny nz, got {value!r}") from None
    if n.shape != (3,) or not np.all(np.isfinite(n)):
        raise ParameterError(f"floor normal must be three finite numbers nx ny nz, got {value!r}")
    norm = float(np.linalg.norm(n))
    if norm == 0 or n[2] / norm <= math.cos(math.radians(45.0)):
        raise ParameterError(
            f"floor normal {tuple(float(x) for x in n)} must point upwards, within 45 degrees "
            "of +z (nz > 0.707 after normalising)"
        )
    return n / norm


def _select_storeys(storeys: list[Storey], wanted: Sequence[str] | None, path: Path
                    ) -> list[Storey]:
    if wanted is None:
        return storeys
    if isinstance(wanted, str):
        wanted = [wanted]
    chosen: list[Storey] = []
    for name in wanted:
        key = str(name).strip().lower()
        hit = [s for s in storeys
               if key in (s.name.lower(), s.slug, s.guid.lower())]
        if not hit:
            valid = ", ".join(repr(s.name) for s in storeys)
            raise IfcModelError(f"{path}: unknown storey {name!r}; the model's storeys are "
                                f"{valid}")
        for s in hit:
            if s not in chosen:
                chosen.append(s)
    return sorted(chosen, key=lambda s: s.index)


def _frame(geom: ModelGeometry, resolution: float, margin: float, path: Path) -> GridFrame:
    # The building's elements, not the openings (voids often reach far beyond their wall).
    solid = np.array([not e.opening for e in geom.elements], bool)
    used = np.unique(geom.tris[solid[geom.tri_elem]]) if len(geom.tris) else np.zeros(0, int)
    if len(used) == 0:
        raise IfcModelError(f"{path}: no element of the model has geometry to cut")
    xy = geom.verts[used, :2]
    lo = xy.min(axis=0) - margin
    hi = xy.max(axis=0) + margin
    ox = math.floor(round(lo[0] / resolution, 6)) * resolution
    oy = math.floor(round(lo[1] / resolution, 6)) * resolution
    w = math.ceil(round((hi[0] - ox) / resolution, 6))
    h = math.ceil(round((hi[1] - oy) / resolution, 6))
    if w * h > MAX_CELLS:
        raise ParameterError(
            f"{path}: a map of {w} x {h} cells at {resolution:g} m/cell is too large; "
            "choose a coarser resolution"
        )
    return GridFrame((float(ox), float(oy)), resolution, (h, w))


# --------------------------------------------------------------------------------------
# One cutting plane -> layers
# --------------------------------------------------------------------------------------
@dataclasses.dataclass
class _Layers:
    obstacle: np.ndarray
    door: np.ndarray
    window: np.ndarray
    space: np.ndarray
    cut: set[int]

    def paste(self, other: _Layers, region: np.ndarray) -> None:
        for name in ("obstacle", "door", "window", "space"):
            mine = getattr(self, name)
            mine[region] = getattr(other, name)[region]


def _raster_of_plane(geom: ModelGeometry, frame: GridFrame, normal: np.ndarray,
                     offset: float, clock: dict[str, float]) -> SectionRaster:
    horizontal = normal[0] == 0.0 and normal[1] == 0.0
    candidates = None
    if horizontal:
        # Only triangles spanning the plane can cross it (s >= 0 counts as above).
        candidates = np.nonzero((geom.tri_zmax >= offset) & (geom.tri_zmin < offset))[0]
    t0 = time.perf_counter()
    seg = cut_triangles(geom.verts, geom.tris, normal, offset, candidates)
    t1 = time.perf_counter()
    clock["cut"] = clock.get("cut", 0.0) + t1 - t0
    group = geom.tri_elem[seg.tri]
    pu, pv = frame.to_grid(seg.p[:, :2])
    qu, qv = frame.to_grid(seg.q[:, :2])
    raster = SectionRaster(pu, pv, qu, qv, group, len(geom.elements), frame.shape)
    clock["raster"] = clock.get("raster", 0.0) + time.perf_counter() - t1
    return raster


def _layers(geom: ModelGeometry, frame: GridFrame, normal: np.ndarray, offset: float,
            clock: dict[str, float], where: np.ndarray | None = None) -> _Layers:
    """The layers of one cutting plane; ``cut`` lists the obstacle elements that have cells
    where the plane applies (``where``, default everywhere)."""
    raster = _raster_of_plane(geom, frame, normal, offset, clock)
    t0 = time.perf_counter()
    shape = frame.shape
    els = geom.elements
    obstacle = np.zeros(shape, bool)
    door = np.zeros(shape, bool)
    window = np.zeros(shape, bool)
    plain = [e.index for e in els if e.obstacle and not e.openings]
    obstacle |= raster.mask(np.array(plain, np.int64))
    if where is None:
        cut = {i for i in plain if raster.cut(i)}
    else:
        plain_set = set(plain)
        cut = {i for i in raster.groups_in(where) if i in plain_set}
    for e in els:
        if not (e.obstacle and e.openings):
            continue
        res = raster.subtract_openings(e.index, e.openings, OPENING_TOLERANCE / frame.resolution)
        if res is None:
            continue
        (r0, r1, c0, c1), solid, holes = res
        if (solid & where[r0:r1, c0:c1]).any() if where is not None else solid.any():
            cut.add(e.index)
        obstacle[r0:r1, c0:c1] |= solid
        for k, hole in zip(e.openings, holes):
            if els[k].fill == "door":
                door[r0:r1, c0:c1] |= hole
            elif els[k].fill == "window":
                window[r0:r1, c0:c1] |= hole
    space = raster.mask(np.array([e.index for e in els if e.space], np.int64))
    door |= raster.mask(np.array([e.index for e in els if e.door and not e.obstacle], np.int64))
    window |= raster.mask(np.array([e.index for e in els if e.window and not e.obstacle],
                                   np.int64))
    clock["raster"] = clock.get("raster", 0.0) + time.perf_counter() - t0
    return _Layers(obstacle, door, window, space, cut)


def classify(layers: _Layers) -> np.ndarray:
    """Layers -> int8 grid data (-1 / 0 / 100), see the module docstring."""
    envelope = layers.obstacle | layers.door | layers.window | layers.space
    open_ = (~envelope).astype(np.uint8)
    _, labels = cv2.connectedComponents(open_, connectivity=4)
    border = np.unique(np.r_[labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    border = border[border > 0]
    outside = np.isin(labels, border)
    free = ~outside & ~layers.obstacle & ~layers.window
    data = np.full(layers.obstacle.shape, UNKNOWN, np.int8)
    data[free] = FREE
    data[layers.obstacle] = OCCUPIED
    return data


# --------------------------------------------------------------------------------------
# Floors: footprints and slanted regions
# --------------------------------------------------------------------------------------
def _face_normals(geom: ModelGeometry, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangles of an element with their unit normals (T, 3) and areas (T,)."""
    t = geom.element_tris(index)
    a, b, c = geom.verts[t[:, 0]], geom.verts[t[:, 1]], geom.verts[t[:, 2]]
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = n / norm[:, None]
    return t, np.nan_to_num(unit), norm / 2


def _project_triangles(geom: ModelGeometry, frame: GridFrame, tris: np.ndarray) -> np.ndarray:
    """Bool raster of the XY projection of upward-facing triangles (their union): the cells
    whose centre lies under a triangle."""
    if len(tris) == 0:
        return np.zeros(frame.shape, bool)
    a, b, c = (geom.verts[tris[:, k], :2] for k in range(3))
    p = np.concatenate([a, b, c])
    q = np.concatenate([b, c, a])
    pu, pv = frame.to_grid(p)
    qu, qv = frame.to_grid(q)
    raster = SectionRaster(pu, pv, qu, qv, np.zeros(len(p), np.int64), 1, frame.shape)
    return raster.mask(np.array([0]), boundary=False)


@dataclasses.dataclass
class _Slope:
    element: Element
    normal: np.ndarray
    offset: float  # n . p on the face
    z_range: tuple[float, float]
    region: np.ndarray


def _slanted_faces(geom: ModelGeometry, frame: GridFrame) -> list[_Slope]:
    out = []
    cos_max = math.cos(math.radians(MAX_TILT_DEG))
    cos_min = math.cos(math.radians(MIN_TILT_DEG))
    for e in geom.elements:
        if not e.floor or e.storey is None:
            continue
        t, n, area = _face_normals(geom, e.index)
        sel = (n[:, 2] > cos_max) & (n[:, 2] < cos_min) & (area > 0)
        if not sel.any():
            continue
        t, n, area = t[sel], n[sel], area[sel]
        centroid = geom.verts[t].mean(axis=1)
        d = np.einsum("ij,ij->i", n, centroid)
        key = np.c_[np.round(n, 3), np.round(d, 2)]
        _, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        for k in range(inv.max() + 1):
            m = inv == k
            if area[m].sum() < MIN_RAMP_AREA:
                continue
            w = area[m] / area[m].sum()
            normal = (n[m] * w[:, None]).sum(axis=0)
            normal /= np.linalg.norm(normal)
            offset = float((np.einsum("ij,j->i", centroid[m], normal) * w).sum())
            z = geom.verts[t[m]][..., 2]
            out.append(_Slope(e, normal, offset, (float(z.min()), float(z.max())),
                              _project_triangles(geom, frame, t[m])))
    return out


def _footprint(geom: ModelGeometry, frame: GridFrame, storey: Storey) -> np.ndarray:
    """XY projection of the upward faces of the storey's floor elements."""
    parts = []
    for e in geom.elements:
        if not e.floor or e.storey != storey.entity_id:
            continue
        t, n, area = _face_normals(geom, e.index)
        parts.append(t[(n[:, 2] > 0.5) & (area > 0)])
    if not parts:
        return np.zeros(frame.shape, bool)
    return _project_triangles(geom, frame, np.concatenate(parts))


# --------------------------------------------------------------------------------------
# Merge
# --------------------------------------------------------------------------------------
def merge_maps(maps: Sequence[StoreyMap], path: Path | str = "model") -> OccupancyGrid:
    """One map of storeys whose footprints do not overlap (see the module docstring)."""
    if not maps:
        raise ParameterError(f"{path}: no storey map to merge")
    kernel = np.ones((3, 3), np.uint8)
    res = maps[0].grid.resolution
    cores = [cv2.erode(m.footprint.astype(np.uint8), kernel) > 0 for m in maps]
    for i in range(len(maps)):
        for j in range(i + 1, len(maps)):
            both = int((cores[i] & cores[j]).sum())
            smaller = max(min(int(cores[i].sum()), int(cores[j].sum())), 1)
            if both > 0.01 * smaller:
                raise ParameterError(
                    f"{path}: cannot merge storeys {maps[i].name!r} and {maps[j].name!r}: "
                    f"their footprints overlap ({both * res * res:.1f} m^2); --merge combines "
                    "only storeys whose footprints do not overlap (choose them with --storey)"
                )
    data = np.full(maps[0].grid.shape, UNKNOWN, np.int8)
    for m in maps:
        data[m.grid.data == FREE] = FREE
    for m in maps:
        data[m.grid.data == OCCUPIED] = OCCUPIED
    for m in maps:
        data[m.footprint] = m.grid.data[m.footprint]
    g = maps[0].grid
    return OccupancyGrid(data=data, resolution=g.resolution, origin=g.origin)


# --------------------------------------------------------------------------------------
# The pipeline
# --------------------------------------------------------------------------------------
def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def ifc_to_maps(
    path: str | os.PathLike,
    resolution: float = 0.05,
    cut_height: float = LIDAR_HEIGHT,
    storeys: Sequence[str] | str | None = None,
    *,
    merge: bool = False,
    include: Sequence[str] = (),
    exclude: Sequence[str] = (),
    floor_normal: Sequence[float] | None = None,
    margin: float = 1.0,
    num_threads: int = 1,
    geometry_library: str = GEOMETRY_LIBRARY,
    progress: Callable[[str], None] | None = None,
) -> IfcMaps:
    """Cut an IFC model into one occupancy grid map per storey, in one common frame.

    Args:
        path: IFC file (IFC2X3 / IFC4; any length unit: maps are in metres).
        resolution: metres per cell (> 0).
        cut_height: metres above each storey's floor (> 0, below the storey's height); default
            :data:`LIDAR_HEIGHT`.
        storeys: names (or slugs, GlobalIds) of the storeys to map; ``None``: all, skipping
            (and listing) those where nothing is cut or the cut height is above the storey.
        merge: also build the merged map of these storeys (their footprints must not overlap).
        include: IFC classes added to the obstacle layer (e.g. ``IfcFurnishingElement``).
        exclude: IFC classes left out of it (e.g. ``IfcRailing``).
        floor_normal: (3,) normal of the floor; cuts every storey parallel to the plane with
            this normal through the storey's placement point, instead of detecting slanted
            floors.
        margin: metres of unknown border around the model's bounding box.
        num_threads: geometry threads of IfcOpenShell's iterator.
        geometry_library: IfcOpenShell geometry kernel (default CGAL's simple kernel with
            Open CASCADE as fallback; ``"opencascade"`` for Open CASCADE only).
        progress: called with a line per stage.

    Returns:
        :class:`IfcMaps`.

    Raises:
        IfcModelError: the file is missing, not IFC, has no storeys, an unknown storey was
            asked for, or an asked-for storey has no obstacle at the cut height.
        ParameterError: resolution, cut height, classes, floor normal or margin out of range.
    """
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    say = progress or (lambda msg: None)
    path = Path(path)
    resolution = _positive(resolution, "resolution", "m/cell")
    cut_height = _positive(cut_height, "cut height", "m above the floor")
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not (
            math.isfinite(margin) and margin >= 0):
        raise ParameterError(f"margin must be a finite number >= 0 m, got {margin!r}")
    margin = max(float(margin), 2 * resolution)
    normal_user = _unit_normal(floor_normal) if floor_normal is not None else None

    t0 = time.perf_counter()
    model = open_ifc(path)
    scale = unit_scale(model)
    entries = read_storeys(model, scale)
    if not entries:
        raise IfcModelError(f"{path}: the model has no IfcBuildingStorey; nothing to cut "
                            "into storey maps")
    include = validate_classes(model, include, "include")
    exclude = validate_classes(model, exclude, "exclude")
    schema_classes = []
    for c in ClassRules().obstacle:
        try:
            schema_classes.extend(validate_classes(model, [c], "obstacle classes"))
        except ParameterError:  # a default class this schema does not have (IfcRamp ...)
            pass
    rules = ClassRules(include=include, exclude=exclude, obstacle=tuple(schema_classes))
    timings["open"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    entries_el = classify_elements(model, rules)
    if geometry_library not in GEOMETRY_LIBRARIES:
        raise ParameterError(f"geometry library must be one of {', '.join(GEOMETRY_LIBRARIES)}, "
                             f"got {geometry_library!r}")
    geom = triangulate(model, entries_el, num_threads, geometry_library)
    timings["geometry"] = time.perf_counter() - t0

    def top_of(storey_id: int) -> float | None:
        tops = [geom.element_zrange(e.index)[1] for e in geom.elements
                if e.storey == storey_id and (e.obstacle or e.space)
                and geom.element_zrange(e.index) is not None]
        return max(tops) if tops else None

    all_storeys = make_storeys(entries, top_of)
    chosen = _select_storeys(all_storeys, storeys, path)
    explicit = storeys is not None
    frame = _frame(geom, resolution, margin, path)
    say(f"{path.name}: {model.schema}, {len(geom.elements)} elements with geometry, "
        f"{len(geom.tris)} triangles; frame {frame.shape[1]} x {frame.shape[0]} cells at "
        f"{resolution:g} m")

    t0 = time.perf_counter()
    clock: dict[str, float] = {"cut": 0.0, "raster": 0.0, "classify": 0.0}
    slopes = _slanted_faces(geom, frame) if normal_user is None else []
    maps: list[StoreyMap] = []
    skipped: list[SkippedStorey] = []
    z_axis = np.array([0.0, 0.0, 1.0])
    for st in chosen:
        if cut_height >= st.height:
            reason = (f"the cut height {cut_height:g} m is above storey {st.name!r} "
                      f"({st.height:.3f} m high, elevation {st.elevation:.3f} m)")
            if explicit:
                raise ParameterError(f"{path}: {reason}; choose a smaller --cut-height")
            skipped.append(SkippedStorey(st, reason))
            continue
        anchor = np.array([st.anchor_xy[0], st.anchor_xy[1], st.elevation])
        normal = z_axis if normal_user is None else normal_user
        offset = float(normal @ anchor) + cut_height
        applying = []
        for sl in slopes:
            own = sl.element.storey == st.entity_id
            reaches = sl.z_range[0] - _LEVEL_TOL <= st.elevation <= sl.z_range[1] + _LEVEL_TOL
            if own or reaches:
                applying.append(sl)
        flat = ~np.logical_or.reduce([sl.region for sl in applying]) if applying else None
        layers = _layers(geom, frame, normal, offset, clock, where=flat)
        ramps = []
        for sl in applying:
            sub = _layers(geom, frame, sl.normal, sl.offset + cut_height, clock, where=sl.region)
            layers.paste(sub, sl.region)
            layers.cut |= sub.cut
            tilt = math.degrees(math.acos(min(1.0, float(sl.normal[2]))))
            ramps.append(RampRegion(sl.element.guid, sl.element.name, sl.element.ifc_class,
                                    tuple(float(x) for x in sl.normal), tilt, sl.z_range,
                                    int(sl.region.sum()), sl.region))
        if not layers.cut:
            reason = (f"no element of the obstacle classes is cut at {cut_height:g} m above "
                      f"storey {st.name!r} (z = {st.elevation + cut_height:.3f} m)")
            if explicit:
                raise IfcModelError(f"{path}: {reason}")
            skipped.append(SkippedStorey(st, reason))
            continue
        t1 = time.perf_counter()
        data = classify(layers)
        clock["classify"] = clock.get("classify", 0.0) + time.perf_counter() - t1
        grid = OccupancyGrid(data=data, resolution=resolution,
                             origin=(frame.origin[0], frame.origin[1], 0.0))
        counts: dict[str, int] = {}
        for i in sorted(layers.cut):
            c = geom.elements[i].ifc_class
            counts[c] = counts.get(c, 0) + 1
        footprint = _footprint(geom, frame, st)
        if not footprint.any():
            footprint = grid.data != UNKNOWN
        maps.append(StoreyMap(st, grid, cut_height, st.elevation + cut_height,
                              tuple(float(x) for x in normal), tuple(ramps),
                              dict(sorted(counts.items())), footprint))
        c = maps[-1].counts
        say(f"  {st.name}: elevation {st.elevation:.3f} m, cut at {st.elevation + cut_height:.3f}"
            f" m, {sum(counts.values())} elements cut, {c['free']} free / {c['occupied']} "
            f"occupied cells" + (f", {len(ramps)} slanted region(s)" if ramps else ""))
    for s in skipped:
        say(f"  skipped {s.storey.name}: {s.reason}")
    notes = tuple(
        f"storey {m.name!r}: {100 * m.occupied_fraction:.0f} % of its mapped cells are obstacles "
        f"(the cut at z = {m.cut_z:.3f} m runs through solid elements: a roof, a slab or the "
        "ground at that height?); check --cut-height, or leave the storey out with --storey"
        for m in maps if m.occupied_fraction >= MOSTLY_OCCUPIED)
    for note in notes:
        warnings.warn(note, stacklevel=2)
    timings["storeys"] = time.perf_counter() - t0
    timings.update(clock)
    if not maps:
        reasons = "; ".join(s.reason for s in skipped)
        raise IfcModelError(f"{path}: no storey could be mapped ({reasons})")

    t0 = time.perf_counter()
    merged = merge_maps(maps, path) if merge else None
    timings["merge"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    return IfcMaps(
        source=path,
        sha256=_sha256(path),
        schema=model.schema,
        unit_scale=scale,
        frame=frame,
        cut_height=cut_height,
        obstacle_classes=tuple(rules.obstacle_classes),
        excluded_classes=tuple(exclude),
        storeys=tuple(maps),
        skipped=tuple(skipped),
        merged=merged,
        merged_from=tuple(m.name for m in maps) if merge else (),
        timings=timings,
        warnings=notes,
    )

