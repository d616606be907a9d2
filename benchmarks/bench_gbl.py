"""Graph-based localization: ms per scan of the sliding-window tracker, and one window solve
against scipy's least_squares on the same residuals.

    python benchmarks/bench_gbl.py [--scans 600] [--window 10] [--points 360] [--starts 30]
                                   [--sequence SEQDIR | --no-sequence]

A drive along the coverage walk of the built-in office map (10 cm steps, 2 cm range noise, 5 %
odometry noise) is tracked on the map's PGBM (built first).  Prints the tracker's time per
scan and per node after JIT (correlative refinement included), its JIT time and accuracy,
then one 10-node window problem solved by the JAX LM (after JIT) and by
``scipy.optimize.least_squares`` (numpy residuals, 2-point Jacobian), with the ratio.

Then the batched tracker (:func:`~ogm2pgbm_jax.gbl.make_batch_tracker`, what ``run_gbl``
runs, local map and correlative refinement included) on the same drive: ms per node for one
start and for ``--starts`` starts, without and with the free-space check (the map's grid
given); one correlative search against a plain numpy version of it (same candidates, same
bilinear sampling), with the ratio; the free-space check's factor on one window against a
numpy version (each beam marched in quarter-cell steps); and a 120 s simulated sequence of
the paper's office (``--sequence`` or simulated when ../shared/data is there) tracked by
``run_gbl`` from one start, wall time with compilation.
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
from _harness import header

import ogm2pgbm_jax as og
from ogm2pgbm_jax import se2
from ogm2pgbm_jax.maps.field import sample
from ogm2pgbm_jax.gbl import (
    GBLConfig,
    levenberg_marquardt,
    make_tracker,
    probability_field,
    scan_points,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scans", type=int, default=600)
    ap.add_argument("--window", type=int, default=10)
    ap.add_argument("--points", type=int, default=360)
    ap.add_argument("--starts", type=int, default=30)
    ap.add_argument("--sequence", default=None, help="sequence directory for the 120 s run")
    ap.add_argument("--no-sequence", action="store_true", help="skip the 120 s run")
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

    batched(args, field, truth, pts, valid, odom, cfg)
    batched(args, field, truth, pts, valid, odom, cfg, grid)
    free_space(grid, field, truth, pts, valid, cfg)


def free_space(grid, field, truth, pts, valid, cfg) -> None:
    """The free-space check's factor of one window (6 nodes x 360 beams) in JAX, and in
    numpy (each beam marched in quarter-cell steps over the occupied cells)."""
    from ogm2pgbm_jax.gbl.config import split_config
    from ogm2pgbm_jax.gbl.matching import build_matching, prepare_maps

    kernel, params = split_config(cfg)
    factor = build_matching(prepare_maps(field, cfg, grid=grid), kernel, params).free_space_factor
    idx = np.arange(100, 106)
    poses = np.asarray(truth[idx], np.float32) + np.float32([0.3, -0.2, 0.05])
    p_, v_ = np.asarray(pts[idx]), np.asarray(valid[idx])
    f = jax.jit(factor)
    args = (jnp.asarray(poses), jnp.asarray(p_), jnp.asarray(v_))
    got = float(jax.block_until_ready(f(*args)))
    tj = min(timeit(lambda: jax.block_until_ready(f(*args))) for _ in range(3))

    def numpy_factor():
        occ, res = grid.occupied, grid.resolution
        ox, oy = grid.origin[0], grid.origin[1]
        through = 0
        for q, pp, vv in zip(poses.astype(np.float64), p_, v_):
            for (x, y), ok in zip(pp, vv):
                if not ok:
                    continue
                r = math.hypot(x, y)
                a = q[2] + math.atan2(y, x)
                s = np.arange(0.0, max(r - cfg.free_space_tol, 0.0), res / 4)
                c = ((q[0] + s * math.cos(a) - ox) / res).astype(int)
                w = ((q[1] + s * math.sin(a) - oy) / res).astype(int)
                inside = (c >= 0) & (w >= 0) & (c < occ.shape[1]) & (w < occ.shape[0])
                through += bool(occ[w[inside], c[inside]].any())
        return max(1.0 - cfg.free_space * through / v_.sum(), 0.0)

    t0 = time.perf_counter()
    ref = numpy_factor()
    tn = time.perf_counter() - t0
    print(f"free space {len(idx)} nodes x {p_.shape[1]} beams: jax {tj * 1e3:.3f} ms | numpy "
          f"{tn * 1e3:.1f} ms | ratio {tn / tj:.0f}x | factor jax {got:.3f}, numpy {ref:.3f}")


def timeit(fn, n: int = 20) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def batched(args, field, truth, pts, valid, odom, cfg, grid=None) -> None:
    from ogm2pgbm_jax.gbl import make_batch_tracker, node_schedule

    sched = node_schedule(np.asarray(odom), cfg)
    P, V, O = jnp.asarray(pts[sched]), jnp.asarray(valid[sched]), jnp.asarray(np.asarray(odom)[sched])
    track = make_batch_tracker(field, cfg, grid=grid)
    for s in (1, args.starts):
        init = jnp.asarray(np.tile(truth[0] + [0.2, -0.2, 0.1], (s, 1)), jnp.float32)
        t0 = time.perf_counter()
        jax.block_until_ready(track(init, P, V, O))
        first = time.perf_counter() - t0
        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            est, _, _ = jax.block_until_ready(track(init, P, V, O))
            times.append(time.perf_counter() - t0)
        best = min(times)
        err = np.hypot(*(np.asarray(est)[0, 10:, :2] - truth[sched][10:, :2]).T)
        print(f"batched   {s} start(s), {len(sched)} nodes, window {cfg.window}, {cfg.points} points, "
              f"local map {cfg.local_map}, free-space check {grid is not None}: "
              f"{best / len(sched) / s * 1e3:.2f} ms/node/start "
              f"({best / len(sched) * 1e3:.2f} ms/node for all) (JIT {first - best:.1f} s) | "
              f"RMSE {np.sqrt(np.mean(err ** 2)) * 100:.2f} cm")

    if grid is not None:
        return
    # One correlative search (the real-time matcher's coarse level: every candidate, all
    # points, max-filtered map) in JAX and in numpy.
    from ogm2pgbm_jax.gbl.config import split_config
    from ogm2pgbm_jax.gbl.matching import build_matching, prepare_maps

    kernel, params = split_config(cfg)
    maps = prepare_maps(field, cfg)
    cands = np.asarray(params.csm_offsets)
    maxed = np.asarray(maps.csm.values)
    pred = jnp.asarray(truth[100] + [0.05, -0.03, 0.02], jnp.float32)
    p0, v0 = jnp.asarray(pts[100]), jnp.asarray(valid[100])

    def jax_scores(maps, params, pred, p, v):
        m = build_matching(maps, kernel, params)
        poses = se2.compose(pred[None], params.csm_offsets)
        return jax.vmap(lambda q: m.score(maps.csm, q, p, v))(poses)

    js = jax.jit(jax_scores)
    jax.block_until_ready(js(maps, params, pred, p0, v0))
    t0 = time.perf_counter()
    for _ in range(20):
        sj = jax.block_until_ready(js(maps, params, pred, p0, v0))
    tj = (time.perf_counter() - t0) / 20
    vals = maxed.astype(np.float64)
    ox, oy, res = float(field.origin[0]), float(field.origin[1]), float(field.resolution)
    h, w = vals.shape

    def np_scores():
        poses = se2.compose(np.asarray(pred, np.float64)[None], cands.astype(np.float64))
        p, v = np.asarray(p0, np.float64), np.asarray(v0)
        c, s_ = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
        x = poses[:, 0:1] + c * p[:, 0] - s_ * p[:, 1]
        y = poses[:, 1:2] + s_ * p[:, 0] + c * p[:, 1]
        u = np.clip((x - ox) / res - 0.5, -2, w + 1)
        q = np.clip((y - oy) / res - 0.5, -2, h + 1)
        i0, j0 = np.floor(u).astype(int), np.floor(q).astype(int)
        fx, fy = u - i0, q - j0

        def at(j, i):
            inside = (i >= 0) & (i < w) & (j >= 0) & (j < h)
            return np.where(inside, vals[np.clip(j, 0, h - 1), np.clip(i, 0, w - 1)], float(field.outside))

        val = ((1 - fy) * ((1 - fx) * at(j0, i0) + fx * at(j0, i0 + 1))
               + fy * ((1 - fx) * at(j0 + 1, i0) + fx * at(j0 + 1, i0 + 1)))
        return np.sum(np.where(v, val, 0), 1) / max(v.sum(), 1)

    t0 = time.perf_counter()
    for _ in range(5):
        sn = np_scores()
    tn = (time.perf_counter() - t0) / 5
    print(f"correlative search {len(cands)} candidates x {args.points} points: jax {tj * 1e3:.2f} ms | "
          f"numpy {tn * 1e3:.1f} ms | ratio {tn / tj:.1f}x | max |diff| "
          f"{np.abs(np.asarray(sj) - sn).max():.1e}")

    if args.no_sequence:
        return
    seq = None
    if args.sequence:
        from ogm2pgbm_jax.sim import load_sequence

        seq = load_sequence(args.sequence)
    else:
        office = Path(__file__).resolve().parents[2] / "shared" / "data" / "maps" / "ogm2pgbm_office" / "OGM_empty.yaml"
        if not office.exists():
            print("120 s sequence: skipped (no ../shared/data; give --sequence SEQDIR)")
            return
        from ogm2pgbm_jax.sim import SimConfig, simulate

        seq = simulate(og.load_map(office), SimConfig(world="empty", duration=120.0, seed=0)).sequence
    from ogm2pgbm_jax.gbl import run_gbl

    meta = seq.metadata.get("map") if hasattr(seq, "metadata") else None
    office_map = Path(__file__).resolve().parents[2] / "shared" / "data" / "maps" / "ogm2pgbm_office" / "OGM_empty.yaml"
    grid = og.load_map(office_map if office_map.exists() else meta)
    pgbm = og.ogm_to_pgbm(grid)
    res = run_gbl(jax.random.key(0), pgbm, seq, num_starts=1, grid=grid)
    s = res.metrics()["summary"]
    print(f"run_gbl   {seq.name}: {seq.duration:.0f} s, {len(res.stamps)} scans, "
          f"{int(res.info.node.sum())} nodes, 1 start: {res.wall_s:.1f} s wall (compilation "
          f"included) | RMSE {s['trans_rmse_m']['median'] * 100:.2f} cm")


if __name__ == "__main__":
    main()
