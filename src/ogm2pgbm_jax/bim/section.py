"""Plane sections of triangle meshes and their conservative rasterisation (numpy, vectorised).

This is the kernel of IFC -> occupancy grid: every element of a building model arrives as a
triangle mesh in world coordinates, the cutting plane ``n . p = offset`` turns the triangles
that cross it into line segments, and the segments of each element are turned into grid cells.

**Cutting.**  With ``s = n . v - offset`` at each vertex, a triangle crosses the plane when its
vertices are not all on one side; points with ``s = 0`` count as *above* (symbolic
perturbation: the plane is taken infinitesimally below ``offset``), so every closed mesh gives
closed section loops and a face lying in the plane is never cut twice.  The crossing point of an
edge is computed from its lower-numbered vertex, so two triangles that share an edge produce
bit-identical end points.  Segments are oriented with the material on their left
(``direction = n x n_triangle``): the section of an outward-oriented solid is a set of
counter-clockwise loops seen from the side the normal points to.  Segments are then projected
orthogonally onto the world XY plane (for a tilted plane that is the same as rotating the model
so that the plane's normal is vertical, cutting, and rotating back).

**Rasterising.**  A cell belongs to an element when any part of the element's section lies in
it (conservative rasterisation), built from two parts:

* interior: scanlines through the cell-centre rows; along each row the crossings of one
  element's segments are sorted and the cells whose centres lie between crossings with a
  non-zero *winding number* are filled.  The winding rule unites overlapping solids of one
  element (an even-odd rule would cut holes where they overlap) and needs no loop assembly, so
  T-junctions and duplicated vertices do not matter.  Rows where the crossings of an element do
  not balance (an open surface model) fall back to the even-odd rule.
* boundary: every segment is sampled at quarter-cell steps (nudged a millionth of a cell into
  the material, so a face exactly on a cell edge marks one side only) and the cells of the
  samples are added, so walls thinner than a cell still appear, as an 8-connected line.

Openings are subtracted in 2D, host by host (:meth:`SectionRaster.subtract_openings`):
``(A \\ B) n P = (A n P) \\ (B n P)`` for a plane P, so this equals the 3D boolean that
IfcOpenShell would otherwise compute for each wall, at a fraction of the cost.  The boundary of
the result is clipped exactly (point-in-polygon of the boundary samples against the opening),
so the faces of a wall that run across a doorway leave no line of cells behind.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: Boundary samples per cell along a segment.
_SAMPLES_PER_CELL = 4
#: Boundary samples sit this far (cells) inside the material (see :func:`sample_segments`).
_INWARD = 1e-6


class Segments(NamedTuple):
    """Oriented section segments (material on the left, seen from above).

    Attributes:
        p: (M, 3) start points, world metres.
        q: (M, 3) end points.
        tri: (M,) index of the triangle each segment comes from.
    """

    p: np.ndarray
    q: np.ndarray
    tri: np.ndarray


class Spans(NamedTuple):
    """Runs of filled cells: cells ``(row, c0..c1)`` (inclusive) of element ``group``."""

    row: np.ndarray
    c0: np.ndarray
    c1: np.ndarray
    group: np.ndarray


class Cells(NamedTuple):
    """Single cells ``(row, col)`` of element ``group`` (the sampled section boundary)."""

    row: np.ndarray
    col: np.ndarray
    group: np.ndarray


def cut_triangles(
    verts: np.ndarray,
    tris: np.ndarray,
    normal: np.ndarray,
    offset: float,
    candidates: np.ndarray | None = None,
) -> Segments:
    """Intersect triangles with the plane ``normal . p = offset``.

    Args:
        verts: (V, 3) float64 vertex positions, metres.
        tris: (T, 3) int vertex indices, counter-clockwise seen from outside the solid.
        normal: (3,) unit normal of the plane.
        offset: plane offset along ``normal``, metres.
        candidates: optional (K,) indices of the triangles to test (a pre-selection by height);
            default all.

    Returns:
        :class:`Segments`, one per crossing triangle, in triangle order.
    """
    normal = np.asarray(normal, np.float64)
    s = verts @ normal - float(offset)
    tri_idx = np.arange(len(tris)) if candidates is None else np.asarray(candidates)
    t3 = tris[tri_idx]
    above = s[t3] >= 0.0
    num_above = above.sum(axis=1)
    crossing = (num_above == 1) | (num_above == 2)
    tri_idx = tri_idx[crossing]
    t3 = t3[crossing]
    above = above[crossing]
    num_above = num_above[crossing]
    if len(tri_idx) == 0:
        empty = np.zeros((0, 3))
        return Segments(empty, empty.copy(), np.zeros(0, np.int64))
    # The lone vertex is the one on its own side of the plane; the two crossing edges both
    # start there.  (lone, lone+1, lone+2) keeps the triangle's orientation.
    lone = np.where(num_above == 1, np.argmax(above, axis=1), np.argmin(above, axis=1))
    rows = np.arange(len(t3))
    i0 = t3[rows, lone]
    i1 = t3[rows, (lone + 1) % 3]
    i2 = t3[rows, (lone + 2) % 3]

    def edge_point(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        s_lo, s_hi = s[lo], s[hi]
        t = s_lo / (s_lo - s_hi)  # s_lo and s_hi lie on different sides: never 0 / 0
        return verts[lo] + t[:, None] * (verts[hi] - verts[lo])

    p = edge_point(i0, i1)
    q = edge_point(i0, i2)
    n_tri = np.cross(verts[i1] - verts[i0], verts[i2] - verts[i0])
    along = np.cross(normal, n_tri)
    flip = np.einsum("ij,ij->i", q - p, along) < 0
    p, q = np.where(flip[:, None], q, p), np.where(flip[:, None], p, q)
    keep = np.any(p != q, axis=1)  # a vertex touching the plane gives a point, not a segment
    return Segments(p[keep], q[keep], tri_idx[keep])


def scanline_spans(
    pu: np.ndarray,
    pv: np.ndarray,
    qu: np.ndarray,
    qv: np.ndarray,
    group: np.ndarray,
    shape: tuple[int, int],
) -> Spans:
    """Cells whose centres lie inside the section of each group (non-zero winding).

    Args:
        pu, pv, qu, qv: (M,) segment end points in grid coordinates (cells; cell ``(r, c)``
            covers ``c <= u < c + 1``, ``r <= v < r + 1``).
        group: (M,) int element index of each segment; groups are filled independently.
        shape: (H, W) of the grid; spans are clipped to it.

    Returns:
        :class:`Spans` of the filled cells.
    """
    h, w = shape
    vmin = np.minimum(pv, qv)
    vmax = np.maximum(pv, qv)
    # Rows r whose centre r + 0.5 lies in [vmin, vmax): half-open, so a vertex shared by two
    # segments is counted once and horizontal segments not at all.
    r_start = np.maximum(np.ceil(vmin - 0.5), 0).astype(np.int64)
    r_end = np.minimum(np.ceil(vmax - 0.5), h).astype(np.int64)
    count = np.maximum(r_end - r_start, 0)
    total = int(count.sum())
    if total == 0:
        z = np.zeros(0, np.int64)
        return Spans(z, z, z, z)
    seg = np.repeat(np.arange(len(pu)), count)
    first = np.cumsum(count) - count
    row = r_start[seg] + (np.arange(total) - first[seg])
    dv = qv[seg] - pv[seg]
    u = pu[seg] + (row + 0.5 - pv[seg]) * (qu[seg] - pu[seg]) / dv
    sign = np.where(dv > 0, 1, -1).astype(np.int64)
    g = group[seg].astype(np.int64)
    order = np.lexsort((u, row, g))
    u, row, g, sign = u[order], row[order], g[order], sign[order]
    key = g * (h + 1) + row
    new = np.r_[True, key[1:] != key[:-1]]
    start = np.nonzero(new)[0]
    group_id = np.cumsum(new) - 1
    cum = np.cumsum(sign)
    base = (cum - sign)[start]  # running total before each group
    winding = cum - base[group_id]
    balanced = winding[np.r_[start[1:] - 1, len(cum) - 1]] == 0
    rank = np.arange(len(u)) - start[group_id]
    same_next = np.r_[key[1:] == key[:-1], False]
    inside = np.where(balanced[group_id], winding != 0, rank % 2 == 0) & same_next
    k = np.nonzero(inside)[0]
    c0 = np.ceil(u[k] - 0.5).astype(np.int64)
    c1 = np.floor(u[k + 1] - 0.5).astype(np.int64)
    c0 = np.maximum(c0, 0)
    c1 = np.minimum(c1, w - 1)
    ok = c0 <= c1
    return Spans(row[k][ok], c0[ok], c1[ok], g[k][ok])


def sample_segments(
    pu: np.ndarray, pv: np.ndarray, qu: np.ndarray, qv: np.ndarray, side: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points along each segment at most a quarter cell apart, end points included.

    Each point is moved by :data:`_INWARD` cells to the segment's left (``side = 1``: into the
    material, which the orientation puts on the left) or right (``side = -1``), and the end
    points as far towards the segment's middle, so that a face or corner lying exactly on a
    cell edge marks the cell on the material's side only, whatever the last bits of the
    coordinates are.

    Returns:
        ``(u, v, seg)``: sample coordinates (cells) and the index of their segment.
    """
    du, dv = qu - pu, qv - pv
    length = np.hypot(du, dv)
    n = np.ceil(length * _SAMPLES_PER_CELL).astype(np.int64) + 1
    total = int(n.sum())
    seg = np.repeat(np.arange(len(pu)), n)
    first = np.cumsum(n) - n
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(length > 0, _INWARD / length, 0.0)
    # End points are pulled along the segment by the same amount (corners lie on two edges).
    ends = np.minimum(rel, 0.5)[seg]
    t = ends + (1 - 2 * ends) * (np.arange(total) - first[seg]) / np.maximum(n[seg] - 1, 1)
    shift = side * rel[seg]
    u = pu[seg] + t * du[seg] - shift * dv[seg]
    v = pv[seg] + t * dv[seg] + shift * du[seg]
    return u, v, seg


