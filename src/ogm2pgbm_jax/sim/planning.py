"""Global planning for the simulated robot and humans: inflated costmap, shortest paths,
visiting order, smoothing and a velocity profile.

* **Costmap** (nav2's inflation layer): a cell is lethal when the disc of the robot's radius
  around some point of the cell could touch a non-free cell; otherwise it costs
  ``1 + weight * exp(-(clearance - radius) / decay)``, so paths keep to the middle of
  passages.
* **Shortest paths**: Dijkstra on the 8-connected grid with geometric step costs
  (``skimage.graph.MCP_Geometric``: a step costs its length times the mean of the two cell
  costs), the NavFn planner's model.
* **Order of the goals**: nearest neighbour from the start, improved by 2-opt, on the matrix
  of path costs (an open tour).
* **Smoothing**: the cell path is resampled every ``spacing`` metres and smoothed with a
  Gaussian of ``sigma`` metres (end points held); a smoothed point that loses the required
  clearance falls back to the unsmoothed path there, with the smoothing shrunk step by step.
* **Velocity profile**: ``v(s) <= min(v_max, sqrt(a_lat / kappa(s)))``, zero at both ends,
  with ``|dv^2/ds| <= 2 a_max`` forward and backward (closed form with running minima).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..maps.grid import OccupancyGrid


def lethal_clearance(radius: float, resolution: float) -> float:
    """Smallest centre-to-centre clearance (m) of a cell at which a disc of ``radius``
    around *any point of the cell* cannot touch a non-free cell: the point is up to half a
    diagonal from the cell's centre and the other cell's square reaches half a diagonal
    beyond its centre.  Every point of a path through such cells is then safe."""
    return radius + resolution * np.sqrt(2.0)


def inflated_cost(clearance: np.ndarray, resolution: float, radius: float,
                  weight: float = 4.0, decay: float = 0.25) -> np.ndarray:
    """(H, W) float64 cost per cell; ``inf`` where a disc of ``radius`` would collide.

    Args:
        clearance: (H, W) metres from each free cell centre to the nearest non-free cell
            centre (0 elsewhere), see :func:`~.rooms.free_clearance`.
        radius: metres, the footprint to keep free.
        weight, decay: inflation cost ``weight * exp(-(clearance - radius) / decay)``.
    """
    need = lethal_clearance(radius, resolution)
    cost = 1.0 + weight * np.exp(-(clearance.astype(np.float64) - need) / decay)
    return np.where(clearance >= need, cost, np.inf)


def nearest_passable(cost: np.ndarray, cell: tuple[int, int], max_cells: int
                     ) -> tuple[int, int] | None:
    """The cell nearest to ``cell`` (Euclidean, ties in raster order) whose cost is finite,
    within ``max_cells``; None if there is none.  Doors whose centre is too tight for a
    footprint are reached at the closest place that is not."""
    r, c = int(cell[0]), int(cell[1])
    h, w = cost.shape
    r0, r1, c0, c1 = max(r - max_cells, 0), min(r + max_cells + 1, h), max(c - max_cells, 0), \
        min(c + max_cells + 1, w)
    rr, cc = np.nonzero(np.isfinite(cost[r0:r1, c0:c1]))
    if not len(rr):
        return None
    d2 = (rr + r0 - r) ** 2 + (cc + c0 - c) ** 2
    i = int(np.argmin(d2))
    if d2[i] > max_cells ** 2:
        return None
    return int(rr[i] + r0), int(cc[i] + c0)


class Planner:
    """Shortest paths on one costmap (Dijkstra from a source cell, reused for many goals)."""

    def __init__(self, cost: np.ndarray) -> None:
        from skimage.graph import MCP_Geometric

        self.cost = cost
        self._mcp_class = MCP_Geometric

    def from_source(self, source: tuple[int, int], targets: list[tuple[int, int]] | None = None,
                    first_only: bool = False):
        """Dijkstra from ``source``; stops when the targets are reached (the first one if
        ``first_only``).  Returns ``(cumulative cost (H, W), traceback function)``."""
        mcp = self._mcp_class(self.cost, fully_connected=True)
        ends = [tuple(int(v) for v in t) for t in targets] if targets else None
        cum, _ = mcp.find_costs([tuple(int(v) for v in source)], ends,
                                find_all_ends=not first_only)
        return cum, lambda end: np.asarray(mcp.traceback(tuple(int(v) for v in end)), np.int64)


def tour_order(dist: np.ndarray, start: int = 0) -> list[int]:
    """An open tour from ``start`` through every node of the (R, R) cost matrix: nearest
    neighbour, then 2-opt moves (segment reversals) while they shorten it."""
    n = len(dist)
    order = [start]
    left = set(range(n)) - {start}
    while left:
        cur = order[-1]
        nxt = min(left, key=lambda j: (dist[cur, j], j))
        order.append(nxt)
        left.remove(nxt)

    def length(o: list[int]) -> float:
        return float(sum(dist[a, b] for a, b in zip(o[:-1], o[1:])))

    best = length(order)
    improved = True
    while improved:
        improved = False
        for i in range(1, n - 1):
            for j in range(i + 1, n):
                cand = order[:i] + order[i:j + 1][::-1] + order[j + 1:]
                c = length(cand)
                if c < best - 1e-9:
                    order, best, improved = cand, c, True
    return order


def resample(xy: np.ndarray, spacing: float) -> np.ndarray:
    """A polyline (N, 2) resampled at equal arc-length steps of about ``spacing`` metres
    (both end points kept)."""
    xy = np.asarray(xy, np.float64)
    seg = np.hypot(*np.diff(xy, axis=0).T)
    keep = np.concatenate([[True], seg > 1e-12])
    xy = xy[keep]
    if len(xy) < 2:
        return xy.copy()
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    n = max(int(np.ceil(s[-1] / spacing)), 1)
    q = np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(q, s, xy[:, 0]), np.interp(q, s, xy[:, 1])], axis=1)


def _gaussian_smooth(xy: np.ndarray, sigma_samples: float) -> np.ndarray:
    """Gaussian smoothing with odd (point-reflected) extension: the end points stay put."""
    if sigma_samples < 0.5 or len(xy) < 3:
        return xy.copy()
    half = int(np.ceil(3 * sigma_samples))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma_samples) ** 2)
    k /= k.sum()
    pad = min(half, len(xy) - 1)
    head = 2 * xy[0] - xy[1:pad + 1][::-1]
    tail = 2 * xy[-1] - xy[-pad - 1:-1][::-1]
    ext = np.concatenate([head, xy, tail])
    if pad < half:  # very short path: extend the reflections by repeating their ends
        ext = np.concatenate([np.repeat(ext[:1], half - pad, 0), ext,
                              np.repeat(ext[-1:], half - pad, 0)])
    out = np.stack([np.convolve(ext[:, i], k, mode="valid") for i in range(2)], axis=1)
    return out


def smooth_path(xy: np.ndarray, ok, spacing: float = 0.02, sigma: float = 0.4) -> np.ndarray:
    """Resample a path every ``spacing`` m and smooth it (module docstring).

    Args:
        xy: (N, 2) map-frame polyline (the cell path).
        ok: function (K, 2) -> (K,) bool, whether a point keeps the required clearance.
        spacing: metres between output points.
        sigma: metres, the Gaussian's standard deviation along the path.

    Returns:
        (M, 2) points ``spacing`` apart (approximately: equal steps over the smoothed length).
    """
    raw = resample(xy, spacing)
    if len(raw) < 3:
        return raw
    out = raw
    for s in (sigma, sigma / 2, sigma / 4, sigma / 8):
        cand = _gaussian_smooth(raw, s / spacing)
        good = ok(cand)
        # Keep the unsmoothed path (and a margin around it) where the smoothing cuts a corner
        # too close, so the switch between the two stays gentle.
        bad = ~good
        if bad.any():
            grow = max(int(round(s / spacing)), 1)
            kernel = np.ones(2 * grow + 1)
            # ("full" then cut: "same" returns the kernel's length for short paths)
            bad = np.convolve(bad.astype(float), kernel, mode="full")[grow:grow + len(bad)] > 0
            cand = np.where(bad[:, None], out, cand)
        if ok(cand).all():
            out = cand
            break
    # Round off the corners left where the smoothing had to fall back on the cell path.
    final = _gaussian_smooth(out, min(0.05, sigma / 4) / spacing)
    if ok(final).all():
        out = final
    out = resample(out, spacing)
    return out if ok(out).all() else resample(raw, spacing)


def speed_profile(xy: np.ndarray, v_max: float, a_max: float, a_lat: float,
                  window: int = 5) -> np.ndarray:
    """Speed limit (N,) at each point of a path sampled at equal steps: curvature limited,
    0 at both ends, acceleration-limited forward and backward."""
    n = len(xy)
    if n < 2:
        return np.zeros(n)
    ds = float(np.mean(np.hypot(*np.diff(xy, axis=0).T)))
    if not ds > 0:   # a path of one point repeated: nowhere to go
        return np.zeros(n)
    # Heading change over +-window samples -> curvature.
    k = min(window, max((n - 1) // 2, 1))
    i0 = np.clip(np.arange(n) - k, 0, n - 1)
    i1 = np.clip(np.arange(n) + k, 0, n - 1)
    d_prev = xy - xy[i0]
    d_next = xy[i1] - xy
    a_prev = np.arctan2(d_prev[:, 1], d_prev[:, 0])
    a_next = np.arctan2(d_next[:, 1], d_next[:, 0])
    turn = np.abs((a_next - a_prev + np.pi) % (2 * np.pi) - np.pi)
    arc = np.maximum((i1 - i0) * ds, ds)
    kappa = turn / arc
    cap = np.where(kappa > 1e-9, np.sqrt(a_lat / np.maximum(kappa, 1e-9)), v_max)
    w = np.minimum(cap, v_max) ** 2
    w[0] = w[-1] = 0.0
    step = 2.0 * a_max * ds * np.arange(n)
    w = np.minimum(w, np.minimum.accumulate(w - step) + step)          # forward: accelerate
    wr = w[::-1]
    wr = np.minimum(wr, np.minimum.accumulate(wr - step) + step)       # backward: brake
    return np.sqrt(np.maximum(wr[::-1], 0.0))


@dataclass(frozen=True)
class PathSet:
    """Smoothed paths between consecutive goals of a tour.

    Attributes:
        order: room ids in visiting order (the first is the start room).
        segments: one (N_i, 2) path per leg ``order[i] -> order[i + 1]``.
    """

    order: list[int]
    segments: list[np.ndarray]


def cell_path_xy(grid: OccupancyGrid, cells: np.ndarray) -> np.ndarray:
    return grid.cell_centers(cells[:, 0], cells[:, 1])


def clearance_checker(grid: OccupancyGrid, clearance: np.ndarray, need: float):
    """Function (K, 2) map points -> bool: the point's cell has clearance >= ``need``."""

    def ok(xy: np.ndarray) -> np.ndarray:
        rows, cols = grid.world_to_cell(xy)
        inside = (rows >= 0) & (rows < grid.height) & (cols >= 0) & (cols < grid.width)
        out = np.zeros(rows.shape, bool)
        out[inside] = clearance[rows[inside], cols[inside]] >= need
        return out

    return ok


def check_positive(name: str, value: float) -> float:
    if not (isinstance(value, (int, float, np.floating, np.integer)) and value > 0
            and np.isfinite(value)):
        raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)
