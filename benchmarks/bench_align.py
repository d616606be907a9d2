"""Differentiable alignment: the loss + gradient kernel against numpy, and align_maps end to end.

    python benchmarks/bench_align.py [--map MAP.yaml] [--points 6000] [--starts 63]

Default map: the paper's building (../shared/data/maps/ogm2pgbm_office/OGM_empty.yaml), else the
built-in office map.  Prints

* the kernel: loss and gradient of ``--starts`` transforms x ``--points`` points (bilinear
  distance field, Cauchy loss), JAX (jit + vmap) against plain numpy (the same bilinear loss,
  gradient by central differences) on the same input, ns per point and the ratio;
* ``align_maps`` on a copy of the map moved by a random offset (<= 2 m, 30 deg) with furniture
  and noise added: first call (compile included) and a second call, and the error.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _harness import SHARED, header, timed  # noqa: E402
from test_align import moved_copy  # noqa: E402

import ogm2pgbm_jax as og  # noqa: E402
from ogm2pgbm_jax import se2  # noqa: E402
from ogm2pgbm_jax.align import align_maps, distance_target, occupied_points, points_loss  # noqa: E402


def numpy_loss(params, pts, values, origin, res, outside, c=0.2):
    """Plain numpy: transform, bilinear lookup (outside -> constant), Cauchy, mean."""
    x, y, yaw = params[:3]
    cy, sy = math.cos(yaw), math.sin(yaw)
    px = x + cy * pts[:, 0] - sy * pts[:, 1]
    py = y + sy * pts[:, 0] + cy * pts[:, 1]
    co, so = math.cos(origin[2]), math.sin(origin[2])
    u = (co * (px - origin[0]) + so * (py - origin[1])) / res - 0.5
    v = (-so * (px - origin[0]) + co * (py - origin[1])) / res - 0.5
    h, w = values.shape
    u = np.clip(u, -2, w + 1)
    v = np.clip(v, -2, h + 1)
    i, j = np.floor(u).astype(int), np.floor(v).astype(int)
    fx, fy = u - i, v - j

    def at(jj, ii):
        ok = (ii >= 0) & (ii < w) & (jj >= 0) & (jj < h)
        out = np.full(ii.shape, outside)
        out[ok] = values[jj[ok], ii[ok]]
        return out

    d = ((1 - fy) * ((1 - fx) * at(j, i) + fx * at(j, i + 1))
         + fy * ((1 - fx) * at(j + 1, i) + fx * at(j + 1, i + 1)))
    return np.mean(0.5 * c * c * np.log1p((d / c) ** 2))


def numpy_value_and_grad(params, *args, eps=1e-5):
    g = np.zeros(3)
    for k in range(3):
        e = np.zeros(3)
        e[k] = eps
        g[k] = (numpy_loss(params + e, *args) - numpy_loss(params - e, *args)) / (2 * eps)
    return numpy_loss(params, *args), g


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map", type=Path, default=None)
    ap.add_argument("--points", type=int, default=6000)
    ap.add_argument("--starts", type=int, default=63)
    args = ap.parse_args()
    path = args.map or SHARED / "maps" / "ogm2pgbm_office" / "OGM_empty.yaml"
    grid, name = (og.load_map(path), path.name) if path.exists() else (og.builtin_map(), "built-in map")
    header(f"bench_align: {name}, {grid.width} x {grid.height} cells @ {grid.resolution} m")

    rng = np.random.default_rng(0)
    field = distance_target(grid, 2.0)
    pts = occupied_points(grid)
    pts = pts[np.linspace(0, len(pts) - 1, args.points).astype(int)] + rng.normal(0, 0.05, (1, 2))
    params = np.c_[rng.normal(0, 0.3, (args.starts, 2)), rng.normal(0, 0.2, args.starts),
                   np.zeros(args.starts)]
    kernel = jax.jit(jax.vmap(jax.value_and_grad(points_loss), in_axes=(0, None, None, None)))
    pj, wj = jnp.asarray(pts, jnp.float32), jnp.ones(len(pts), jnp.float32)
    first, med, _ = timed(lambda: kernel(jnp.asarray(params, jnp.float32), pj, wj, field), 10)
    n = args.starts * args.points
    values = np.asarray(field.values, np.float64)
    t0 = time.perf_counter()
    for p in params:
        numpy_value_and_grad(p[:3], pts, values, np.asarray(grid.origin), grid.resolution, 2.0)
    np_s = time.perf_counter() - t0
    print(f"loss+grad  {args.starts} x {args.points}: jax {med / n * 1e9:7.2f} ns/point "
          f"(jit {first - med:.2f} s) | numpy {np_s / n * 1e9:8.2f} ns/point | "
          f"ratio {np_s / med:6.1f}x")

    T = np.r_[rng.uniform(-2, 2, 2), math.radians(rng.uniform(-30, 30))]
    source, _ = moved_copy(grid, T, rng)
    for label in ("first call", "second call"):
        t0 = time.perf_counter()
        m = align_maps(source, grid)
        dt = time.perf_counter() - t0
        e = se2.between(T, m.pose)
        print(f"align_maps {label:<11} {dt:6.2f} s | {len(m.result.starts)} starts | error "
              f"{math.hypot(*e[:2]) * 100:.2f} cm, {abs(math.degrees(e[2])):.3f} deg")


if __name__ == "__main__":
    main()
