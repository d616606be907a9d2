"""Particle filters: likelihood-field weighting, one AMCL step for 30 seeds, whole sequences.

    python benchmarks/bench_filters.py [--repeats 7] [--skip-sequences] [--accuracy OUTDIR]

1. likelihood-field weighting of 10,000 particles x 100 beams: ns per particle x beam, JAX
   against the vectorised numpy port of nav2's model (tests/reference/nav2_laser_ref.py) and
   a plain C kernel on the same table (benchmarks/_ckernel.py, compiled on the spot when a C
   compiler is there: one thread and OpenMP on every core), with the ratios;
2. one AMCL update (nav2 defaults: 2,000 particles, 61 of the Hokuyo's 1081 beams) for 30
   seeds at once, per seed, against the numpy port of one update (motion, likelihood
   field, multinomial resampling with nav2's KLD rule, statistics) for one seed;
3. AMCL (2,000 particles, nav2 defaults with nav2's omni motion model) over a 120 s
   sequence for 30 seeds, wall time with and without compilation; GMCL with all filters on
   (2,000 particles) on the same sequence, and the GMCL / AMCL ratio.  The sequence is the simulator's world ``empty`` of
   the paper's office (../shared/data) when available, else a synthetic one in the built-in
   office map (both 40 Hz, 1081 beams).

JAX and numpy timings are interleaved (rounds of three JAX calls, three numpy calls, ...) and
reported as min / median, with the load average before and after: the machine may be
shared.

``--accuracy OUTDIR`` instead simulates the paper's six sequences (world empty / reality /
disaster, without and with humans, 120 s) and runs AMCL and GMCL with the paper's settings
(configs/amcl_paper.yaml, configs/gmcl_paper.yaml), 30 seeds, pose tracking and global
localization, global localization also with recovery (configs/*_recovery.yaml), and AMCL
with recovery through a 5 m kidnapping in world empty; prints the table and writes
OUTDIR/accuracy.json (about 25 minutes on two cores).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _harness import SHARED, header  # noqa: E402
from reference import nav2_laser_ref, nav2_pf_ref  # noqa: E402

import ogm2pgbm_jax as og  # noqa: E402
from ogm2pgbm_jax import filters  # noqa: E402
from ogm2pgbm_jax.filters import sensor  # noqa: E402
from ogm2pgbm_jax.filters.synthetic import kidnapped_sequence  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
OFFICE = SHARED / "maps" / "ogm2pgbm_office" / "OGM_empty.yaml"


def load() -> str:
    a, b, c = os.getloadavg()
    return f"load average {a:.2f} {b:.2f} {c:.2f} on {os.cpu_count()} cores"


def cpu_per_call(fn, calls: int = 5) -> float:
    """Process CPU time (all threads) per call, seconds: = wall time when one core runs it."""
    jax.block_until_ready(fn())
    c0 = time.process_time()
    for _ in range(calls):
        jax.block_until_ready(fn())
    return (time.process_time() - c0) / calls


def interleaved(fns: dict, repeats: int, burst: int = 3) -> dict[str, list[float]]:
    """Time the functions round-robin, ``repeats`` rounds of ``burst`` calls each (so that
    one function's timings do not all start with the caches the other left behind); the
    first (JIT) call is not timed."""
    for fn in fns.values():
        jax.block_until_ready(fn())
    out = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            for _ in range(burst):
                t0 = time.perf_counter()
                jax.block_until_ready(fn())
                out[k].append(time.perf_counter() - t0)
    return out


def fmt(ts: list[float], scale: float, unit: str, digits: int = 2) -> str:
    return f"min {min(ts) * scale:.{digits}f} / median {statistics.median(ts) * scale:.{digits}f} {unit}"


def random_particles(grid, n, rng):
    free = np.argwhere(grid.free)
    cells = free[rng.integers(0, len(free), n)]
    xy = grid.cell_centers(cells[:, 0], cells[:, 1]) + rng.uniform(-0.5, 0.5, (n, 2)) * grid.resolution
    return np.c_[xy, rng.uniform(-np.pi, np.pi, n)].astype(np.float32)


def bench_likelihood_field(grid, repeats: int) -> None:
    n, b = 10_000, 100
    rng = np.random.default_rng(0)
    particles = random_particles(grid, n, rng)
    lidar = og.LidarSpec.from_fov(b, 270.0, 10.0, range_min=0.06)
    ranges = rng.uniform(0.2, 9.9, b).astype(np.float32)
    params = sensor.LaserParams(laser_likelihood_max_dist=2.0)
    lmap = sensor.laser_map(grid)
    idx = sensor.beam_indices(b, b)
    scan = sensor.prepare_scan(ranges[idx], lidar.angles[idx], 0.06, 10.0)
    table = jax.jit(lambda lm: sensor.field_table(lm, params, 10.0, "cube"))(lmap)
    lf = jax.jit(lambda lm, p, t, s: sensor.likelihood_field(lm, t, p, s, jnp.zeros(3)))
    p_dev = jnp.asarray(particles)
    dist = np.asarray(lmap.dist, np.float64)
    r, bb, rmax = nav2_laser_ref.laser_data(ranges, lidar.angles, 0.06, 10.0)

    def numpy_ref():
        return nav2_laser_ref.likelihood_field_vectorized(
            particles, (0.0, 0.0, 0.0), r, bb, rmax, b, dist, grid.origin, grid.resolution,
            0.5, 0.5, 0.2, 2.0)

    got = np.asarray(lf(lmap, p_dev, table, scan))
    want = numpy_ref()
    agree = np.mean(np.abs(np.exp(got) - want) <= 1e-4 * want)
    fns = {"jax": lambda: lf(lmap, p_dev, table, scan), "numpy": numpy_ref}
    fns.update(c_likelihood_field(lmap, table, scan, particles, got))
    t = interleaved(fns, repeats)
    pb = n * b
    ratio = min(t["numpy"]) / min(t["jax"])
    print(f"likelihood field {n} particles x {b} beams: JAX {fmt(t['jax'], 1e9 / pb, 'ns')} per "
          f"particle x beam; numpy {fmt(t['numpy'], 1e9 / pb, 'ns')}; numpy / JAX {ratio:.1f}x; "
          f"weights agree on {100 * agree:.2f} %")
    for name in ("C", "C openmp"):
        if name in t:
            print(f"  {name} kernel ({'one thread' if name == 'C' else f'{os.cpu_count()} threads'}, "
                  f"same table, -O3 -march=native -ffast-math): {fmt(t[name], 1e9 / pb, 'ns')}; "
                  f"JAX / {name} {min(t['jax']) / min(t[name]):.2f}x")


def c_likelihood_field(lmap, table, scan, particles, want) -> dict:
    """The likelihood field in plain C on the same table and beams (one thread and OpenMP),
    checked against the JAX values; empty without a C compiler."""
    from _ckernel import likelihood_field_kernel

    assert float(lmap.origin[2]) == 0.0, "the C kernel assumes a map without yaw"
    off = np.asarray(sensor.beam_offsets(lmap, scan), np.float32)
    bx, by = np.ascontiguousarray(off[0]), np.ascontiguousarray(off[1])
    use = np.ascontiguousarray(np.asarray(scan.valid & ~scan.max_range), np.uint8)
    tab = np.ascontiguousarray(np.asarray(table, np.float32))
    pts = np.ascontiguousarray(particles, np.float32)
    out = {}
    for name, omp in (("C", False), ("C openmp", True)):
        run = likelihood_field_kernel(openmp=omp)
        if run is None:
            continue
        res = np.empty(len(pts), np.float32)
        args = (pts, bx, by, use, tab, lmap.shape, np.asarray(lmap.origin), float(lmap.resolution), res)
        got = run(*args)
        close = np.mean(np.abs(got - want) <= 1e-5 + 1e-4 * np.abs(want))
        print(f"# {name} kernel agrees with JAX on {100 * close:.2f} % of the particles")
        out[name] = lambda run=run, args=args: run(*args)
    return out


def bench_amcl_step(grid, repeats: int) -> None:
    s, n = 30, 2000
    lidar = og.LidarSpec()
    f = filters.amcl()
    fmap = f.prepare(grid, lidar)
    k = f.kernel
    rng = np.random.default_rng(1)
    pose = random_particles(grid, 1, rng)[0]
    cast = jax.jit(og.cast_rays, static_argnames="max_range")
    full = np.asarray(cast(og.ray_cast_map(grid), pose[None], lidar.angles.astype(np.float32),
                           10.0))[0]
    used = jnp.asarray(full[np.asarray(fmap.beam_index)])
    params = jax.tree_util.tree_map(jnp.asarray, f.params)
    keys = jax.random.split(jax.random.key(0), s)
    states = jax.vmap(lambda kk: k.init(kk, fmap, params, pose=pose))(keys)
    states = states._replace(initialized=jnp.ones(s, bool), odom_ref=jnp.zeros((s, 3)))
    odom = jnp.array([0.3, 0.0, 0.1])
    tables = jax.jit(k.tables)(fmap, params)  # once per run, as the runner does

    @jax.jit
    def update(keys, states, fmap, params, tables, odom, used):
        return jax.vmap(lambda kk, st: k.update(kk, st, fmap, params, tables, odom, used))(keys, states)

    particles = np.asarray(states.particles[0], np.float64)
    r, bb, rmax = nav2_laser_ref.laser_data(full, lidar.angles, lidar.range_min, lidar.range_max)
    laser = dict(laser_pose=(0.0, 0.0, 0.0), ranges=r, bearings=bb, range_max=rmax, max_beams=60,
                 dist=np.asarray(fmap.laser.dist, np.float64), origin=grid.origin,
                 resolution=grid.resolution, z_hit=0.5, z_rand=0.5, sigma_hit=0.2,
                 max_occ_dist=2.0)

    def numpy_ref():
        return nav2_pf_ref.amcl_update(rng, particles, np.zeros(3), np.asarray(odom),
                                       "diff-corrected", (0.2,) * 5, laser, 0.05, 0.99, 500, 2000)

    run = lambda: update(keys, states, fmap, params, tables, odom, used)  # noqa: E731
    t = interleaved({"jax": run, "numpy": numpy_ref}, repeats)
    cpu = cpu_per_call(run)
    ratio = min(t["numpy"]) / (min(t["jax"]) / s)
    print(f"AMCL update, {n} particles x {len(fmap.beam_index)} beams, {s} seeds at once: "
          f"{fmt(t['jax'], 1e3, 'ms')} = {min(t['jax']) / s * 1e3:.3f} ms per seed (min), CPU "
          f"time {cpu * 1e3:.1f} ms per update; numpy, one seed: {fmt(t['numpy'], 1e3, 'ms')}; "
          f"numpy / JAX per seed {ratio:.0f}x")


def sequence_120s():
    lidar = og.LidarSpec()
    if OFFICE.exists():
        try:
            from ogm2pgbm_jax.sim.pipeline import SimConfig, simulate

            grid = og.load_map(OFFICE)
            res = simulate(grid, SimConfig(world="empty", duration=120.0, seed=0),
                           map_name="OGM_empty")
            return grid, res.sequence, "simulated world empty (paper's office), 120 s"
        except ImportError:
            pass
    from ogm2pgbm_jax.filters.synthetic import synthetic_sequence

    grid = og.builtin_map()
    seq = synthetic_sequence(grid, lidar, rate=40.0, duration=120.0)
    return grid, seq, "synthetic, built-in office, 120 s"


def bench_sequences(repeats: int) -> None:
    grid, seq, what = sequence_120s()
    arr = filters.sequence_arrays(seq)
    print(f"sequence: {what}: {len(arr.stamps)} scans x {arr.ranges.shape[1]} beams")
    results = {}
    # nav2's defaults with its omni motion model: the simulated robot is holonomic.
    for name, f in (("AMCL", filters.amcl(robot_model_type="nav2_amcl::OmniMotionModel")),
                    ("GMCL", filters.gmcl(robot_model_type="nav2_amcl::OmniMotionModel"))):
        t0 = time.perf_counter()
        fmap = f.prepare(grid, arr.lidar, arr.T_base_laser)
        prep = time.perf_counter() - t0
        t0 = time.perf_counter()
        first = filters.run_filter(jax.random.key(0), f, grid, arr, 30, fmap=fmap)
        cold = time.perf_counter() - t0
        results[name] = (f, fmap, cold, prep, first)
    warm = {name: [] for name in results}
    for _ in range(max(repeats // 3, 1)):
        for name, (f, fmap, *_rest) in results.items():
            t0 = time.perf_counter()
            filters.run_filter(jax.random.key(1), f, grid, arr, 30, fmap=fmap)
            warm[name].append(time.perf_counter() - t0)
    for name, (f, fmap, cold, prep, first) in results.items():
        ups = int(first.info.updated[0].sum())
        print(f"{name} ({f.config.max_particles} particles, {len(fmap.beam_index)} beams), 30 seeds "
              f"x {len(arr.stamps)} scans ({ups} updates): {cold:.1f} s with compilation, warm "
              f"{fmt(warm[name], 1, 's')}; map preparation {prep:.1f} s"
              + (f"; trans. RMSE median {100 * first.metrics()['summary']['trans_rmse_m']['median']:.1f} cm"
                 if first.ground_truth is not None else ""))
    ratio = min(warm["GMCL"]) / min(warm["AMCL"])
    cold_ratio = results["GMCL"][2] / results["AMCL"][2]
    print(f"GMCL / AMCL: {ratio:.1f}x warm, {cold_ratio:.1f}x with compilation")


def run_accuracy(out_dir: Path, num_seeds: int = 30) -> None:
    """The paper's evaluation on simulated sequences (see the module docstring)."""
    from ogm2pgbm_jax.sim.pipeline import SUITE, SimConfig, simulate, suite_configs

    header("bench_filters --accuracy")
    print(f"# {load()}")
    out_dir.mkdir(parents=True, exist_ok=True)
    grid = og.load_map(OFFICE)
    methods = {"AMCL": filters.amcl(CONFIGS / "amcl_paper.yaml"),
               "GMCL": filters.gmcl(CONFIGS / "gmcl_paper.yaml"),
               "AMCL+rec": filters.amcl(CONFIGS / "amcl_recovery.yaml"),
               "GMCL+rec": filters.gmcl(CONFIGS / "gmcl_recovery.yaml")}
    runs = [("AMCL", "tracking"), ("GMCL", "tracking"), ("AMCL", "global"), ("GMCL", "global"),
            ("AMCL+rec", "global"), ("GMCL+rec", "global")]
    fmaps: dict = {}
    results: dict = {}
    worlds: dict = {}
    for name, cfg in suite_configs(SimConfig(duration=120.0, seed=0)):
        t0 = time.perf_counter()
        sim = simulate(grid, cfg, map_name="OGM_empty", world=worlds.get(cfg.world))
        worlds[cfg.world] = sim.world
        seq = filters.sequence_arrays(sim.sequence)
        print(f"{name}: simulated {len(seq.stamps)} scans in {time.perf_counter() - t0:.1f} s "
              f"(overlap with the BIM map {100 * sim.overlap:.0f} %)", flush=True)
        for mname, mode in runs:
            f = methods[mname]
            key = mname.split("+")[0]  # the energy map only depends on the kernel's settings
            if (key, f.kernel) not in fmaps:
                fmaps[(key, f.kernel)] = f.prepare(grid, seq.lidar, seq.T_base_laser)
            t0 = time.perf_counter()
            res = filters.run_filter(jax.random.key(0), f, grid, seq, num_seeds,
                                     global_localization=mode == "global",
                                     fmap=fmaps[(key, f.kernel)])
            m = res.metrics()
            results[f"{name}/{mname}/{mode}"] = m
            s = m["summary"]
            print(f"  {mname} {mode}: RMSE {_cm(s['trans_rmse_m']['median'])} cm / "
                  f"{_num(s['rot_rmse_deg']['median'])} deg (median), convergence "
                  f"{_num(s['convergence_time_s']['median'], 1)} s (median of the converged), "
                  f"{_num(s['convergence_time_s_median_all'], 1)} s (median of all), "
                  f"{s['num_failed']} / {num_seeds} failed, {time.perf_counter() - t0:.0f} s",
                  flush=True)
    # Kidnapping in world empty, AMCL with recovery.
    sim = simulate(grid, SimConfig(world="empty", duration=120.0, seed=0), map_name="OGM_empty",
                   world=worlds.get("empty"))
    kseq, k, jump = kidnapped_sequence(sim.sequence, 40.0, 5.0)
    res = filters.run_filter(jax.random.key(0), methods["AMCL+rec"], grid, kseq, num_seeds)
    err = np.linalg.norm(res.poses[:, :, :2] - kseq.ground_truth[None, :, :2], axis=-1)
    t = kseq.stamps - kseq.stamps[k]
    back = [(t[(err[i] < 0.5) & (t >= 0)][:1]) for i in range(num_seeds)]
    back = np.array([float(b[0]) if len(b) else np.nan for b in back])
    within = float(np.mean(back <= 30.0))
    results["kidnap/AMCL+rec"] = {"jump_m": jump, "kidnap_time_s": float(kseq.stamps[k]),
                                  "recovery_time_s": [None if np.isnan(b) else b for b in back],
                                  "recovered_within_30s": within}
    print(f"kidnapping in world empty ({jump:.2f} m at {kseq.stamps[k]:.1f} s): AMCL with recovery "
          f"back within 0.5 m within 30 s in {100 * within:.0f} % of {num_seeds} runs (median "
          f"{np.nanmedian(back):.1f} s)")
    print("\nPose tracking (paper settings), translational / rotational RMSE, median over seeds; "
          "global localization: median convergence time of the converged seeds [of all seeds, "
          "failed = never] (failed seeds)")
    print("| sequence | AMCL tracking cm / deg | GMCL tracking cm / deg | AMCL global | GMCL global "
          "| AMCL+rec global | GMCL+rec global |")
    print("|---|---|---|---|---|---|---|")
    for name, _w, _h in SUITE:
        cells = []
        for mname, mode in runs:
            s = results[f"{name}/{mname}/{mode}"]["summary"]
            if mode == "tracking":
                cells.append(f"{_cm(s['trans_rmse_m']['median'])} / {_num(s['rot_rmse_deg']['median'])}")
            else:
                cells.append(f"{_num(s['convergence_time_s']['median'], 1)} "
                             f"[{_num(s['convergence_time_s_median_all'], 1)}] ({s['num_failed']})")
        print(f"| {name} | " + " | ".join(cells) + " |")
    (out_dir / "accuracy.json").write_text(json.dumps(results, indent=1) + "\n")
    print(f"# wrote {out_dir / 'accuracy.json'}; {load()}")


def _num(v, d=2):
    return "-" if v is None else f"{v:.{d}f}"


def _cm(v):
    return "-" if v is None else f"{100 * v:.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--skip-sequences", action="store_true")
    ap.add_argument("--accuracy", type=Path, default=None, metavar="OUTDIR")
    args = ap.parse_args()
    if args.accuracy is not None:
        run_accuracy(args.accuracy)
        return
    header("bench_filters")
    print(f"# {load()}")
    grid = og.load_map(OFFICE) if OFFICE.exists() else og.builtin_map()
    print(f"# map: {OFFICE.name if OFFICE.exists() else 'built-in office'} "
          f"({grid.width} x {grid.height} cells)")
    bench_likelihood_field(grid, args.repeats)
    if OFFICE.exists():  # the built-in map's table (1 MB) fits the L2 cache, the office's not
        print("# map: built-in office (640 x 400 cells)")
        bench_likelihood_field(og.builtin_map(), args.repeats)
    bench_amcl_step(grid, args.repeats)
    if not args.skip_sequences:
        bench_sequences(args.repeats)
    print(f"# {load()}")


if __name__ == "__main__":
    main()