def points_to_cells(u: np.ndarray, v: np.ndarray, group: np.ndarray,
                    shape: tuple[int, int]) -> Cells:
    """Cells of points (unique per group), clipped to the grid."""
    h, w = shape
    col = np.floor(u).astype(np.int64)
    row = np.floor(v).astype(np.int64)
    g = np.asarray(group, np.int64)
    ok = (row >= 0) & (row < h) & (col >= 0) & (col < w)
    key = np.unique((g[ok] * h + row[ok]) * w + col[ok])
    return Cells((key // w) % h, key % w, key // (h * w))


def boundary_cells(
    pu: np.ndarray,
    pv: np.ndarray,
    qu: np.ndarray,
    qv: np.ndarray,
    group: np.ndarray,
    shape: tuple[int, int],
) -> Cells:
    """Cells touched by the segments, sampled at quarter-cell steps (unique per group)."""
    if len(pu) == 0:
        z = np.zeros(0, np.int64)
        return Cells(z, z, z)
    u, v, seg = sample_segments(pu, pv, qu, qv)
    return points_to_cells(u, v, np.asarray(group)[seg], shape)


def winding_and_distance(
    u: np.ndarray, v: np.ndarray, pu: np.ndarray, pv: np.ndarray, qu: np.ndarray,
    qv: np.ndarray, pad: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Winding number of the closed segment set around each point, and the distance from
    each point to the nearest segment (same units as the coordinates).

    Points outside the segments' bounding box (padded by ``pad``) are not tested: they get
    winding 0 and distance inf.

    Args:
        u, v: (N,) points; pu, pv, qu, qv: (M,) oriented segments; pad: bounding-box margin.

    Returns:
        ``(winding, distance)``, each (N,).
    """
    winding = np.zeros(len(u), np.int64)
    distance = np.full(len(u), np.inf)
    if len(pu) == 0 or len(u) == 0:
        return winding, distance
    near = ((u >= min(pu.min(), qu.min()) - pad) & (u <= max(pu.max(), qu.max()) + pad)
            & (v >= min(pv.min(), qv.min()) - pad) & (v <= max(pv.max(), qv.max()) + pad))
    if near.any():
        w, d = _winding_and_distance(u[near], v[near], pu, pv, qu, qv)
        winding[near] = w
        distance[near] = d
    return winding, distance


def _winding_and_distance(u, v, pu, pv, qu, qv):
    U, V = u[:, None], v[:, None]
    up = (pv <= V) & (qv > V)  # half-open in v, as the scanline fill
    down = (qv <= V) & (pv > V)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = pu + (V - pv) * (qu - pu) / (qv - pv)
    right = x > U
    winding = (np.where(up & right, 1, 0) - np.where(down & right, 1, 0)).sum(axis=1)
    du, dv = qu - pu, qv - pv
    ll = du * du + dv * dv
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip(((U - pu) * du + (V - pv) * dv) / ll, 0.0, 1.0)
    t = np.where(ll > 0, t, 0.0)
    dist = np.hypot(U - (pu + t * du), V - (pv + t * dv)).min(axis=1)
    return winding, dist


def paint(
    spans: Spans,
    cells: Cells,
    shape: tuple[int, int],
    box: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """Boolean raster of spans and cells, over the whole grid or a box ``(r0, r1, c0, c1)``.

    Spans and cells outside the box are ignored.
    """
    r0, r1, k0, k1 = box if box is not None else (0, shape[0], 0, shape[1])
    h, w = r1 - r0, k1 - k0
    out = np.zeros((h, w), bool)
    if len(spans.row):
        rows = spans.row - r0
        a = np.maximum(spans.c0 - k0, 0)
        b = np.minimum(spans.c1 - k0, w - 1)
        ok = (rows >= 0) & (rows < h) & (a <= b)
        rows, a, b = rows[ok], a[ok], b[ok]
        diff = np.bincount(rows * (w + 1) + a, minlength=h * (w + 1))
        diff -= np.bincount(rows * (w + 1) + b + 1, minlength=h * (w + 1))
        out |= np.cumsum(diff.reshape(h, w + 1)[:, :w], axis=1) > 0
    if len(cells.row):
        rows = cells.row - r0
        cols = cells.col - k0
        ok = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        out[rows[ok], cols[ok]] = True
    return out


class SectionRaster:
    """The rasterised section of many elements, indexed by element (group).

    Built once per cutting plane from the segments in grid coordinates; :meth:`mask` paints
    any subset of elements over the grid or over a box, :meth:`subtract_openings` takes the
    openings out of one host exactly.
    """

    def __init__(self, pu: np.ndarray, pv: np.ndarray, qu: np.ndarray, qv: np.ndarray,
                 group: np.ndarray, num_groups: int, shape: tuple[int, int]):
        self.shape = shape
        self.num_groups = num_groups
        group = np.asarray(group, np.int64)
        o = np.argsort(group, kind="stable")
        self.seg = (pu[o], pv[o], qu[o], qv[o])
        self.seg_group = group[o]
        spans = scanline_spans(pu, pv, qu, qv, group, shape)
        cells = boundary_cells(pu, pv, qu, qv, group, shape)
        o = np.argsort(spans.group, kind="stable")
        self.spans = Spans(*(a[o] for a in spans))
        o = np.argsort(cells.group, kind="stable")
        self.cells = Cells(*(a[o] for a in cells))
        edges = np.arange(num_groups + 1)
        self._g = np.searchsorted(self.seg_group, edges)
        self._s = np.searchsorted(self.spans.group, edges)
        self._c = np.searchsorted(self.cells.group, edges)

    def cut(self, group: int) -> bool:
        """Whether the element has any cell in the grid."""
        return bool(self._s[group + 1] > self._s[group] or self._c[group + 1] > self._c[group])

    def groups_in(self, where: np.ndarray) -> set[int]:
        """The groups with at least one cell (interior or boundary) where ``where`` is True."""
        h, w = self.shape
        cs = np.zeros((h, w + 1), np.int64)
        np.cumsum(where, axis=1, out=cs[:, 1:])
        sp = self.spans
        hit = cs[sp.row, sp.c1 + 1] - cs[sp.row, sp.c0] > 0
        out = set(np.unique(sp.group[hit]).tolist())
        ce = self.cells
        out |= set(np.unique(ce.group[where[ce.row, ce.col]]).tolist())
        return out

    def segments(self, group: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The element's segments ``(pu, pv, qu, qv)`` in grid coordinates."""
        a, b = self._g[group], self._g[group + 1]
        return tuple(x[a:b] for x in self.seg)  # type: ignore[return-value]

    def _take(self, groups: np.ndarray, interior: bool, boundary: bool) -> tuple[Spans, Cells]:
        groups = np.asarray(groups, np.int64)
        idx = (np.concatenate([np.arange(self._s[g], self._s[g + 1]) for g in groups])
               if interior and len(groups) else np.zeros(0, np.int64))
        spans = Spans(*(a[idx] for a in self.spans))
        idx = (np.concatenate([np.arange(self._c[g], self._c[g + 1]) for g in groups])
               if boundary and len(groups) else np.zeros(0, np.int64))
        return spans, Cells(*(a[idx] for a in self.cells))

    def mask(self, groups: np.ndarray, box: tuple[int, int, int, int] | None = None,
             interior: bool = True, boundary: bool = True) -> np.ndarray:
        """Union of the cells of ``groups`` (interior and / or boundary), grid or box."""
        return paint(*self._take(groups, interior, boundary), self.shape, box)

    def box(self, groups: list[int]) -> tuple[int, int, int, int] | None:
        """Bounding box ``(r0, r1, c0, c1)`` (exclusive ends) of elements, None if empty."""
        spans, cells = self._take(np.asarray(groups), True, True)
        if not len(spans.row) and not len(cells.row):
            return None
        rows = np.r_[spans.row, cells.row]
        lo = np.r_[spans.c0, cells.col]
        hi = np.r_[spans.c1, cells.col]
        return int(rows.min()), int(rows.max()) + 1, int(lo.min()), int(hi.max()) + 1

    def subtract_openings(
        self, host: int, openings: list[int], tol: float = 1e-3
    ) -> tuple[tuple[int, int, int, int], np.ndarray, list[np.ndarray]] | None:
        """Section of one host element minus its openings, in the host's bounding box.

        The result is the conservative raster of ``host \\ openings``: cells whose centre lies
        in the host and in no opening, plus the cells of its boundary, which is the part of
        the host's boundary outside every opening and the part of each opening's boundary
        strictly inside the host (the jambs).  Boundary points within ``tol`` cells of an
        opening's boundary count as inside the opening, so a wall face that runs across a
        doorway and coincides with the opening's face up to rounding leaves no line behind.
        The host cells each opening took away are returned so that the caller can class
        them as doorway, window or plain hole.

        Returns:
            ``(box, solid, holes)``: the box ``(r0, r1, c0, c1)``, the bool solid part of the
            host there, and per opening the bool cells removed from the host; None if the
            host has no cell.
        """
        box = self.box([host])
        if box is None:
            return None
        h = np.array([host])
        fill = self.mask(h, box, boundary=False)
        outline = self.mask(h, box, interior=False)
        keep_fill = fill.copy()
        hpu, hpv, hqu, hqv = self.segments(host)
        hu, hv, _ = sample_segments(hpu, hpv, hqu, hqv)
        keep_h = np.ones(len(hu), bool)
        jambs_u, jambs_v = [], []
        touched = []
        for k in openings:
            o = np.array([k])
            o_fill = self.mask(o, box, boundary=False)
            touched.append(o_fill | self.mask(o, box, interior=False))
            keep_fill &= ~o_fill
            opu, opv, oqu, oqv = self.segments(k)
            if len(opu) == 0:
                continue
            wind, dist = winding_and_distance(hu, hv, opu, opv, oqu, oqv)
            keep_h &= (wind == 0) & (dist > tol)
            ou, ov, _ = sample_segments(opu, opv, oqu, oqv, side=-1.0)
            wind, dist = winding_and_distance(ou, ov, hpu, hpv, hqu, hqv)
            inside = (wind != 0) & (dist > tol)
            jambs_u.append(ou[inside])
            jambs_v.append(ov[inside])
        # A jamb point inside another opening is no boundary of the result either.
        ju = np.concatenate(jambs_u) if jambs_u else np.zeros(0)
        jv = np.concatenate(jambs_v) if jambs_v else np.zeros(0)
        if len(ju):
            keep_j = np.ones(len(ju), bool)
            for k in openings:
                opu, opv, oqu, oqv = self.segments(k)
                if len(opu):
                    wind, dist = winding_and_distance(ju, jv, opu, opv, oqu, oqv)
                    keep_j &= (wind == 0) | (dist <= tol)
            ju, jv = ju[keep_j], jv[keep_j]
        pts_u = np.r_[hu[keep_h], ju]
        pts_v = np.r_[hv[keep_h], jv]
        edge = paint(Spans(*(np.zeros(0, np.int64),) * 4),
                     points_to_cells(pts_u, pts_v, np.zeros(len(pts_u), np.int64), self.shape),
                     self.shape, box)
        solid = keep_fill | edge
        host_cells = fill | outline
        return box, solid, [t & host_cells & ~solid for t in touched]
