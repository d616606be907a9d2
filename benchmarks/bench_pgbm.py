"""OGM -> PGBM: every stage timed, and the two kernels against plain numpy references.

    python benchmarks/bench_pgbm.py [--map MAP.yaml] [--reference-scans 40]

Default map: the paper's building (../shared/data/maps/ogm2pgbm_office/OGM_empty.yaml), else
the built-in office map.  Prints

* the pipeline stages of the first call (JIT included) and of a second call (warm);
* scan simulation: the batched JAX ray caster against the numpy exact traversal
  (``tests/reference/raycast_ref.py``) on the first ``--reference-scans`` nodes;
* scan insertion: the builder's polygon rasterisation against walking every beam in numpy
  (``tests/reference/submap_ref.py``) on the same scans;
ns per ray / ms per scan and the ratio on the same input, in the same run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _harness import SHARED, header  # noqa: E402
from reference.raycast_ref import cast_rays_ref  # noqa: E402
from reference.submap_ref import scan_cells_ref  # noqa: E402

import ogm2pgbm_jax as og  # noqa: E402
from ogm2pgbm_jax.pgbm import builder  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map", type=Path, default=None)
    ap.add_argument("--reference-scans", type=int, default=40)
    args = ap.parse_args()
    path = args.map or SHARED / "maps" / "ogm2pgbm_office" / "OGM_empty.yaml"
    if path.exists():
        grid, name = og.load_map(path), path.name
    else:
        grid, name = og.builtin_map(), "built-in office map"
    header(f"bench_pgbm: {name}, {grid.width} x {grid.height} cells @ {grid.resolution} m")

    for label in ("first call (JIT)", "second call"):
        t0 = time.perf_counter()
        pgbm = og.ogm_to_pgbm(grid)
        wall = time.perf_counter() - t0
        t = pgbm.source["timings"]
        print(f"{label:<17} total {wall:6.2f} s | path {t['path_s']:.2f} raycast "
              f"{t['raycast_s']:.2f} submaps {t['submaps_s']:.2f} constraints "
              f"{t['constraints_s']:.2f} coverage {t['coverage_s']:.2f} s")
    c = pgbm.constraint_counts()
    print(f"map: {pgbm.num_nodes} nodes, {len(pgbm.submaps)} submaps, {c['INTRA_SUBMAP']} intra + "
          f"{c['INTER_SUBMAP']} inter constraints, path {pgbm.path_length():.1f} m, "
          f"coverage {100 * pgbm.source['coverage']:.2f} %")

    lidar = pgbm.lidar
    k = min(args.reference_scans, pgbm.num_nodes)
    poses = pgbm.node_poses[:k]

    # Scan simulation, same poses and beams.
    n_rays = pgbm.num_nodes * lidar.num_beams
    jax_ns = t["raycast_s"] / n_rays * 1e9
    t0 = time.perf_counter()
    ref = cast_rays_ref(grid.data, grid.resolution, grid.origin, poses, lidar.angles,
                        lidar.range_max)[0]
    np_ns = (time.perf_counter() - t0) / (k * lidar.num_beams) * 1e9
    agree = np.mean(np.abs(pgbm.node_ranges[:k] - ref) <= grid.resolution * (1 + 1e-4))
    print(f"scan simulation   jax {jax_ns:8.1f} ns/ray ({pgbm.num_nodes} scans, warm) | numpy "
          f"{np_ns:9.1f} ns/ray ({k} scans) | ratio {np_ns / jax_ns:6.1f}x | agree {agree:.5f}")

    # Scan insertion (hit / miss cells of one scan), same scans.
    res = pgbm.submaps[0].resolution
    t0 = time.perf_counter()
    for p, r in zip(poses, pgbm.node_ranges[:k]):
        builder._raster_scan(p, r, lidar.angles, lidar, res, 5.0)
    ours = (time.perf_counter() - t0) / k
    t0 = time.perf_counter()
    for p, r in zip(poses, pgbm.node_ranges[:k]):
        scan_cells_ref(p, r.astype(np.float64), lidar.angles, lidar.range_max, res, 5.0)
    theirs = (time.perf_counter() - t0) / k
    print(f"scan insertion    polygon {ours * 1e3:7.2f} ms/scan | numpy ray walk "
          f"{theirs * 1e3:8.2f} ms/scan | ratio {theirs / ours:6.1f}x")


if __name__ == "__main__":
    main()
