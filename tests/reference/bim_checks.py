"""Acceptance checks of a storey map against the model's own geometry (issue 3).

Every expectation here is computed from the IFC file independently of ``ogm2pgbm_jax.bim``:
element sections come from IfcOpenShell's triangulation *with* its 3D opening booleans, cut by
the loop reference and turned into polygons by GEOS (:mod:`reference.bim_section_ref`); which
elements are structure is decided from their class and aggregate here, not by the package.
"""

from __future__ import annotations

import dataclasses
import functools

import cv2
import numpy as np
import shapely
import shapely.ops

from reference.bim_section_ref import (
    cell_centres,
    cells_inside,
    element_lines,
    element_section,
    model_meshes,
)

#: Structure as the issue lists it (plus slabs and ramps, which the package also includes).
STRUCTURE = ("IfcWall", "IfcColumn", "IfcCurtainWall", "IfcStair", "IfcStairFlight",
             "IfcRailing", "IfcBuildingElementProxy", "IfcSlab", "IfcRamp", "IfcRampFlight")


@functools.lru_cache(maxsize=8)
def _model(path: str):
    import ifcopenshell

    return ifcopenshell.open(path)


def _chain(e):
    import ifcopenshell.util.element as ue

    chain = [e]
    a = ue.get_aggregate(e)
    while a is not None and not a.is_a("IfcSpatialStructureElement") and len(chain) < 16:
        chain.append(a)
        a = ue.get_aggregate(a)
    return chain


def is_structure(e) -> bool:
    chain = _chain(e)
    if any(x.is_a("IfcDoor") or x.is_a("IfcWindow") for x in chain):
        return False
    return any(x.is_a(c) for x in chain for c in STRUCTURE)


def kind_of(e) -> str:
    if e.is_a("IfcOpeningElement"):
        fill = e.HasFillings[0].RelatedBuildingElement if e.HasFillings else None
        if fill is not None and fill.is_a("IfcDoor"):
            return "door_opening"
        return "window_opening" if fill is not None and fill.is_a("IfcWindow") else "other"
    chain = _chain(e)
    if any(x.is_a("IfcDoor") for x in chain):
        return "door"
    if any(x.is_a("IfcWindow") for x in chain):
        return "window"
    if e.is_a("IfcSpace"):
        return "space"
    return "structure" if is_structure(e) else "other"


@dataclasses.dataclass
class StoreyReference:
    """Sections of one storey's cut, per kind (shapely geometries in world metres)."""

    z: float
    walls: object  # union of IfcWall sections (openings subtracted by IfcOpenShell)
    structure: object  # union of every structural element's section (areas and lines)
    doors: list  # [(name, geometry)] of the door leaves
    windows: object
    doorways: object  # union of the openings doors fill
    window_openings: object  # union of the openings windows fill
    spaces: list  # [(name, polygon)] of the storey's own spaces
    slabs: object  # XY projections of all slabs (anywhere)


def storey_reference(path, storey_id: int, z: float) -> StoreyReference:
    """Reference sections at height z for the storey with STEP id ``storey_id``."""
    import ifcopenshell.util.element as ue

    model = _model(str(path))
    storey = model.by_id(storey_id)
    meshes = model_meshes(str(path))
    walls, structure, doors, windows, spaces, slabs = [], [], [], [], [], []
    doorways, window_openings = [], []
    for sid, mesh in sorted(meshes.items()):
        e = model.by_id(sid)
        kind = kind_of(e)
        if e.is_a("IfcSlab"):
            _, _, v, f = mesh
            slabs.append(shapely.union_all([shapely.Polygon(v[t, :2]) for t in f
                                            if shapely.Polygon(v[t, :2]).area > 0]))
        zt = mesh[2][:, 2]
        if not (zt.min() < z <= zt.max() or zt.min() <= z < zt.max()):
            continue
        area = element_section(mesh, z)
        geom = area if not area.is_empty else element_lines(mesh, z)
        if geom.is_empty:
            continue
        if kind == "structure":
            structure.append(geom)
            if e.is_a("IfcWall"):
                walls.append(area)
        elif kind == "door":
            doors.append((e.Name or str(sid), geom))
        elif kind == "window":
            windows.append(geom)
        elif kind == "door_opening":
            doorways.append(geom)
        elif kind == "window_opening":
            window_openings.append(geom)
        elif kind == "space" and ue.get_aggregate(e) == storey and not area.is_empty:
            spaces.append((e.Name or str(sid), area))
    u = shapely.union_all
    return StoreyReference(z, u(walls), u(structure), doors, u(windows), u(doorways),
                           u(window_openings), spaces, u(slabs))


# --------------------------------------------------------------------------------------
# The checks
# --------------------------------------------------------------------------------------
def wall_coverage(grid, ref: StoreyReference, ignore=None) -> float:
    """Fraction of wall-footprint cells (centre inside a wall's section) that are obstacle."""
    fp = cells_inside(ref.walls, grid.origin[:2], grid.resolution, grid.shape)
    if ignore is not None:
        fp &= ~ignore
    return float(grid.occupied[fp].mean()) if fp.any() else 1.0


