"""Sequence simulation: seconds per stage of a 120 s sequence, and the kernels against plain
numpy references on the same input.

    python benchmarks/bench_sim.py [--map MAP.yaml] [--world reality] [--agents 5]
                                   [--duration 120] [--numpy-scans 40]

Default map: the paper's building (../shared/data/maps/ogm2pgbm_office/OGM_empty.yaml), else
the built-in office.  Stages: world generation, route planning, humans' paths, the robot and
humans' motion (numpy, 200 Hz), odometry/IMU, LiDAR scans (first call with JIT compilation,
then again warm).  Kernels, each on one input for JAX and numpy (ratio = numpy / JAX):

  humans      ray hits on the humans' cross-sections (4800 scans x 1081 beams x slots),
              against the same closed form vectorised in numpy (float64);
  static      ray casting in the world grid, against the exact grid traversal of
              tests/reference/raycast_ref.py (on --numpy-scans scans: it is slow);
  scan        the whole scan kernel (world + humans + noise + overlap count) per scan,
              against numpy doing the same with the two references above.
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
from _harness import SHARED, header, timed, timed_numpy  # noqa: E402
from reference.raycast_ref import cast_rays_ref  # noqa: E402

import ogm2pgbm_jax as og  # noqa: E402
from ogm2pgbm_jax import se2  # noqa: E402
from ogm2pgbm_jax.sim import SimConfig, simulate  # noqa: E402
from ogm2pgbm_jax.sim.agents import agent_shapes, ray_shapes_distance  # noqa: E402
from ogm2pgbm_jax.sim.scans import overlap_map, scan_chunk  # noqa: E402
from ogm2pgbm_jax.sim.world import overlap_mask  # noqa: E402
from ogm2pgbm_jax.sensors.raycast import ray_cast_map  # noqa: E402


def numpy_ray_shapes(origins, yaws, angles, shapes, chunk=64):
    """(S, B) nearest hit on the shape slots (S, K, 6), numpy float64, same closed form."""
    out = np.empty((len(origins), len(angles)))
    for s0 in range(0, len(origins), chunk):
        o = origins[s0:s0 + chunk, None, None, :]
        th = (yaws[s0:s0 + chunk, None] + angles[None, :])[..., None]      # (C, B, 1)
        sh = shapes[s0:s0 + chunk, None, :, :].astype(np.float64)          # (C, 1, K, 6)
        cx, cy, ch, sn, ia, ib = (sh[..., i] for i in range(6))
        ox, oy = o[..., 0] - cx, o[..., 1] - cy
        mx, my = (ch * ox + sn * oy) * ia, (-sn * ox + ch * oy) * ib
        dx, dy = np.cos(th), np.sin(th)
        ex, ey = (ch * dx + sn * dy) * ia, (-sn * dx + ch * dy) * ib
        ee, me = ex * ex + ey * ey, mx * ex + my * ey
        mm = mx * mx + my * my - 1.0
        cross = mx * ey - my * ex
        disc = ee - cross * cross
        with np.errstate(invalid="ignore", divide="ignore"):
            t = mm / (-me + np.sqrt(np.maximum(disc, 0.0)))
        t = np.where((disc >= 0) & (mm > 0) & (me < 0), t, np.inf)
        out[s0:s0 + chunk] = t.min(axis=-1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map", type=Path, default=None)
    ap.add_argument("--world", default="reality")
    ap.add_argument("--agents", type=int, default=5)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--numpy-scans", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    path = args.map or SHARED / "maps" / "ogm2pgbm_office" / "OGM_empty.yaml"
    bim, name = (og.load_map(path), path.name) if path.exists() else (og.builtin_map(),
                                                                     "built-in office map")
    header(f"bench_sim: {name}, world {args.world}, {args.agents} humans, {args.duration:g} s")
    cfg = SimConfig(world=args.world, num_agents=args.agents, duration=args.duration,
                    seed=args.seed)
    import os

    # The wall times depend on what else runs on the machine: the load average and the
    # process's CPU seconds (all threads) are printed with them.
    print(f"# load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPU(s)")
    t0, c0 = time.perf_counter(), time.process_time()
    res = simulate(bim, cfg)
    total, cpu = time.perf_counter() - t0, time.process_time() - c0
    seq = res.sequence
    rays = seq.num_scans * seq.num_beams
    print(f"{seq.num_scans} scans x {seq.num_beams} beams = {rays / 1e6:.2f} M rays, "
          f"overlap {res.overlap:.3f}, rooms visited {len(res.motion.visited)}/"
          f"{res.world.rooms.num_rooms}")
    print(f"{'stage':<10} {'seconds':>8}")
    for stage, sec in res.timings.items():
        print(f"{stage:<10} {sec:>8.2f}" + ("   (first call: includes JIT compilation)"
                                             if stage == "scans" else ""))
    print(f"{'total':<10} {total:>8.2f}   (first sequence of the process; {cpu:.1f} CPU s)")
    t0, c0 = time.perf_counter(), time.process_time()
    again = simulate(bim, cfg, world=res.world)
    print(f"{'again':<10} {time.perf_counter() - t0:>8.2f}   (warm, same world; "
          f"{time.process_time() - c0:.1f} CPU s; scans {again.timings['scans']:.2f} s = "
          f"{again.timings['scans'] / rays * 1e9:.0f} ns/ray; load average "
          f"{os.getloadavg()[0]:.1f})")

    # ---- kernels -----------------------------------------------------------------------
    lidar = seq.lidar
    steps = res.scan_steps
    m = res.motion
    laser = np.asarray(se2.compose(m.poses[steps], seq.T_base_laser))
    slots = agent_shapes(m.agent_xy[steps], m.agent_yaw[steps], m.agent_phase[steps],
                         cfg.agents, pad_to=16)
    angles = lidar.angles
    print(f"\n{'kernel':<8} {'items':>10} {'jit_s':>6} {'jax_s':>8} {'numpy_s':>8} "
          f"{'ratio':>7}  note")

    f = jax.jit(ray_shapes_distance)
    args_j = (jnp.asarray(laser[:, :2], jnp.float32), jnp.asarray(laser[:, 2], jnp.float32),
              jnp.asarray(angles, jnp.float32), jnp.asarray(slots))
    first, med, got = timed(lambda: f(*args_j), args.repeats)
    np_s, want = timed_numpy(lambda: numpy_ray_shapes(laser[:, :2], laser[:, 2], angles, slots))
    agree = np.mean((np.isfinite(got) == np.isfinite(want)))
    n = rays * slots.shape[1]
    print(f"{'humans':<8} {n:>10} {first - med:>6.2f} {med:>8.3f} {np_s:>8.3f} "
          f"{np_s / med:>6.1f}x  {med / n * 1e9:.2f} ns per ray x slot, same hits {agree:.5f}")

    k = min(args.numpy_scans, len(laser))
    rcm = ray_cast_map(res.world.lidar)
    from ogm2pgbm_jax.sensors.raycast import cast_rays

    cast = jax.jit(cast_rays, static_argnames=("max_range",))
    pj = jnp.asarray(laser, jnp.float32)
    aj = jnp.asarray(angles, jnp.float32)
    first, med, _ = timed(lambda: cast(rcm, pj, aj, lidar.range_max + 0.2), args.repeats)
    grid = res.world.lidar
    np_s, _ = timed_numpy(lambda: cast_rays_ref(grid.data, grid.resolution, grid.origin,
                                                laser[:k], angles, lidar.range_max + 0.2))
    np_per = np_s / (k * len(angles))
    jax_per = med / rays
    print(f"{'static':<8} {rays:>10} {first - med:>6.2f} {med:>8.3f} {np_per * rays:>8.1f} "
          f"{np_per / jax_per:>6.1f}x  {jax_per * 1e9:.0f} ns/ray (numpy on {k} scans, "
          f"scaled)")

    ovm = overlap_map(bim, overlap_mask(bim))
    nz = jnp.asarray([0.01, 0.002, 0.005], jnp.float32)
    c = cfg.chunk
    key = jax.random.key(0)
    pc, sc = jnp.asarray(laser[:c], jnp.float32), jnp.asarray(slots[:c])
    first, med, _ = timed(lambda: scan_chunk(key, rcm, ovm, pc, aj, sc, nz,
                                             range_min=lidar.range_min,
                                             range_max=lidar.range_max), args.repeats)

    def numpy_scan():
        st, _ = cast_rays_ref(grid.data, grid.resolution, grid.origin, laser[:k], angles,
                              lidar.range_max + 0.2)
        r = np.minimum(np.where(st < lidar.range_max + 0.2, st, np.inf),
                       numpy_ray_shapes(laser[:k, :2], laser[:k, 2], angles, slots[:k]))
        rng = np.random.default_rng(0)
        r = r + (0.01 + 0.002 * np.where(np.isfinite(r), r, 0)) * rng.standard_normal(r.shape)
        ok = np.isfinite(r) & (r >= lidar.range_min) & (r <= lidar.range_max) \
            & (rng.random(r.shape) >= 0.005)
        return np.where(ok, r, np.inf)

    np_s, _ = timed_numpy(numpy_scan)
    jax_scan = med / c
    np_scan = np_s / k
    print(f"{'scan':<8} {c:>10} {first - med:>6.2f} {med:>8.3f} {np_scan * c:>8.1f} "
          f"{np_scan / jax_scan:>6.1f}x  {jax_scan * 1e3:.2f} ms per scan of {len(angles)} "
          f"beams (numpy on {k} scans, scaled)")


if __name__ == "__main__":
    main()
