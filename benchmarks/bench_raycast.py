"""Ray casting: ns per ray of the JAX kernel and of the numpy exact-traversal reference.

    python benchmarks/bench_raycast.py [--map MAP.yaml] [--rays 1000000] [--max-range 10]
                                       [--cpu-devices N]

Default map: the Willow Garage map in ../shared/data/maps, else the built-in office map.
Three query sets of about ``--rays`` rays each:
  random-scan  random poses in free space, each with a full circle of beams (random yaw);
  random-rays  every ray its own random pose and direction (one beam per pose);
  grid-scan    a regular grid of poses over the free space, a full circle of beams each.

Two JAX rows per query set: ``jax-1dev``, one ``cast_rays`` call on one device (XLA's own
threads), and ``jax-Ndev``, ``cast_rays_sharded`` with the poses split over N JAX CPU
devices, one per core (``--cpu-devices``, default the number of cores; the ratio column
compares this row with numpy).  Both give the same ranges bit for bit.

RangeLibc rows (``RL-rm``: ray marching, ``RL-pcddt``: pruned CDDT with 112 angle bins), when
the ``pyrangelibc-danieldugas`` package is installed: the same rays on one thread, their
share within one cell of the exact traversal, and our sharded row's time per core (its ns
per ray times the devices) over theirs.

Times are the minimum over ``--repeats`` calls (the machine is shared: the minimum is the
least disturbed figure); cpu_ns is the process CPU time per ray (both XLA threads), which
varies less with the load; the load average is printed at start and end.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

if __name__ == "__main__":  # one JAX CPU device per core, before JAX starts its backend
    _argv = sys.argv[1:]
    _n = _argv[_argv.index("--cpu-devices") + 1] if "--cpu-devices" in _argv else os.cpu_count()
    jax.config.update("jax_num_cpu_devices", int(_n))

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _harness import SHARED, header, timed_numpy  # noqa: E402
from reference.raycast_ref import cast_rays_ref  # noqa: E402

import ogm2pgbm_jax as og  # noqa: E402


def query_sets(grid: og.OccupancyGrid, num_rays: int, rng: np.random.Generator):
    free = np.argwhere(grid.free)
    beams = 1000
    num_poses = max(num_rays // beams, 1)

    def random_poses(n: int) -> np.ndarray:
        cells = free[rng.integers(0, len(free), n)]
        xy = grid.cell_centers(cells[:, 0], cells[:, 1])
        xy += rng.uniform(-0.5, 0.5, (n, 2)) * grid.resolution
        return np.c_[xy, rng.uniform(-np.pi, np.pi, n)]

    circle = np.linspace(-np.pi, np.pi, beams, endpoint=False)
    stride = max(int(np.sqrt(len(free) / num_poses)), 1)
    grid_cells = free[(free[:, 0] % stride == 0) & (free[:, 1] % stride == 0)][:num_poses]
    grid_poses = np.c_[grid.cell_centers(grid_cells[:, 0], grid_cells[:, 1]), np.zeros(len(grid_cells))]
    return {
        "random-scan": (random_poses(num_poses), circle),
        "random-rays": (random_poses(num_poses * beams), np.zeros(1)),
        "grid-scan": (grid_poses, circle),
    }


THETA_DISC = 112   # RangeLibc's CDDT angle bins, as in its particle filter's settings
_PEERS: dict = {}


def rangelibc_casters(grid: og.OccupancyGrid, max_range: float):
    """RangeLibc's ray marching (RM) and pruned compressed directional distance transform
    (PCDDT) on ``grid`` (occupied cells stop a ray), built once per map; None with a message
    when the ``pyrangelibc-danieldugas`` package is not installed."""
    if "rangelibc" not in _PEERS:
        try:
            import range_libc
        except ImportError:
            print("# RangeLibc: not installed, its rows are skipped (pip install 'cython<3' "
                  "setuptools wheel numpy && pip install --no-build-isolation "
                  "pyrangelibc-danieldugas)")
            _PEERS["rangelibc"] = None
            return None
        omap = range_libc.PyOMap(np.ascontiguousarray(grid.occupied.astype(np.uint8)))
        cells = float(max_range / grid.resolution)
        t0 = time.perf_counter()
        pcddt = range_libc.PyCDDTCast(omap, cells, THETA_DISC)
        pcddt.prune()
        built = time.perf_counter() - t0
        print(f"# RangeLibc: PCDDT ({THETA_DISC} angle bins) built and pruned in {built:.1f} s; "
              f"one thread, ranges in cells")
        _PEERS["rangelibc"] = {"rm": range_libc.PyRayMarching(omap, cells), "pcddt": pcddt,
                               "omap": omap}
    return _PEERS["rangelibc"]


def peers(grid, poses, angles, max_range, strict, rows, label, n, repeats) -> None:
    """RangeLibc's RM and PCDDT on the same rays (one thread): ns per ray, the share of rays
    within one cell of the exact traversal, and our sharded kernel's time per core over
    theirs (both CPU cores busy for ours, one for theirs)."""
    casters = rangelibc_casters(grid, max_range)
    if casters is None:
        return
    u = (poses[:, 0] - grid.origin[0]) / grid.resolution
    v = (poses[:, 1] - grid.origin[1]) / grid.resolution
    ins = np.ascontiguousarray(np.c_[u, v, poses[:, 2] - grid.origin[2]], np.float32)
    ang = np.ascontiguousarray(angles, np.float32)
    outs = np.empty(len(ins) * len(ang), np.float32)
    ours = rows[-1]
    per_core = ours[2] * (len(jax.devices()) if ours[0] != "jax-1dev" else 1)
    # One (x, y, heading) row per ray (its calc_range_repeat_angles leaves the output alone
    # in this build).
    ray_ins = np.repeat(ins, len(ang), axis=0)
    ray_ins[:, 2] += np.tile(ang, len(ins))
    for name in ("rm", "pcddt"):
        call = lambda c=casters[name]: c.calc_range_many(ray_ins, outs)
        call()
        best = min(_wall(call) for _ in range(max(repeats // 2, 2)))
        ns = best / n * 1e9
        agree = "-"
        if strict is not None:
            got = np.minimum(outs.reshape(strict.shape) * grid.resolution, max_range)
            agree = f"{np.mean(np.abs(got - strict) <= grid.resolution * (1 + 1e-4)):.5f}"
        print(f"{label:<12} {'RL-' + name:<9} {n:>9} {'-':>7} {ns:>11.1f} {ns:>7.1f} {'-':>13} "
              f"{'-':>7}  {agree}   ({ours[0]} per core / RangeLibc {name}: {per_core / ns:.2f}x)")


def _wall(call) -> float:
    t0 = time.perf_counter()
    call()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map", type=Path, default=None)
    ap.add_argument("--rays", type=int, default=1_000_000)
    ap.add_argument("--max-range", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--skip-numpy", action="store_true")
    ap.add_argument("--cpu-devices", type=int, default=os.cpu_count(),
                    help="JAX CPU devices for the sharded row (default: one per core)")
    args = ap.parse_args()

    path = args.map or SHARED / "maps" / "willow_garage_2010" / "willow-2010-02-18-0.10.yaml"
    if path.exists():
        grid = og.load_map(path)
        name = path.name
    else:
        grid = og.builtin_map()
        name = "built-in office map"
    header(f"bench_raycast: {name}, {grid.width} x {grid.height} cells @ {grid.resolution} m")
    rcm = og.ray_cast_map(grid)
    cast = jax.jit(og.cast_rays, static_argnames=("max_range",))
    rng = np.random.default_rng(0)
    print(f"# load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"# JAX devices: {len(jax.devices())} x {jax.devices()[0].platform}")
    print(f"{'query':<12} {'kernel':<9} {'rays':>9} {'jit_s':>7} {'jax_ns/ray':>11} {'cpu_ns':>7} {'numpy_ns/ray':>13} {'ratio':>7}  agree")
    devices = jax.devices()
    one = devices[0]
    for label, (poses, angles) in query_sets(grid, args.rays, rng).items():
        n = poses.shape[0] * angles.shape[0]
        angles_d = jax.numpy.asarray(angles, jax.numpy.float32)
        poses_1 = jax.device_put(jax.numpy.asarray(poses, jax.numpy.float32), one)
        runs = [("jax-1dev", lambda: cast(rcm, poses_1, angles_d, args.max_range))]
        if len(devices) > 1:  # poses laid out over the devices beforehand, as poses_1 is on one
            mesh = jax.sharding.Mesh(np.asarray(devices), ("poses",))
            split = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("poses"))
            poses_n = jax.numpy.asarray(poses, jax.numpy.float32)
            if poses.shape[0] % len(devices) == 0:  # else cast_rays_sharded pads them itself
                poses_n = jax.device_put(poses_n, split)
            runs.append((f"jax-{len(devices)}dev",
                         lambda: og.cast_rays_sharded(rcm, poses_n, angles_d, args.max_range)))
        rows = []
        for kind, call in runs:
            t0 = time.perf_counter()
            ranges = np.asarray(jax.block_until_ready(call()))
            first = time.perf_counter() - t0
            wall, cpu = [], []
            for _ in range(args.repeats):
                t0, c0 = time.perf_counter(), time.process_time()
                jax.block_until_ready(call())
                wall.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
            best = min(wall)
            rows.append((kind, first - best, best / n * 1e9, min(cpu) / n * 1e9, ranges))
        if len(rows) > 1:
            assert np.array_equal(rows[0][4], rows[1][4], equal_nan=True), "sharded ranges differ"
        np_ns = strict = None
        if not args.skip_numpy:
            np_s, (strict, _) = timed_numpy(
                lambda: cast_rays_ref(grid.data, grid.resolution, grid.origin, poses, angles, args.max_range)
            )
            np_ns = np_s / n * 1e9
        for kind, jit_s, jax_ns, cpu_ns, ranges in rows:
            if strict is None:
                print(f"{label:<12} {kind:<9} {n:>9} {jit_s:>7.2f} {jax_ns:>11.1f} {cpu_ns:>7.1f} {'-':>13} {'-':>7}")
                continue
            agree = np.mean(np.abs(ranges - strict) <= grid.resolution * (1 + 1e-4))
            print(
                f"{label:<12} {kind:<9} {n:>9} {jit_s:>7.2f} {jax_ns:>11.1f} {cpu_ns:>7.1f} {np_ns:>13.1f} "
                f"{np_ns / jax_ns:>6.1f}x  {agree:.5f}"
            )
        peers(grid, poses, angles, args.max_range, strict, rows, label, n, args.repeats)
    readme_calls(grid, rcm, cast, args, rng)
    print(f"# load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


def readme_calls(grid, rcm, cast, args, rng) -> None:
    """``og.cast_rays`` called as the README shows it (numpy inputs, no jax.jit around it), on
    the grid and on its RayCastMap, against ``jax.jit(og.cast_rays)`` on the same inputs:
    from the second call on (the first compiles) they should cost the same."""
    poses, angles = query_sets(grid, min(args.rays, 200_000), rng)["random-scan"]
    n = poses.shape[0] * angles.shape[0]
    calls = [
        ("og.cast_rays(grid, ...)", lambda: og.cast_rays(grid, poses, angles, args.max_range)),
        ("og.cast_rays(rcm, ...)", lambda: og.cast_rays(rcm, poses, angles, args.max_range)),
        ("jax.jit(og.cast_rays)(rcm, ...)", lambda: cast(rcm, poses, angles, args.max_range)),
    ]
    best = {}
    for label, call in calls:
        jax.block_until_ready(call())  # first call: compiles (and, on a grid, builds the field)
        wall = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(call())
            wall.append(time.perf_counter() - t0)
        best[label] = min(wall) / n * 1e9
    ref = best["jax.jit(og.cast_rays)(rcm, ...)"]
    print(f"# the README's call, {n} rays (random-scan), numpy inputs, second call on:")
    for label, ns in best.items():
        print(f"{label:<34} {ns:>9.1f} ns/ray  {ns / ref:>5.2f}x the jitted call")


if __name__ == "__main__":
    main()
