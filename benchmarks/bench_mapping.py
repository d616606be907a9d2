"""Mapping with known poses: ns per beam of the JAX traversal and of the numpy reference.

    python benchmarks/bench_mapping.py [--log LOG] [--resolution 0.05] [--ref-beams 3000]

Default log: the Intel CARMEN log in ../shared/data (910 scans x 180 beams), else a
simulated room.  The JAX row traces every beam of the log (``beam_counts``, the kernel of
``og.map_from_scans``: chunks of 4096 beams, one bincount per chunk); the numpy row is the
independent crossing-sort traversal of tests/reference/mapping_ref.py on the first
``--ref-beams`` beams, per beam (it is a Python loop over beams).  Both count the same cells
(tests/test_mapping.py).  Times: the minimum over ``--repeats`` calls after one to compile.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _harness import SHARED, header  # noqa: E402
from reference.mapping_ref import reference_counts  # noqa: E402

import ogm2pgbm_jax as og  # noqa: E402
from ogm2pgbm_jax.mapping import beam_counts, map_from_scans  # noqa: E402


def _sequence(path: str | None):
    log = Path(path) if path else SHARED / "lidar" / "carmen_corrected" / "intel-corrected.log.gz"
    if log.exists():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return og.load_sequence(log), log.name
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_mapping import _room_sequence

    return _room_sequence(400)[1], "simulated room (400 scans)"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", default=None)
    ap.add_argument("--resolution", type=float, default=0.05)
    ap.add_argument("--ref-beams", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    header("mapping: log-odds beam traversal")
    seq, name = _sequence(args.log)
    built = map_from_scans(seq, resolution=args.resolution)   # extent, poses, max range
    grid = built.grid
    laser, ranges = built.laser_poses, seq.ranges[built.scan_indices].astype(np.float64)
    kw = dict(origin=grid.origin[:2], resolution=grid.resolution, shape=grid.shape,
              max_range=built.max_range)
    n_beams = ranges.size
    print(f"# {name}: {seq.num_scans} scans x {seq.num_beams} beams = {n_beams} beams, grid "
          f"{grid.width} x {grid.height} at {grid.resolution:g} m, max range "
          f"{built.max_range:g} m, load {os.getloadavg()[0]:.2f}")
    t0 = time.perf_counter()
    beam_counts(laser, seq.lidar.angles, ranges, **kw)
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        beam_counts(laser, seq.lidar.angles, ranges, **kw)
        best = min(best, time.perf_counter() - t0)
    # numpy: the first scans up to --ref-beams beams.
    k = max(1, args.ref_beams // seq.num_beams)
    t0 = time.perf_counter()
    reference_counts(laser[:k], seq.lidar.angles, ranges[:k], grid.origin[:2], grid.resolution,
                     grid.shape, built.max_range)
    ref = (time.perf_counter() - t0) / (k * seq.num_beams)
    jax_ns = best / n_beams * 1e9
    print(f"{'kernel':<8} {'beams':>9} {'first_s':>8} {'ns/beam':>10} {'ratio':>8}")
    print(f"{'jax':<8} {n_beams:>9} {first:>8.2f} {jax_ns:>10.1f} {ref * 1e9 / jax_ns:>7.1f}x")
    print(f"{'numpy':<8} {k * seq.num_beams:>9} {'-':>8} {ref * 1e9:>10.1f} {1.0:>7.1f}x")
    print(f"# whole log: jax {best:.2f} s (JIT {first - best:.2f} s), numpy (estimated) "
          f"{ref * n_beams:.1f} s; load {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
