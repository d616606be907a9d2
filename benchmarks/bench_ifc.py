"""IFC -> occupancy grid maps: seconds per stage of ``ifc_to_maps``, and the cutting kernel
against a plain per-triangle loop on the same triangles.

    python benchmarks/bench_ifc.py [MODEL.ifc ...] [--repeats 3] [--threads 1]

Default models: the three public models in ../shared/data/ifc (when present) and the built-in
synthetic office.  Per model: the stages of one ``ifc_to_maps`` call (median of ``--repeats``;
open = read the file and its storeys, geometry = roles + IfcOpenShell triangulation, cut =
plane sections, raster = cells, classify = indoor / outdoor), then, for the storey planes of
that model, the vectorised ``cut_triangles`` and the loop reference ``cut_mesh_ref`` on the
same triangles, with the ratio.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _harness import SHARED, header, timed_numpy  # noqa: E402
from reference.bim_section_ref import cut_mesh_ref  # noqa: E402

from ogm2pgbm_jax.bim import ifc_to_maps, synthetic_office  # noqa: E402
from ogm2pgbm_jax.bim.model import (  # noqa: E402
    ClassRules,
    classify_elements,
    open_ifc,
    triangulate,
)
from ogm2pgbm_jax.bim.section import cut_triangles  # noqa: E402

STAGES = ("open", "geometry", "cut", "raster", "classify", "total")


def bench_model(path: Path, repeats: int, threads: int) -> None:
    for lib in ("hybrid-cgal-simple-opencascade", "opencascade"):
        runs = []
        for _ in range(repeats):
            maps = ifc_to_maps(path, num_threads=threads, geometry_library=lib)
            runs.append(maps.timings)
        med = {k: statistics.median(r[k] for r in runs) for k in STAGES}
        cells = maps.frame.shape[0] * maps.frame.shape[1]
        label = path.name if lib != "opencascade" else "  (Open CASCADE only)"
        print(f"{label:<26} {len(maps.storeys):>3} {cells:>9} "
              + " ".join(f"{med[k]:>8.3f}" for k in STAGES))
    # The cutting step alone, kernel vs loop, on every storey plane of the model.
    model = open_ifc(path)
    geom = triangulate(model, classify_elements(model, ClassRules()), threads)
    planes = [m.cut_z for m in maps.storeys]
    up = np.array([0.0, 0.0, 1.0])

    def kernel():
        return [cut_triangles(geom.verts, geom.tris, up, z) for z in planes]

    def loop():
        return [cut_mesh_ref(geom.verts, geom.tris, up, z) for z in planes]

    kernel()
    k_s, segs = timed_numpy(kernel, repeats=max(repeats, 3))
    l_s, ref = timed_numpy(loop, repeats=1)
    agree = all(len(a.p) == len(b) for a, b in zip(segs, ref))
    n = len(geom.tris) * len(planes)
    print(f"{'':<26} cut {n:>8} triangle-planes: kernel {k_s * 1e3:8.2f} ms "
          f"({k_s / n * 1e9:6.1f} ns/tri), loop {l_s * 1e3:9.1f} ms, ratio {l_s / k_s:7.1f}x, "
          f"segments {sum(len(s.p) for s in segs)} (loop {sum(len(r) for r in ref)}, "
          f"{'agree' if agree else 'DIFFER'})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("models", nargs="*", type=Path)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    models = list(args.models)
    if not models:
        models = [p for p in (SHARED / "ifc" / n for n in
                              ("duplex.ifc", "AC20-FZK-Haus.ifc", "IfcOpenHouse_IFC4.ifc"))
                  if p.exists()]
        tmp = Path(tempfile.mkdtemp(prefix="bench_ifc_"))
        t0 = time.perf_counter()
        models.append(synthetic_office(tmp / "synthetic_office.ifc"))
        synth_s = time.perf_counter() - t0
    else:
        synth_s = None
    header(f"bench_ifc: ifc_to_maps stages in seconds (median of {args.repeats}), "
           f"{args.threads} geometry thread(s)")
    if synth_s is not None:
        print(f"# writing the synthetic office: {synth_s:.3f} s")
    print(f"{'model':<26} {'st':>3} {'cells':>9} " + " ".join(f"{k:>8}" for k in STAGES))
    for path in models:
        bench_model(path, args.repeats, args.threads)


if __name__ == "__main__":
    main()
