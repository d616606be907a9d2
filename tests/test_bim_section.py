"""The section kernel (``ogm2pgbm_jax.bim.section``) against a loop reference and geometry."""

import math

import numpy as np
import pytest
import shapely
from reference.bim_section_ref import cells_inside, cells_touched, cut_mesh_ref
from shapely.geometry import LineString, Polygon

from ogm2pgbm_jax.bim.section import SectionRaster, cut_triangles


def box_mesh(x0, y0, z0, x1, y1, z1):
    """Closed box, triangles counter-clockwise seen from outside."""
    v = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], float)
    quads = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    t = [[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads]
    return v, np.array(t)


def rotated(v, yaw, pitch=0.0, shift=(0.0, 0.0, 0.0)):
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    return v @ (rz @ rx).T + np.asarray(shift)


def sphere_mesh(n=12, r=1.0):
    """UV sphere, outward triangles."""
    verts = [[0, 0, r], [0, 0, -r]]
    for i in range(1, n):
        th = math.pi * i / n
        for j in range(2 * n):
            ph = math.pi * j / n
            verts.append([r * math.sin(th) * math.cos(ph), r * math.sin(th) * math.sin(ph),
                          r * math.cos(th)])
    idx = lambda i, j: 2 + (i - 1) * 2 * n + j % (2 * n)  # noqa: E731
    tris = []
    for j in range(2 * n):
        tris.append([0, idx(1, j), idx(1, j + 1)])
        tris.append([1, idx(n - 1, j + 1), idx(n - 1, j)])
    for i in range(1, n - 1):
        for j in range(2 * n):
            a, b, c, d = idx(i, j), idx(i, j + 1), idx(i + 1, j), idx(i + 1, j + 1)
            tris += [[a, c, b], [b, c, d]]
    return np.array(verts, float), np.array(tris)


def seg_set(p, q, digits=9):
    """Unordered segments rounded to ``digits``; points (a vertex touching the plane, or
    end points equal up to rounding) are left out."""
    out = set()
    for a, b in zip(p, q):
        a, b = tuple(np.round(a, digits)), tuple(np.round(b, digits))
        if a != b:
            out.add(tuple(sorted([a, b])))
    return out


def signed_area(p, q):
    """Shoelace sum over oriented segments: the signed area they enclose."""
    return 0.5 * float(np.sum(p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]))


# --------------------------------------------------------------------------------------
# Cutting
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
def test_cut_equals_loop_reference(seed):
    rng = np.random.default_rng(seed)
    v, t = sphere_mesh(10, 1.3)
    bv, bt = box_mesh(-0.5, -0.2, -0.7, 0.9, 0.4, 0.6)
    bv = rotated(bv, rng.uniform(0, 6), rng.uniform(-1, 1), rng.uniform(-1, 1, 3))
    verts = np.concatenate([v, bv])
    tris = np.concatenate([t, bt + len(v)])
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    # Planes through the middle, and one exactly through a vertex (the s = 0 convention).
    for offset in (rng.uniform(-0.5, 0.5), float(verts[3] @ n)):
        seg = cut_triangles(verts, tris, n, offset)
        ref = cut_mesh_ref(verts, tris, n, offset)
        assert seg_set(seg.p, seg.q) == seg_set([a for a, _ in ref], [b for _, b in ref])
        assert np.allclose(seg.p @ n, offset) and np.allclose(seg.q @ n, offset)


def test_section_loops_are_counter_clockwise_with_the_exact_area():
    v, t = box_mesh(0.0, 0.0, 0.0, 2.0, 0.5, 3.0)
    v = rotated(v, 0.7, 0.0, (3.0, -1.0, 0.0))
    seg = cut_triangles(v, t, np.array([0.0, 0.0, 1.0]), 1.2)
    assert signed_area(seg.p, seg.q) == pytest.approx(1.0, abs=1e-12)
    # An inside-out mesh gives the same loop clockwise.
    seg = cut_triangles(v, t[:, ::-1], np.array([0.0, 0.0, 1.0]), 1.2)
    assert signed_area(seg.p, seg.q) == pytest.approx(-1.0, abs=1e-12)
    # The sphere's section is a polygon inscribed in the circle of radius sqrt(r^2 - z^2).
    sv, st = sphere_mesh(24, 1.0)
    seg = cut_triangles(sv, st, np.array([0.0, 0.0, 1.0]), 0.31)
    r2 = 1 - 0.31**2
    assert 0.97 * math.pi * r2 < signed_area(seg.p, seg.q) < math.pi * r2


