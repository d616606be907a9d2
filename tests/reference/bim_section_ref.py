"""Plain references for IFC sections: a per-triangle loop cutter, shapely polygons, and the
sections of a model's elements computed with IfcOpenShell's own 3D opening booleans.

Written independently of ``ogm2pgbm_jax.bim``: the cutter is a Python loop over triangles, the
section of an element is the polygon GEOS builds from its segments (``shapely.build_area``),
cells are classified by exact point-in-polygon / polygon-box tests, and openings are subtracted
by IfcOpenShell's solid booleans instead of in the plane.
"""

from __future__ import annotations

import atexit
import functools
import shutil
import tempfile
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import MultiLineString, Polygon, box


def cut_mesh_ref(verts, tris, normal, offset):
    """Segments ``[(p, q), ...]`` (3D, unoriented) where each triangle crosses the plane.

    A vertex with ``n . v - offset >= 0`` counts as above the plane (the same convention as a
    plane taken infinitesimally below ``offset``).
    """
    normal = np.asarray(normal, float)
    out = []
    for tri in np.asarray(tris):
        pts = [np.asarray(verts[i], float) for i in tri]
        s = [float(p @ normal) - offset for p in pts]
        up = [x >= 0 for x in s]
        if all(up) or not any(up):
            continue
        cross = []
        for a, b in ((0, 1), (1, 2), (2, 0)):
            if up[a] != up[b]:
                t = s[a] / (s[a] - s[b])
                cross.append(pts[a] + t * (pts[b] - pts[a]))
        if np.any(cross[0] != cross[1]):
            out.append((cross[0], cross[1]))
    return out


def segments_to_area(segments, ndigits: int = 7):
    """Polygon(s) enclosed by 2D segments (even-odd), via GEOS BuildArea; empty if none."""
    if not segments:
        return Polygon()
    lines = [((round(p[0], ndigits), round(p[1], ndigits)),
              (round(q[0], ndigits), round(q[1], ndigits))) for p, q in segments]
    noded = shapely.unary_union(MultiLineString(lines))
    area = shapely.build_area(noded)
    return area if area is not None else Polygon()


def cell_centres(origin, resolution, shape):
    """(H, W, 2) world centres of the cells of a grid (row 0 = lowest y)."""
    h, w = shape
    xs = origin[0] + (np.arange(w) + 0.5) * resolution
    ys = origin[1] + (np.arange(h) + 0.5) * resolution
    return np.stack(np.meshgrid(xs, ys), axis=-1)


def cells_inside(geom, origin, resolution, shape):
    """(H, W) bool: cells whose centre lies inside ``geom`` (strictly, as GEOS decides)."""
    c = cell_centres(origin, resolution, shape)
    if geom.is_empty:
        return np.zeros(shape, bool)
    return shapely.contains_xy(geom, c[..., 0], c[..., 1])


def cells_touched(geom, origin, resolution, shape):
    """(H, W) bool: cells whose square intersects ``geom`` (points, lines or polygons)."""
    out = np.zeros(shape, bool)
    if geom.is_empty:
        return out
    x0, y0, x1, y1 = geom.bounds
    c0 = max(int(np.floor((x0 - origin[0]) / resolution)) - 1, 0)
    c1 = min(int(np.floor((x1 - origin[0]) / resolution)) + 2, shape[1])
    r0 = max(int(np.floor((y0 - origin[1]) / resolution)) - 1, 0)
    r1 = min(int(np.floor((y1 - origin[1]) / resolution)) + 2, shape[0])
    rr, cc = np.mgrid[r0:r1, c0:c1]
    boxes = shapely.box(origin[0] + cc * resolution, origin[1] + rr * resolution,
                        origin[0] + (cc + 1) * resolution, origin[1] + (rr + 1) * resolution)
    shapely.prepare(geom)
    out[r0:r1, c0:c1] = shapely.intersects(geom, boxes)
    return out


# --------------------------------------------------------------------------------------
# Model sections with IfcOpenShell's booleans
# --------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=8)
def model_meshes(path: str):
    """``{step_id: (class, name, verts, tris)}`` of walls, columns, slabs, doors, windows,
    spaces, stairs, railings, ramps, curtain walls, members, plates, proxies and the openings
    that doors and windows fill, with openings subtracted from their hosts by IfcOpenShell
    (world coordinates, metres)."""
    import ifcopenshell
    import ifcopenshell.geom

    model = ifcopenshell.open(path)
    classes = ("IfcWall", "IfcColumn", "IfcSlab", "IfcDoor", "IfcWindow", "IfcSpace", "IfcStair",
               "IfcStairFlight", "IfcRailing", "IfcRamp", "IfcRampFlight", "IfcCurtainWall",
               "IfcMember", "IfcPlate", "IfcBuildingElementProxy")
    ents = []
    for c in classes:
        try:
            ents.extend(model.by_type(c))
        except RuntimeError:
            pass
    ents.extend(op for op in model.by_type("IfcOpeningElement") if op.HasFillings)
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    it = ifcopenshell.geom.iterator(settings, model, 1, include=list({e.id(): e for e in ents}
                                                                      .values()))
    out = {}
    if it.initialize():
        while True:
            sh = it.get()
            v = np.array(sh.geometry.verts, float).reshape(-1, 3)
            f = np.array(sh.geometry.faces, int).reshape(-1, 3)
            e = model.by_id(sh.id)
            out[sh.id] = (e.is_a(), e.Name or "", v, f)
            if not it.next():
                break
    return out


def element_section(mesh, z):
    """Section polygon of one element mesh at height z (projected to XY); empty if not cut."""
    _, _, v, f = mesh
    zt = v[f][..., 2]
    sel = f[(zt.max(axis=1) >= z) & (zt.min(axis=1) < z)]
    segs = cut_mesh_ref(v, sel, (0.0, 0.0, 1.0), z)
    return segments_to_area([(p[:2], q[:2]) for p, q in segs])


def element_lines(mesh, z):
    """The section's segments as a MultiLineString (for elements too thin for an area)."""
    _, _, v, f = mesh
    zt = v[f][..., 2]
    sel = f[(zt.max(axis=1) >= z) & (zt.min(axis=1) < z)]
    segs = cut_mesh_ref(v, sel, (0.0, 0.0, 1.0), z)
    if not segs:
        return MultiLineString()
    return MultiLineString([(tuple(p[:2]), tuple(q[:2])) for p, q in segs])


def write_synthetic(length_unit: str = "m") -> Path:
    """The synthetic office written once per test session (cached in a temporary folder)."""
    return _synthetic(length_unit)


@functools.lru_cache(maxsize=2)
def _synthetic(length_unit: str) -> Path:
    from ogm2pgbm_jax.bim import synthetic_office

    folder = Path(tempfile.mkdtemp(prefix="ogm2pgbm_bim_"))
    atexit.register(shutil.rmtree, folder, True)
    return synthetic_office(folder / f"synthetic_office_{length_unit}.ifc", length_unit=length_unit)


__all__ = ["box", "cell_centres", "cells_inside", "cells_touched", "cut_mesh_ref", "element_lines",
           "element_section", "model_meshes", "segments_to_area", "write_synthetic"]
