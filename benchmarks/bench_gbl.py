"""Graph-based localization: ms per scan of the sliding-window tracker, and one window solve
against scipy's least_squares on the same residuals.

    python benchmarks/bench_gbl.py [--scans 600] [--window 10] [--points 360]

A drive along the coverage walk of the built-in office map (10 cm steps, 2 cm range noise, 5 %
odometry noise) is tracked on the map's PGBM (built first).  Prints the tracker's time per
scan and per node after JIT (correlative refinement included), its JIT time and accuracy,
then one 10-node window problem solved by the JAX LM (after JIT) and by
``scipy.optimize.least_squares`` (numpy residuals, 2-point Jacobian), with the ratio.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _harness import header  # noqa: E402

import ogm2pgbm_jax as og  # noqa: E402
from ogm2pgbm_jax import se2  # noqa: E402
from ogm2pgbm_jax.gbl import GBLConfig, levenberg_marquardt, make_tracker, probability_field, scan_points  # noqa: E402
from ogm2pgbm_jax.align.field import sample  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scans", type=int, default=600)
    ap.add_argument("--window", type=int, default=10)
    ap.add_argument("--points", type=int, default=360)
    args = ap.parse_args()
    header("bench_gbl: built-in office map")
    grid = og.builtin_map()
    pgbm = og.ogm_to_pgbm(grid)
    field = probability_field(pgbm)
    lidar = og.LidarSpec()
    rng = np.random.default_rng(0)
    truth = pgbm.path[: 2 * args.scans: 2]
    ranges = np.asarray(og.cast_rays(grid, truth, lidar.angles, lidar.range_max))
    ranges = np.where(ranges < lidar.range_max, ranges + rng.normal(0, 0.02, ranges.shape), np.inf)
    inc = se2.between(truth[:-1], truth[1:])
    noisy = inc * (1 + rng.normal(0, 0.05, inc.shape)) + rng.normal(0, 0.005, inc.shape)
    odom = [np.zeros(3)]
    for d in noisy:
        odom.append(se2.compose(odom[-1], d))
    odom = jnp.asarray(np.asarray(odom), jnp.float32)
    pts, valid = scan_points(ranges, lidar.angles, lidar.range_min, lidar.range_max, args.points)
    cfg = GBLConfig(window=args.window, points=args.points)
    track = make_tracker(field, cfg)
    a = (jnp.asarray(truth[0] + [0.2, -0.2, 0.1], jnp.float32), jnp.asarray(pts), jnp.asarray(valid), odom)
    t0 = time.perf_counter()
    jax.block_until_ready(track(*a))
    first = time.perf_counter() - t0
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        est, info = jax.block_until_ready(track(*a))
        times.append(time.perf_counter() - t0)
    best = min(times)
    nodes = int(np.asarray(info.node).sum())
    err = np.hypot(*(np.asarray(est)[20:, :2] - truth[20:, :2]).T)
    print(f"tracker   {len(truth)} scans, {nodes} nodes, window {args.window}, {args.points} points: "
          f"{best / len(truth) * 1e3:.2f} ms/scan, {best / nodes * 1e3:.2f} ms/node "
          f"(JIT {first - best:.2f} s) | RMSE {np.sqrt(np.mean(err ** 2)) * 100:.2f} cm")

    # One window problem: the last `window` nodes' scans, poses perturbed, scan factors only
    # plus a weak prior, solved by JAX LM and by scipy.
    from scipy.optimize import least_squares

    K = args.window
    idx = np.flatnonzero(np.asarray(info.node))[-K:]
    P = jnp.asarray(pts[idx])
    V = jnp.asarray(valid[idx])
    x0 = (truth[idx] + rng.normal(0, [0.05, 0.05, 0.02], (K, 3))).ravel()

    def res_j(x):
        poses = x.reshape(K, 3)
        c, s = jnp.cos(poses[:, 2:3]), jnp.sin(poses[:, 2:3])
        xy = jnp.stack([poses[:, 0:1] + c * P[..., 0] - s * P[..., 1],
                        poses[:, 1:2] + s * P[..., 0] + c * P[..., 1]], -1)
        r = jnp.where(V, (1 - sample(field, xy)) / 0.2, 0.0).reshape(-1)
        return jnp.concatenate([r, (x - jnp.asarray(x0)) * 0.1])

    solve = jax.jit(lambda x: levenberg_marquardt(res_j, x, loss="huber", scale=1.0, max_iterations=10))
    jax.block_until_ready(solve(jnp.asarray(x0, jnp.float32)))
    t0 = time.perf_counter()
    for _ in range(20):
        xj, _ = jax.block_until_ready(solve(jnp.asarray(x0, jnp.float32)))
    tj = (time.perf_counter() - t0) / 20
    res_np = lambda x: np.asarray(res_j(jnp.asarray(x, jnp.float32)), np.float64)  # same residuals
    t0 = time.perf_counter()
    ref = least_squares(res_np, x0, loss="huber", f_scale=1.0, max_nfev=10 * (3 * K + 1))
    ts = time.perf_counter() - t0
    from ogm2pgbm_jax.gbl import robust_cost

    cost = lambda x: float(jnp.sum(robust_cost(res_j(jnp.asarray(x, jnp.float32)), "huber", 1.0)))
    print(f"window LM {K} nodes x {args.points} points (generic solver, dense Jacobian): jax "
          f"{tj * 1e3:.2f} ms | scipy least_squares {ts * 1e3:.1f} ms | ratio {ts / tj:.1f}x | "
          f"cost {cost(x0):.1f} -> jax {cost(xj):.1f}, scipy {cost(ref.x):.1f}")


if __name__ == "__main__":
    main()