def test_tilted_plane_section_projects_to_the_floor():
    # A 4 x 2 x 3 box cut by a plane rising 10 % along x: the section's XY projection is the
    # full 4 x 2 footprint as long as the plane stays inside the box's height.
    v, t = box_mesh(0.0, 0.0, 0.0, 4.0, 2.0, 3.0)
    n = np.array([-0.1, 0.0, 1.0]) / math.hypot(0.1, 1.0)
    offset = 1.0 * n[2]  # passes z = 1 at x = 0
    seg = cut_triangles(v, t, n, offset)
    assert np.allclose(seg.p @ n, offset)
    assert signed_area(seg.p[:, :2], seg.q[:, :2]) == pytest.approx(8.0, abs=1e-12)
    z_at = lambda x: 1.0 + 0.1 * x  # noqa: E731
    assert np.allclose(seg.p[:, 2], z_at(seg.p[:, 0]))


def test_a_face_in_the_plane_counts_as_just_above_it():
    v, t = box_mesh(0.0, 0.0, 0.0, 1.0, 1.0, 1.0)
    up = np.array([0.0, 0.0, 1.0])
    # At the top face the plane lies just below it: the full square; at the bottom face the
    # box lies entirely above: nothing.
    assert signed_area(*cut_triangles(v, t, up, 1.0)[:2]) == pytest.approx(1.0)
    assert len(cut_triangles(v, t, up, 0.0).p) == 0
    # Pre-selecting triangles gives the same segments.
    zt = v[t][..., 2]
    cand = np.nonzero((zt.max(1) >= 0.5) & (zt.min(1) < 0.5))[0]
    a, b = cut_triangles(v, t, up, 0.5), cut_triangles(v, t, up, 0.5, cand)
    assert seg_set(a.p, a.q) == seg_set(b.p, b.q)


# --------------------------------------------------------------------------------------
# Rasterising
# --------------------------------------------------------------------------------------
SHAPE = (60, 80)
RES = 0.05
ORIGIN = (0.0, 0.0)


def raster_of(loops, groups=None, shape=SHAPE):
    """SectionRaster of closed polygons given as (N, 2) world rings (oriented as given)."""
    pu, pv, qu, qv, gr = [], [], [], [], []
    for k, ring in enumerate(loops):
        ring = np.asarray(ring, float) / RES
        nxt = np.roll(ring, -1, axis=0)
        pu.append(ring[:, 0]), pv.append(ring[:, 1]), qu.append(nxt[:, 0]), qv.append(nxt[:, 1])
        gr.append(np.full(len(ring), k if groups is None else groups[k]))
    cat = np.concatenate
    ng = (max(groups) + 1) if groups else len(loops)
    return SectionRaster(cat(pu), cat(pv), cat(qu), cat(qv), cat(gr), ng, shape)


def rect(x0, y0, x1, y1):
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


@pytest.mark.parametrize("seed", range(5))
def test_interior_is_cell_centres_inside_and_boundary_is_the_touched_cells(seed):
    rng = np.random.default_rng(seed)
    centre = rng.uniform(1.2, 2.6, 2)
    ang = np.sort(rng.uniform(0, 2 * np.pi, 7))
    rad = rng.uniform(0.4, 1.1, 7)
    ring = np.c_[centre[0] + rad * np.cos(ang), centre[1] + rad * np.sin(ang)]
    poly = Polygon(ring)
    r = raster_of([ring])
    interior = r.mask(np.array([0]), boundary=False)
    assert np.array_equal(interior, cells_inside(poly, ORIGIN, RES, SHAPE))
    boundary = r.mask(np.array([0]), interior=False)
    touched = cells_touched(poly.exterior, ORIGIN, RES, SHAPE)
    assert not (boundary & ~touched).any()
    # Cells the outline crosses for more than a quarter cell are never missed.
    missed = np.argwhere(touched & ~boundary)
    for row, col in missed:
        cell = shapely.box(col * RES, row * RES, (col + 1) * RES, (row + 1) * RES)
        assert poly.exterior.intersection(cell).length < 0.25 * RES + 1e-12
    assert (interior | boundary).sum() >= cells_touched(poly, ORIGIN, RES, SHAPE).sum() - len(
        missed)