def far_obstacle_fraction(grid, ref: StoreyReference, ignore=None) -> float:
    """Fraction of obstacle cells whose centre lies more than one cell from any structure."""
    occ = grid.occupied.copy()
    if ignore is not None:
        occ &= ~ignore
    rows, cols = np.nonzero(occ)
    if not len(rows):
        return 0.0
    c = cell_centres(grid.origin[:2], grid.resolution, grid.shape)[rows, cols]
    d = shapely.distance(ref.structure, shapely.points(c))
    return float(np.mean(d > grid.resolution))


def free_labels(grid) -> np.ndarray:
    """4-connected labels of the free cells (0 elsewhere)."""
    return cv2.connectedComponents(grid.free.astype(np.uint8), connectivity=4)[1]


def interior_point(poly, tol):
    """The point of a space farthest from its boundary (pole of inaccessibility)."""
    if poly.geom_type != "Polygon":
        poly = max(poly.geoms, key=lambda g: g.area)
    return shapely.ops.polylabel(poly, tolerance=tol)


def space_cells(grid, ref: StoreyReference) -> dict[str, tuple[int, int]]:
    """(row, col) of every space's interior point."""
    out = {}
    for name, poly in ref.spaces:
        p = interior_point(poly, grid.resolution / 4)
        r, c = grid.world_to_cell(np.array([p.x, p.y]))
        out[name] = (int(r), int(c))
    return out


def door_joins(ref: StoreyReference, max_gap: float = 0.35) -> list[tuple[str, list[str]]]:
    """Per door at the cut, the spaces within ``max_gap`` m of its section."""
    out = []
    for name, geom in ref.doors:
        near = [sname for sname, poly in ref.spaces if poly.distance(geom) < max_gap]
        out.append((name, near))
    return out


def envelope(ref: StoreyReference):
    """The building at the cut: structure, doors, windows, the openings they fill and the
    spaces, outer rings filled.  (Openings reach a little beyond their wall, so this
    tolerates free cells up to that far outside a doorway.)"""
    parts = [ref.structure, ref.windows, ref.doorways, ref.window_openings] + [
        g for _, g in ref.doors] + [p for _, p in ref.spaces]
    u = shapely.union_all([p.buffer(0) if p.geom_type.endswith("Polygon") else p.buffer(1e-3)
                           for p in parts if not p.is_empty])
    polys = [u] if u.geom_type == "Polygon" else [g for g in getattr(u, "geoms", [])
                                                   if g.geom_type == "Polygon"]
    return shapely.union_all([shapely.Polygon(p.exterior) for p in polys])


def free_outside(grid, polygon) -> int:
    """Number of free cells whose centre lies outside ``polygon``."""
    rows, cols = np.nonzero(grid.free)
    c = cell_centres(grid.origin[:2], grid.resolution, grid.shape)[rows, cols]
    return int((~shapely.contains_xy(polygon, c[:, 0], c[:, 1])).sum())


def leaks_to_outside(grid, ref: StoreyReference, slack_cells: int = 2) -> int:
    """Free cells 4-adjacent to the outside that are not at a doorway.

    Outside = unknown cells connected to the map border whose centre lies outside the
    envelope (:func:`envelope`).  A window must never give such a cell (its opening is
    unknown and inside the envelope); an exterior doorway does (the robot walks out)."""
    unknown = grid.unknown.astype(np.uint8)
    _, lab = cv2.connectedComponents(unknown, connectivity=4)
    border = np.unique(np.r_[lab[0], lab[-1], lab[:, 0], lab[:, -1]])
    outside = np.isin(lab, border[border > 0])
    cc = cell_centres(grid.origin[:2], grid.resolution, grid.shape)
    outside &= ~shapely.contains_xy(envelope(ref), cc[..., 0], cc[..., 1])
    touch = cv2.dilate(outside.astype(np.uint8), np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]],
                                                          np.uint8)) > 0
    cand = grid.free & touch
    if not cand.any():
        return 0
    rows, cols = np.nonzero(cand)
    c = cc[rows, cols]
    doors = shapely.union_all([g for _, g in ref.doors] + [ref.doorways])
    if doors.is_empty:
        return len(rows)
    d = shapely.distance(doors, shapely.points(c))
    return int((d > slack_cells * grid.resolution).sum())


def window_cells_free(grid, ref: StoreyReference) -> int:
    """Free cells whose centre lies in a window's section."""
    if ref.windows.is_empty:
        return 0
    w = cells_inside(ref.windows, grid.origin[:2], grid.resolution, grid.shape)
    return int((w & grid.free).sum())


def free_off_slabs(grid, ref: StoreyReference) -> int:
    """Free cells (centres) neither over or under a slab of the model nor in a doorway, one
    cell of slack: indoor space has a floor or a roof."""
    rows, cols = np.nonzero(grid.free)
    c = cell_centres(grid.origin[:2], grid.resolution, grid.shape)[rows, cols]
    covered = shapely.union_all([ref.slabs, ref.doorways])
    d = shapely.distance(covered, shapely.points(c))
    return int((d > grid.resolution).sum())
