"""An independent numpy beam traversal for the mapping kernel: sort a beam's grid-line
crossings and take one cell per piece between them (at the piece's midpoint), where the
kernel steps cell by cell (Amanatides & Woo).  Used by tests/test_mapping.py and
benchmarks/bench_mapping.py."""

from __future__ import annotations

import math

import numpy as np


# --------------------------------------------------------------------------------------
def _crossings(u0, du, length):
    """Parameters t in (0, length] where the beam u0 + t du crosses an integer line."""
    if du == 0:
        return np.zeros(0)
    end = u0 + length * du
    if du > 0:
        ks = np.arange(math.floor(u0) + 1, math.floor(end) + 1)
    else:
        ks = np.arange(math.ceil(u0) - 1, math.ceil(end) - 1, -1)
    return (ks - u0) / du


def reference_beam(u0, v0, du, dv, length, hit):
    """``(free cells, end cell or None, ambiguous)`` of one beam in grid units, exactly:
    the pieces of the beam between crossings, each cell taken at its piece's midpoint.
    ``ambiguous``: the beam passes within 1e-3 cells of a grid corner, or its start or end
    lies within 1e-3 cells of a cell edge (float32 and float64 may then disagree)."""
    ts = np.sort(np.concatenate([_crossings(u0, du, length), _crossings(v0, dv, length)]))
    bounds = np.concatenate([[0.0], ts, [length]])
    ambiguous = bool(np.any(np.diff(bounds) < 1e-3))
    for p in (u0, v0, u0 + length * du, v0 + length * dv):
        ambiguous |= abs(p - round(p)) < 1e-3
    mids = 0.5 * (bounds[:-1] + bounds[1:])
    cells = [(math.floor(v0 + t * dv), math.floor(u0 + t * du)) for t in mids]
    if hit:
        end = (math.floor(v0 + length * dv), math.floor(u0 + length * du))
        return cells[:-1], end, ambiguous
    return cells, None, ambiguous


def reference_counts(poses, angles, ranges, origin, res, shape, max_range):
    h, w = shape
    hits = np.zeros(shape, np.int64)
    misses = np.zeros(shape, np.int64)
    keep = np.ones(ranges.shape, bool)
    for s, (x, y, th) in enumerate(poses):
        for b, a in enumerate(angles):
            r = ranges[s, b]
            hit = bool(np.isfinite(r) and r <= max_range)
            length = (r if hit else max_range) / res
            free, end, amb = reference_beam((x - origin[0]) / res, (y - origin[1]) / res,
                                            math.cos(th + a), math.sin(th + a), length, hit)
            if amb:
                keep[s, b] = False
                continue
            for rr, cc in free:
                if 0 <= rr < h and 0 <= cc < w:
                    misses[rr, cc] += 1
            if end is not None and 0 <= end[0] < h and 0 <= end[1] < w:
                hits[end] += 1
    return hits, misses, keep