def test_winding_unites_overlapping_solids_and_keeps_holes():
    a = rect(0.52, 0.51, 1.53, 1.22)
    b = rect(1.01, 0.83, 2.04, 1.64)
    ring_out = rect(2.31, 0.31, 3.52, 1.52)
    ring_in = rect(2.71, 0.71, 3.12, 1.12)[::-1]  # a hole runs clockwise
    r = raster_of([a, b, ring_out, ring_in], groups=[0, 0, 1, 1])
    union = shapely.union_all([Polygon(a), Polygon(b)])
    assert np.array_equal(r.mask(np.array([0]), boundary=False),
                          cells_inside(union, ORIGIN, RES, SHAPE))
    annulus = Polygon(ring_out, [ring_in])
    assert np.array_equal(r.mask(np.array([1]), boundary=False),
                          cells_inside(annulus, ORIGIN, RES, SHAPE))
    # An inside-out element (clockwise) is filled all the same.
    inv = raster_of([a[::-1]])
    assert np.array_equal(inv.mask(np.array([0]), boundary=False),
                          cells_inside(Polygon(a), ORIGIN, RES, SHAPE))


def test_open_outline_falls_back_to_even_odd_and_thin_walls_appear():
    # Three sides of a rectangle plus a detached piece: rows with an odd number of crossings
    # are not filled by the winding rule but by parity.
    pts = np.array(rect(0.52, 0.51, 1.53, 1.22)) / RES
    pu, pv = pts[:3, 0], pts[:3, 1]
    qu, qv = pts[1:4, 0], pts[1:4, 1]
    r = SectionRaster(pu, pv, qu, qv, np.zeros(3, int), 1, SHAPE)
    assert r.mask(np.array([0])).any()
    # A 1 cm thick wall is thinner than a cell and has no cell centre inside: the boundary
    # still draws it as a line without gaps (8-connected).
    thin = raster_of([rect(0.33, 0.5, 0.34, 2.5)])
    cells = thin.mask(np.array([0]))
    rows = np.nonzero(cells.any(axis=1))[0]
    assert thin.mask(np.array([0]), boundary=False).sum() == 0
    assert np.array_equal(rows, np.arange(rows.min(), rows.max() + 1))
    assert len(rows) == 40


def test_a_face_on_a_cell_edge_marks_only_the_material_side():
    r = raster_of([rect(0.5, 0.5, 1.0, 1.0)])  # every face on a cell edge
    cells = r.mask(np.array([0]))
    assert np.array_equal(np.argwhere(cells).min(0), [10, 10])
    assert np.array_equal(np.argwhere(cells).max(0), [19, 19])
    assert cells.sum() == 100


@pytest.mark.parametrize("jitter", [0.0, 1e-7, 4e-4, -0.013])
@pytest.mark.parametrize("depth", [0.0, 0.15])
def test_openings_leave_a_clean_doorway(jitter, depth):
    # A 0.2 m wall along x with a 0.9 m door whose opening has the wall's thickness (its faces
    # coincide with the wall's up to `jitter` m, less than the 1 mm tolerance, or lie 13 mm
    # outside them) or reaches `depth` m beyond both faces.
    wall = rect(0.313, 1.011, 3.687, 1.211)
    y0, y1 = 1.011 - depth + jitter, 1.211 + depth - jitter
    door = rect(1.5, y0, 2.4, y1)
    r = raster_of([wall, door])
    box, solid, (hole,) = r.subtract_openings(0, [1], tol=1e-3 / RES)
    full = np.zeros(SHAPE, bool)
    full[box[0]:box[1], box[2]:box[3]] = solid
    holes = np.zeros(SHAPE, bool)
    holes[box[0]:box[1], box[2]:box[3]] = hole
    x = (np.arange(SHAPE[1]) + 0.5) * RES
    inner = (x > 1.5 + RES) & (x < 2.4 - RES)
    assert not full[:, inner].any(), "no obstacle cell may remain inside the doorway"
    # The wall on either side stays whole (its centre cells) and its jambs are kept.
    expect = cells_inside(Polygon(wall).difference(Polygon(door)), ORIGIN, RES, SHAPE)
    assert not (expect & ~full).any()
    assert full[:, (x > 1.5 - RES) & (x < 1.5)].any() and full[:, (x > 2.4) & (x < 2.4 + RES)].any()
    # The doorway is reported as the opening's hole, across the whole wall thickness.
    rows = np.nonzero(cells_inside(Polygon(wall), ORIGIN, RES, SHAPE).any(axis=1))[0]
    assert holes[np.ix_(rows, np.nonzero(inner)[0])].all()
    assert not (holes & full).any()


