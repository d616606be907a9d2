"""The ``ifc2ogm`` subcommand: IFC model -> one ROS map per storey (+ merged map, previews).

A thin layer over :func:`~ogm2pgbm_jax.bim.ifc_to_maps` and :func:`~ogm2pgbm_jax.bim.write_maps`;
user errors are :class:`~ogm2pgbm_jax.errors.Ogm2PgbmError` and become one line from the main
CLI.  Progress goes to stderr, the summary to stdout.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from ..errors import ParameterError
from ..bim.defaults import (DEFAULT_OBSTACLE_CLASSES, GEOMETRY_LIBRARIES, GEOMETRY_LIBRARY,
                       LIDAR_HEIGHT)

SYNTHETIC_NAME = "synthetic_office.ifc"


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_ifc2ogm(args: argparse.Namespace) -> int:
    """Handler of ``ogm2pgbm-jax ifc2ogm``."""
    from .._fileio import check_output_dir
    from ..bim.output import write_maps

    out = check_output_dir(Path(args.output))
    model = args.model
    if model is None:
        from ..bim.synthetic import synthetic_office

        model = out / SYNTHETIC_NAME
        if not model.exists():
            _progress(f"no model given: writing the built-in synthetic office to {model}")
            synthetic_office(model)
    with warnings.catch_warnings():  # the storey warnings are printed below, one line each
        warnings.filterwarnings("ignore", message=r"storey .* of its mapped cells are obstacles")
        maps = _convert(args, model)
    files = write_maps(maps, out, preview=args.preview)
    _report(maps, model, out, files)
    return 0


def _convert(args: argparse.Namespace, model: Path):
    from ..bim.convert import ifc_to_maps

    return ifc_to_maps(
        model,
        resolution=args.resolution,
        cut_height=args.cut_height,
        storeys=args.storey,
        merge=args.merge,
        include=args.include or (),
        exclude=args.exclude or (),
        floor_normal=args.floor_normal,
        margin=args.margin,
        num_threads=args.threads,
        geometry_library=args.geometry_library,
        progress=_progress,
    )


def _report(maps, model: Path, out: Path, files: list) -> None:
    fr = maps.frame
    print(f"model       {model} ({maps.schema}, {maps.unit_scale:g} m per unit)")
    print(f"frame       {fr.shape[1]} x {fr.shape[0]} cells at {fr.resolution:g} m/cell, "
          f"origin ({fr.origin[0]:g}, {fr.origin[1]:g}) m, shared by all maps")
    for m in maps.storeys:
        c = m.counts
        extra = f", {len(m.ramps)} slanted region(s) cut parallel" if m.ramps else ""
        print(f"storey      {m.name!r} -> {m.slug}.yaml: elevation {m.elevation:.3f} m, cut at "
              f"{m.cut_z:.3f} m; {c['free']} free, {c['occupied']} occupied, {c['unknown']} "
              f"unknown cells{extra}")
    for s in maps.skipped:
        print(f"skipped     {s.storey.name!r}: {s.reason}")
    if maps.merged is not None:
        print(f"merged      {', '.join(repr(n) for n in maps.merged_from)} -> merged.yaml")
    t = maps.timings
    print(f"time        {t['total']:.2f} s (geometry {t['geometry']:.2f} s, cutting and "
          f"rasterising {t['storeys']:.2f} s)")
    print(f"wrote       {len(files)} files to {out}/")
    for note in maps.warnings:
        print(f"ogm2pgbm-jax: warning: {note}", file=sys.stderr)


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``ifc2ogm`` to the ``ogm2pgbm-jax`` command."""
    p = subparsers.add_parser(
        "ifc2ogm",
        help="cut an IFC model into ROS occupancy grid maps, one per storey",
        description=(
            "Cut a BIM model (IFC2X3 / IFC4, any length unit; maps are in metres) with a "
            "plane CUT_HEIGHT above each storey's floor. Permanent structure (walls, "
            "columns, curtain walls, stairs, railings, proxies, slabs, ramps) becomes "
            "obstacle (PGM 0); a second cut with the doors, windows and spaces closes the "
            "envelope and decides what is inside (free, 254) and outside (unknown, 205); "
            "window openings never become free space. Slanted floors (ramps) are cut "
            "parallel to themselves. All maps share one frame (origin, resolution, size). "
            "Writes OUTDIR/<storey>.pgm + .yaml per storey, OUTDIR/storeys.json "
            "(names, elevations, cut heights, files, cell counts, skipped storeys) and, "
            "with --merge / --preview, merged.pgm/.yaml and PNGs. Without MODEL the built-in "
            "synthetic office (two storeys, a ramp) is written to OUTDIR/"
            f"{SYNTHETIC_NAME} and converted."
        ),
    )
    p.add_argument("model", type=Path, nargs="?", default=None, metavar="MODEL.ifc",
                   help="IFC file (default: the built-in synthetic office)")
    p.add_argument("-o", "--output", default="ifc_maps", metavar="OUTDIR",
                   help="output folder (default: ifc_maps)")
    p.add_argument("--resolution", type=float, default=0.05, metavar="R",
                   help="map resolution in metres per cell (default 0.05)")
    p.add_argument("--cut-height", type=float, default=LIDAR_HEIGHT, metavar="H",
                   help="height of the cut above each storey's floor in metres (default "
                        f"{LIDAR_HEIGHT:g}, the LiDAR height of the simulated robot); must be "
                        "below the storey's height")
    p.add_argument("--storey", nargs="+", default=None, metavar="NAME",
                   help="only these storeys (name, file slug or GlobalId); default: all, "
                        "skipping storeys where nothing is cut")
    p.add_argument("--merge", action="store_true",
                   help="also write merged.pgm/.yaml combining the storeys (their footprints "
                        "must not overlap, e.g. split levels)")
    p.add_argument("--include", nargs="+", default=None, metavar="CLASS",
                   help="IFC classes to add to the obstacle layer (e.g. IfcFurnishingElement "
                        "IfcDoor); default obstacle classes: "
                        + ", ".join(DEFAULT_OBSTACLE_CLASSES))
    p.add_argument("--exclude", nargs="+", default=None, metavar="CLASS",
                   help="IFC classes to leave out of the obstacle layer (e.g. IfcRailing)")
    p.add_argument("--floor-normal", type=float, nargs=3, default=None,
                   metavar=("NX", "NY", "NZ"),
                   help="cut every storey parallel to the plane with this normal (through the "
                        "storey's placement point) instead of detecting slanted floors; "
                        "nz must be > 0.707")
    p.add_argument("--preview", action="store_true",
                   help="also write a PNG of every map (OUTDIR/<storey>.png, merged.png)")
    p.add_argument("--margin", type=float, default=1.0, metavar="M",
                   help="unknown border around the model in metres (default 1)")
    p.add_argument("--threads", type=int, default=1, metavar="N",
                   help="geometry threads of IfcOpenShell (default 1)")
    p.add_argument("--geometry-library", default=GEOMETRY_LIBRARY, choices=GEOMETRY_LIBRARIES,
                   help=f"IfcOpenShell geometry kernel (default {GEOMETRY_LIBRARY})")
    p.set_defaults(func=run_ifc2ogm)
    return p
