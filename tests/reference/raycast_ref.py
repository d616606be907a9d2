"""Plain numpy reference for ray casting: exact grid traversal (Amanatides & Woo 1987).

Float64, vectorised over rays, one cell per step.  Written independently of the JAX kernel
(no clearance field, no jumps): the ray visits every cell it passes through, in order, and
stops at the first cell for which ``stop`` is true.  A ray through a corner point steps in y.
"""

from __future__ import annotations

import numpy as np


def world_to_grid_ref(xy, origin, resolution):
    """Independent re-derivation of the map transform (rotation by -yaw, then scale)."""
    x0, y0, yaw = origin
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = xy[..., 0] - x0, xy[..., 1] - y0
    return (c * dx + s * dy) / resolution, (-s * dx + c * dy) / resolution


def traverse(stop, u0, v0, theta, max_cells, shrink=1e-3):
    """Distance in cells from (u0, v0) along theta to the first stopping cell, else inf.

    Args:
        stop: (H, W) bool, True where rays stop.
        u0, v0, theta: (N,) ray origins in grid coordinates and directions in the grid frame.
        max_cells: float, rays end there.
        shrink: cells; see Returns.

    Returns:
        ``(strict, robust)``, each (N,): ``strict`` is the entry distance of the first
        stopping cell the ray touches; ``robust`` is where the ray enters the first stopping
        cell *shrunk by* ``shrink`` on every side.  A float32 caster sees the ray displaced by
        float rounding (~1e-5 cells), so it may disagree with ``strict`` where a ray only grazes
        a cell; but it must never report a range beyond ``robust``: that would mean passing
        through the inside of an obstacle cell.
    """
    h, w = stop.shape
    u0 = np.asarray(u0, np.float64)
    v0 = np.asarray(v0, np.float64)
    dx, dy = np.cos(theta), np.sin(theta)
    n = u0.shape[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_dx = np.where(dx != 0, 1.0 / dx, np.inf)
        inv_dy = np.where(dy != 0, 1.0 / dy, np.inf)
        # Entry into / exit from the rectangle [0, w] x [0, h].
        tx1, tx2 = (0 - u0) * inv_dx, (w - u0) * inv_dx
        ty1, ty2 = (0 - v0) * inv_dy, (h - v0) * inv_dy
        tx1 = np.where(dx == 0, np.where((u0 >= 0) & (u0 < w), -np.inf, np.inf), tx1)
        tx2 = np.where(dx == 0, np.where((u0 >= 0) & (u0 < w), np.inf, -np.inf), tx2)
        ty1 = np.where(dy == 0, np.where((v0 >= 0) & (v0 < h), -np.inf, np.inf), ty1)
        ty2 = np.where(dy == 0, np.where((v0 >= 0) & (v0 < h), np.inf, -np.inf), ty2)
    t_in = np.maximum(np.minimum(tx1, tx2), np.minimum(ty1, ty2))
    t_out = np.minimum(np.maximum(tx1, tx2), np.maximum(ty1, ty2))
    t = np.maximum(t_in, 0.0)
    t_end = np.minimum(t_out, max_cells)
    strict = np.full(n, np.inf)
    robust = np.full(n, np.inf)
    # Entering through the right/top edge, floor lands one past the grid: the clip puts the
    # ray into the last column/row, the cell it enters.
    ix = np.clip(np.floor(u0 + t * dx), 0, w - 1).astype(np.int64)
    iy = np.clip(np.floor(v0 + t * dy), 0, h - 1).astype(np.int64)
    sx = np.where(dx > 0, 1, -1)
    sy = np.where(dy > 0, 1, -1)
    idx = np.nonzero(t <= t_end)[0]
    while idx.size:
        bx = ix[idx] + (sx[idx] > 0)
        by = iy[idx] + (sy[idx] > 0)
        with np.errstate(invalid="ignore"):
            tx = np.where(dx[idx] != 0, (bx - u0[idx]) * inv_dx[idx], np.inf)
            ty = np.where(dy[idx] != 0, (by - v0[idx]) * inv_dy[idx], np.inf)
        t_next = np.minimum(tx, ty)
        hit = stop[iy[idx], ix[idx]]
        first = hit & ~np.isfinite(strict[idx])
        strict[idx[first]] = t[idx[first]]
        # Slab test of the ray against the cell shrunk by `shrink`.
        with np.errstate(invalid="ignore"):
            xa = (ix[idx] + shrink - u0[idx]) * inv_dx[idx]
            xb = (ix[idx] + 1 - shrink - u0[idx]) * inv_dx[idx]
            ya = (iy[idx] + shrink - v0[idx]) * inv_dy[idx]
            yb = (iy[idx] + 1 - shrink - v0[idx]) * inv_dy[idx]
            inside_x = (u0[idx] > ix[idx] + shrink) & (u0[idx] < ix[idx] + 1 - shrink)
            inside_y = (v0[idx] > iy[idx] + shrink) & (v0[idx] < iy[idx] + 1 - shrink)
            lo_x = np.where(dx[idx] == 0, np.where(inside_x, -np.inf, np.inf), np.minimum(xa, xb))
            hi_x = np.where(dx[idx] == 0, np.where(inside_x, np.inf, -np.inf), np.maximum(xa, xb))
            lo_y = np.where(dy[idx] == 0, np.where(inside_y, -np.inf, np.inf), np.minimum(ya, yb))
            hi_y = np.where(dy[idx] == 0, np.where(inside_y, np.inf, -np.inf), np.maximum(ya, yb))
        s_in = np.maximum(np.maximum(lo_x, lo_y), t[idx])
        s_out = np.minimum(np.minimum(hi_x, hi_y), t_end[idx])
        solid = hit & (s_out > s_in)
        robust[idx[solid]] = s_in[solid]
        keep = ~solid
        idx, tx, ty, t_next = idx[keep], tx[keep], ty[keep], t_next[keep]
        step_x = tx < ty
        t[idx] = t_next
        ix[idx] += np.where(step_x, sx[idx], 0)
        iy[idx] += np.where(step_x, 0, sy[idx])
        inside = (ix[idx] >= 0) & (ix[idx] < w) & (iy[idx] >= 0) & (iy[idx] < h)
        inside &= t[idx] <= t_end[idx]
        idx = idx[inside]
    return strict, robust


def cast_rays_ref(data, resolution, origin, poses, angles, max_range, unknown="pass"):
    """Reference ranges ``(strict, robust)``, each (P, B) in metres (see :func:`traverse`)."""
    data = np.asarray(data)
    stop = data == 100
    if unknown == "stop":
        stop = stop | (data != 0)
    poses = np.asarray(poses, np.float64).reshape(-1, 3)
    angles = np.asarray(angles, np.float64)
    u, v = world_to_grid_ref(poses[:, :2], origin, resolution)
    theta = (poses[:, 2] - origin[2])[:, None] + angles[None, :]
    p, b = theta.shape
    uu = np.repeat(u, b)
    vv = np.repeat(v, b)
    out = []
    for t in traverse(stop, uu, vv, theta.reshape(-1), max_range / resolution):
        r = np.where(np.isfinite(t), t * resolution, max_range)
        out.append(np.minimum(r, max_range).reshape(p, b))
    return tuple(out)
