"""Beam traversal on a grid: how often each cell was seen free and seen occupied.

Every beam is traced cell by cell from the laser to its end (Amanatides & Woo, "A fast voxel
traversal algorithm", 1987): the cells the beam leaves before its end point are *misses*
(seen free), the cell holding the end point is a *hit* (seen occupied).  A beam without a
return (``inf``, or longer than ``max_range``) marks the cells up to ``max_range`` free and
hits nothing.  Everything is counted, so the result does not depend on the order of the
scans; :func:`occupancy_from_counts` turns the counts into log-odds and an occupancy grid.

The traversal is a :func:`jax.lax.scan` over a fixed number of steps (enough for the longest
beam of the chunk, rounded up to a power of two; the beams are sorted by length first)
vectorised over a chunk of beams; the visited cells of a chunk are counted by one
``bincount``.  Grid coordinates are measured from the laser's own cell, so float32 keeps
the steps exact to about 1e-5 cells.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ParameterError
from .defaults import P_HIT, P_MISS

#: Beams per traversal chunk (a chunk's visited cells are held at once: steps x chunk int32).
CHUNK = 4096


def max_steps(max_range_cells: float) -> int:
    """Cells a beam of ``max_range_cells`` can cross: at most ``|dx| L + |dy| L + 2``."""
    return int(math.ceil(max_range_cells * math.sqrt(2.0))) + 2


@functools.partial(jax.jit, static_argnames=("steps", "shape"))
def _chunk_counts(ix0, iy0, fu, fv, dx, dy, length, hit, *, steps: int,
                  shape: tuple[int, int]):
    """Hits and misses of one chunk of beams, flattened to (H * W,) int32 each.

    ``ix0, iy0``: the start cell; ``fu, fv``: the start inside it, in [0, 1); ``dx, dy``:
    unit direction; ``length``: cells to the end point (or to the maximum range); ``hit``:
    the beam ends on an obstacle; beams with ``length < 0`` are padding.
    """
    h, w = shape
    size = h * w
    step_x = jnp.where(dx > 0, 1, -1).astype(jnp.int32)
    step_y = jnp.where(dy > 0, 1, -1).astype(jnp.int32)
    inf = jnp.float32(jnp.inf)
    adx, ady = jnp.abs(dx), jnp.abs(dy)
    t_dx = jnp.where(adx > 0, 1.0 / jnp.where(adx > 0, adx, 1.0), inf)
    t_dy = jnp.where(ady > 0, 1.0 / jnp.where(ady > 0, ady, 1.0), inf)
    t_mx = jnp.where(dx > 0, (1.0 - fu) * t_dx, jnp.where(dx < 0, fu * t_dx, inf))
    t_my = jnp.where(dy > 0, (1.0 - fv) * t_dy, jnp.where(dy < 0, fv * t_dy, inf))
    valid = length >= 0

    def body(carry, _):
        cx, cy, t_in, mx, my = carry
        t_out = jnp.minimum(mx, my)
        # Free: the beam leaves this cell before its end point (hit) / enters it before the
        # maximum range (no return).  The end cell: entered at or before the end, left after.
        free = valid & jnp.where(hit, t_out <= length, t_in < length)
        end = valid & hit & (t_in <= length) & (t_out > length)
        gx, gy = ix0 + cx, iy0 + cy
        inside = (gx >= 0) & (gx < w) & (gy >= 0) & (gy < h)
        cell = gy * w + gx
        miss_idx = jnp.where(free & inside, cell, size)
        hit_idx = jnp.where(end & inside, cell, size)
        go_x = mx < my
        cx = jnp.where(go_x, cx + step_x, cx)
        cy = jnp.where(go_x, cy, cy + step_y)
        mx2 = jnp.where(go_x, mx + t_dx, mx)
        my2 = jnp.where(go_x, my, my + t_dy)
        return (cx, cy, t_out, mx2, my2), (miss_idx, hit_idx)

    zeros = jnp.zeros_like(ix0)
    init = (zeros, zeros, jnp.zeros_like(fu), t_mx, t_my)
    _, (miss_idx, hit_idx) = jax.lax.scan(body, init, None, length=steps)
    misses = jnp.bincount(miss_idx.reshape(-1), length=size + 1)[:size]
    hits = jnp.bincount(hit_idx.reshape(-1), length=size + 1)[:size]
    return hits.astype(jnp.int32), misses.astype(jnp.int32)


def beam_counts(laser_poses: np.ndarray, angles: np.ndarray, ranges: np.ndarray, *,
                origin: tuple[float, float], resolution: float, shape: tuple[int, int],
                max_range: float, chunk: int = CHUNK,
                progress=None) -> tuple[np.ndarray, np.ndarray]:
    """How often each cell of the grid was hit and missed by the beams.

    Args:
        laser_poses: (S, 3) laser poses in the map frame ``[x, y, yaw]``.
        angles: (B,) beam angles in the laser frame, radians.
        ranges: (S, B) metres; ``inf`` (or anything > ``max_range``) = no return.
        origin: ``(x, y)`` of the grid's lower-left corner (the grid is axis-aligned).
        resolution: metres per cell.
        shape: ``(H, W)`` cells.
        max_range: metres a beam without a return is traced free.
        chunk: beams traversed at once.
        progress: optional ``callable(done_beams, total_beams)``.

    Returns:
        ``(hits, misses)``: (H, W) int32 arrays, row 0 = lowest y.
    """
    poses = np.asarray(laser_poses, np.float64).reshape(-1, 3)
    angles = np.asarray(angles, np.float64).reshape(-1)
    r = np.asarray(ranges, np.float64)
    if r.shape != (len(poses), len(angles)):
        raise ParameterError(f"ranges must be (scans, beams) = ({len(poses)}, {len(angles)}), "
                             f"got {r.shape}")
    if not (resolution > 0 and math.isfinite(resolution)):
        raise ParameterError(f"resolution must be > 0 m, got {resolution!r}")
    if not (max_range > 0 and math.isfinite(max_range)):
        raise ParameterError(f"max_range must be a finite number > 0 m, got {max_range!r}")
    h, w = int(shape[0]), int(shape[1])
    heading = poses[:, 2:3] + angles[None, :]
    hit = np.isfinite(r) & (r <= max_range)
    length = np.where(hit, r, max_range) / resolution
    u0 = (poses[:, 0] - origin[0]) / resolution       # float64: the start cell is exact
    v0 = (poses[:, 1] - origin[1]) / resolution
    ix, iy = np.floor(u0), np.floor(v0)
    per_scan = [np.broadcast_to(a[:, None], r.shape) for a in (ix, iy, u0 - ix, v0 - iy)]
    cols = [a.reshape(-1) for a in (*per_scan, np.cos(heading), np.sin(heading), length, hit)]
    total = cols[0].size
    # Short beams first, so that each chunk runs only the steps its longest beam needs (in
    # powers of two, a handful of compiled programs); the counts do not depend on the order.
    order = np.argsort(cols[6], kind="stable")
    cols = [c[order] for c in cols]
    steps_max = max_steps(max_range / resolution)
    hits = np.zeros(h * w, np.int64)
    misses = np.zeros(h * w, np.int64)
    for start in range(0, total, chunk):
        part = [c[start:start + chunk] for c in cols]
        pad = chunk - len(part[0])
        if pad:
            part = [np.concatenate([c, np.full(pad, -1 if i == 6 else 0, c.dtype)])
                    for i, c in enumerate(part)]
        ix0, iy0, fu, fv, dx, dy, ln, ht = part
        need = max_steps(float(ln.max()))
        steps = min(steps_max, 1 << max(int(math.ceil(math.log2(max(need, 1)))), 5))
        ch, cm = _chunk_counts(np.int32(ix0), np.int32(iy0), np.float32(fu), np.float32(fv),
                               np.float32(dx), np.float32(dy), np.float32(ln),
                               np.asarray(ht, bool), steps=steps, shape=(h, w))
        hits += np.asarray(ch)
        misses += np.asarray(cm)
        if progress is not None:
            progress(min(start + chunk, total), total)
    return (hits.reshape(h, w).astype(np.int32), misses.reshape(h, w).astype(np.int32))


def logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def occupancy_from_counts(hits: np.ndarray, misses: np.ndarray, *, p_hit: float = P_HIT,
                          p_miss: float = P_MISS, occupied_thresh: float = 0.65,
                          free_thresh: float = 0.196, min_observations: int = 1) -> np.ndarray:
    """ROS occupancy values (int8: 100 / 0 / -1) from hit and miss counts.

    The cell's log-odds is ``hits * logit(p_hit) + misses * logit(p_miss)`` (a prior of 0.5,
    no clamping, so the order of the observations does not matter); the cell is occupied
    above ``occupied_thresh``, free below ``free_thresh`` (map_server's thresholds) and
    unknown in between or when seen fewer than ``min_observations`` times.
    """
    for name, p in (("p_hit", p_hit), ("p_miss", p_miss), ("occupied_thresh", occupied_thresh),
                    ("free_thresh", free_thresh)):
        if not 0.0 < p < 1.0:
            raise ParameterError(f"{name} must lie in (0, 1), got {p!r}")
    if not p_hit > 0.5 > p_miss:
        raise ParameterError(f"p_hit must be > 0.5 > p_miss, got p_hit={p_hit!r}, "
                             f"p_miss={p_miss!r}")
    if not free_thresh < occupied_thresh:
        raise ParameterError(f"free_thresh ({free_thresh!r}) must be below occupied_thresh "
                             f"({occupied_thresh!r})")
    if min_observations < 1:
        raise ParameterError(f"min_observations must be >= 1, got {min_observations!r}")
    log_odds = hits * logit(p_hit) + misses * logit(p_miss)
    seen = (hits + misses) >= min_observations
    out = np.full(hits.shape, -1, np.int8)
    out[seen & (log_odds > logit(occupied_thresh))] = 100
    out[seen & (log_odds < logit(free_thresh))] = 0
    return out