def test_an_opening_thinner_than_its_wall_leaves_the_skins():
    # 13 mm of wall remain on both sides of the opening: real material, drawn as lines.
    wall = rect(0.313, 1.011, 3.687, 1.211)
    door = rect(1.5, 1.024, 2.4, 1.198)
    r = raster_of([wall, door])
    box, solid, _ = r.subtract_openings(0, [1], tol=1e-3 / RES)
    full = np.zeros(SHAPE, bool)
    full[box[0]:box[1], box[2]:box[3]] = solid
    col = int(1.95 / RES)
    skins = shapely.union_all([shapely.box(1.9, 1.011, 2.0, 1.024),
                               shapely.box(1.9, 1.198, 2.0, 1.211)])
    expect = cells_touched(skins, ORIGIN, RES, SHAPE)[:, col]
    assert np.array_equal(full[:, col], expect) and expect.sum() == 3


def test_an_opening_in_a_thin_wall_removes_its_line():
    wall = rect(0.3, 1.0, 3.7, 1.02)  # 2 cm: boundary cells only
    door = rect(1.5, 0.9, 2.4, 1.12)
    r = raster_of([wall, door])
    box, solid, _ = r.subtract_openings(0, [1], tol=1e-3 / RES)
    full = np.zeros(SHAPE, bool)
    full[box[0]:box[1], box[2]:box[3]] = solid
    cols = np.nonzero(full.any(axis=0))[0]
    x = (cols + 0.5) * RES
    assert not ((x > 1.5) & (x < 2.4)).any()
    assert LineString([(0.3, 1.01), (1.5, 1.01)]).length / RES <= ((x < 1.5).sum() + 1)


def test_winding_and_distance_match_shapely():
    from ogm2pgbm_jax.bim.section import winding_and_distance

    rng = np.random.default_rng(7)
    ang = np.sort(rng.uniform(0, 2 * np.pi, 9))
    ring = np.c_[5 + 3 * rng.uniform(0.4, 1, 9) * np.cos(ang),
                 5 + 3 * rng.uniform(0.4, 1, 9) * np.sin(ang)]
    nxt = np.roll(ring, -1, axis=0)
    pts = rng.uniform(0, 10, (400, 2))
    wind, dist = winding_and_distance(pts[:, 0], pts[:, 1], ring[:, 0], ring[:, 1], nxt[:, 0],
                                      nxt[:, 1], pad=20.0)
    poly = Polygon(ring)
    assert np.array_equal(wind != 0, shapely.contains_xy(poly, pts[:, 0], pts[:, 1]))
    assert set(np.unique(wind)) <= {0, 1}
    assert np.allclose(dist, shapely.distance(poly.exterior, shapely.points(pts)))
    # Reversed orientation: winding -1 inside; far points are skipped (winding 0, inf).
    wind_r, _ = winding_and_distance(pts[:, 0], pts[:, 1], nxt[:, 0], nxt[:, 1], ring[:, 0],
                                     ring[:, 1])
    assert np.array_equal(wind_r, -wind)
    w, d = winding_and_distance(np.array([50.0]), np.array([50.0]), ring[:, 0], ring[:, 1],
                                nxt[:, 0], nxt[:, 1])
    assert w[0] == 0 and d[0] == np.inf
