"""The ``ogm2pgbm-jax`` command: parse -> library call -> files.

Every subcommand is a thin layer over a library function.  Errors a user can fix
(:class:`~ogm2pgbm_jax.errors.Ogm2PgbmError`) print one line and exit 1, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any


from .._version import __version__
from ..errors import Ogm2PgbmError, ParameterError
from . import bim as _bim, evaluate as _evaluate, localize as _localize, mapping as _mapping, sim as _sim


# --------------------------------------------------------------------------------------
# map-info
# --------------------------------------------------------------------------------------
def map_info(grid) -> dict[str, Any]:
    """Summary of an :class:`OccupancyGrid`: sizes, origin, cell counts, free-space bounds.

    Counts follow map_server's values: free = 0, occupied = 100, unknown = -1; ``other``
    counts the intermediate values of a scale-mode map.
    """
    import numpy as np

    from ..maps.grid import grid_to_world

    data = grid.data
    free = data == 0
    counts = {
        "free": int(free.sum()),
        "occupied": int((data == 100).sum()),
        "unknown": int((data == -1).sum()),
    }
    counts["other"] = int(data.size - sum(counts.values()))
    info: dict[str, Any] = {
        "width_cells": grid.width,
        "height_cells": grid.height,
        "width_m": grid.width * grid.resolution,
        "height_m": grid.height * grid.resolution,
        "resolution": grid.resolution,
        "origin": list(grid.origin),
        "cells": counts,
        "free_bbox_cells": None,
        "free_bbox_m": None,
    }
    if counts["free"]:
        rows, cols = np.nonzero(free)
        info["free_bbox_cells"] = {
            "row_min": int(rows.min()), "row_max": int(rows.max()),
            "col_min": int(cols.min()), "col_max": int(cols.max()),
        }
        # Exact world bounds of the free cells' squares (all four corners; the origin yaw
        # may rotate the grid against the world axes).
        corners = np.concatenate(
            [np.stack([cols + dc, rows + dr], -1) for dc in (0, 1) for dr in (0, 1)]
        ).astype(np.float64)
        xy = grid_to_world(corners, np.asarray(grid.origin), grid.resolution)
        info["free_bbox_m"] = {
            "x_min": float(xy[:, 0].min()), "x_max": float(xy[:, 0].max()),
            "y_min": float(xy[:, 1].min()), "y_max": float(xy[:, 1].max()),
        }
    return info


def _cmd_map_info(args: argparse.Namespace) -> int:
    from ..maps.io import load_map

    info = map_info(load_map(args.map))
    info["map"] = str(args.map)
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    c = info["cells"]
    print(f"map         {args.map}")
    print(
        f"size        {info['width_cells']} x {info['height_cells']} cells = "
        f"{info['width_m']:.3f} x {info['height_m']:.3f} m"
    )
    print(f"resolution  {info['resolution']:g} m/cell")
    x, y, yaw = info["origin"]
    print(f"origin      x {x:g} m, y {y:g} m, yaw {yaw:g} rad")
    print(
        f"cells       free {c['free']}, occupied {c['occupied']}, unknown {c['unknown']}"
        + (f", other {c['other']}" if c["other"] else "")
    )
    if info["free_bbox_m"]:
        b, bc = info["free_bbox_m"], info["free_bbox_cells"]
        print(
            f"free space  x {b['x_min']:.3f} .. {b['x_max']:.3f} m, y {b['y_min']:.3f} .. "
            f"{b['y_max']:.3f} m (rows {bc['row_min']}..{bc['row_max']}, "
            f"cols {bc['col_min']}..{bc['col_max']})"
        )
    else:
        print("free space  none")
    return 0


# --------------------------------------------------------------------------------------
# demo: the most complete pipeline that exists so far
# --------------------------------------------------------------------------------------
def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_demo(
    out_dir: Path,
    map_path: Path | None = None,
    num_poses: int = 200,
    num_beams: int = 1081,
    fov_deg: float = 270.0,
    max_range: float = 10.0,
    seed: int = 0,
) -> dict[str, Any]:
    """IFC -> OGM -> ROS files -> distance field -> simulated LiDAR scans (JAX) -> preview, then
    the pose-graph map of the same map (``ogm2pgbm`` with its defaults).  Without ``map_path``
    the building is the built-in synthetic office (``bim.synthetic_office``), cut per storey
    and merged (``storeys/`` holds the per-storey maps and previews).

    Writes ``map.pgm`` / ``map.yaml``, ``scans.npz`` (poses, angles, ranges),
    ``preview.png``, ``map.pgbm``, ``map.pbstream``, ``map.bag`` (ROS 1), ``pgbm.png`` and
    ``summary.json`` into ``out_dir``.
    """
    import numpy as np

    import jax

    from .. import sensors
    from ..maps import builtin_map, distance_field, load_map, save_map
    from .._fileio import atomic_write, check_output_dir, write_text_atomic

    if num_poses < 1 or num_beams < 1:
        raise ParameterError("--poses and --beams must be at least 1")
    if not max_range > 0 or not 0 < fov_deg <= 360:
        raise ParameterError("--max-range must be > 0 m and --fov in (0, 360] degrees")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError(f"--seed must be an integer >= 0, got {seed!r}")
    check_output_dir(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if map_path:
        grid = load_map(map_path)
        name = str(map_path)
    else:
        # The tool's default building: the synthetic split-level office, IFC -> OGM.
        from ..bim import ifc_to_maps, synthetic_office

        ifc = synthetic_office(out_dir / "synthetic_office.ifc")
        maps = ifc_to_maps(ifc, merge=True)
        maps.write(out_dir / "storeys", preview=True)
        grid = maps.merged
        name = f"{ifc.name} (IFC -> OGM, storeys merged)"
    _progress(f"[1/5] map: {name}, {grid.width} x {grid.height} cells at {grid.resolution:g} m")
    save_map(grid, out_dir / "map.yaml")

    _progress("[2/5] distance field")
    dist = distance_field(grid, max_dist=2.0)

    _progress(f"[3/5] ray casting {num_poses} scans x {num_beams} beams")
    rng = np.random.default_rng(seed)
    free = np.argwhere(grid.free & (dist > 0.3))
    if len(free) == 0:
        raise ParameterError(f"{name}: no free cell 0.3 m away from obstacles to place a robot")
    cells = free[rng.integers(0, len(free), num_poses)]
    poses = np.c_[grid.cell_centers(cells[:, 0], cells[:, 1]), rng.uniform(-np.pi, np.pi, num_poses)]
    half = np.deg2rad(fov_deg) / 2
    angles = np.linspace(-half, half, num_beams, endpoint=fov_deg < 360)
    rcm = sensors.ray_cast_map(grid)
    cast = jax.jit(sensors.cast_rays, static_argnames=("max_range",))
    t0 = time.perf_counter()
    ranges = np.asarray(jax.block_until_ready(cast(rcm, poses, angles, max_range)))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(cast(rcm, poses, angles, max_range))
    again = time.perf_counter() - t0
    with atomic_write(out_dir / "scans.npz") as f:
        np.savez_compressed(f, poses=poses, angles=angles, ranges=ranges)

    _progress("[4/5] preview")
    _preview(grid, poses, angles, ranges, max_range, out_dir / "preview.png")

    _progress("[5/5] pose-graph map (ogm2pgbm)")
    pg = run_ogm2pgbm(out_dir / "map.yaml", out_dir / "map.pgbm", out_dir / "map.pbstream",
                      out_dir / "map.bag", out_dir / "pgbm.png")
    summary = {
        "version": __version__,
        "map": name,
        "size_cells": [grid.width, grid.height],
        "resolution": grid.resolution,
        "num_scans": num_poses,
        "num_beams": num_beams,
        "max_range_m": max_range,
        "mean_range_m": float(ranges.mean()),
        "fraction_max_range": float((ranges >= max_range).mean()),
        "raycast_first_call_s": first,
        "raycast_s": again,
        "ns_per_ray": again / ranges.size * 1e9,
        "device": str(jax.devices()[0]),
        "pgbm": {k: pg[k] for k in ("nodes", "submaps", "constraints", "path_length_m",
                                    "coverage", "time_s")},
        "files": ([] if map_path else ["synthetic_office.ifc", "storeys/"])
        + ["map.yaml", "map.pgm", "scans.npz", "summary.json", "preview.png",
           "map.pgbm", "map.pbstream", "map.bag", "pgbm.png"],
    }
    write_text_atomic(out_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def _preview(grid, poses, angles, ranges, max_range, path: Path) -> None:
    import numpy as np

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .._fileio import atomic_write
    from ..maps.grid import grid_to_world

    img = np.full(grid.shape, 0.5)
    img[grid.free] = 1.0
    img[grid.occupied] = 0.0
    corners = grid_to_world(
        np.array([[0.0, 0.0], [grid.width, grid.height]]), np.asarray(grid.origin), grid.resolution
    )
    fig, ax = plt.subplots(figsize=(9, 9 * grid.height / max(grid.width, 1) + 0.5))
    ax.imshow(
        img, cmap="gray", origin="lower", vmin=0, vmax=1,
        extent=(corners[0, 0], corners[1, 0], corners[0, 1], corners[1, 1]),
    )
    for i in range(min(3, len(poses))):
        x, y, yaw = poses[i]
        hit = ranges[i] < max_range
        ends = np.stack([x + ranges[i] * np.cos(yaw + angles), y + ranges[i] * np.sin(yaw + angles)], -1)
        ax.plot([x] * 2, [y] * 2, "o", color=f"C{i}", ms=6)
        ax.scatter(ends[hit, 0], ends[hit, 1], s=2, color=f"C{i}", label=f"scan {i}: {hit.sum()} hits")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("simulated LiDAR scans (JAX ray casting)")
    ax.legend(loc="upper right", fontsize=8)
    with atomic_write(path) as f:
        fig.savefig(f, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def _cmd_demo(args: argparse.Namespace) -> int:
    summary = run_demo(
        Path(args.output), args.map, args.poses, args.beams, args.fov, args.max_range, args.seed
    )
    print(
        f"wrote {args.output}/: {', '.join(summary['files'])}\n"
        f"{summary['num_scans']} scans x {summary['num_beams']} beams, mean range "
        f"{summary['mean_range_m']:.2f} m, {summary['ns_per_ray']:.1f} ns per ray after JIT "
        f"on {summary['device']}\n"
        f"pose-graph map: {summary['pgbm']['nodes']} nodes, {summary['pgbm']['submaps']} submaps, "
        f"{sum(summary['pgbm']['constraints'].values())} constraints, coverage "
        f"{100 * summary['pgbm']['coverage']:.2f} %, {summary['pgbm']['time_s']:.1f} s"
    )
    return 0


# --------------------------------------------------------------------------------------
# ogm2pgbm
# --------------------------------------------------------------------------------------
def _check_writable(path: Path, what: str) -> None:
    """Fail before the work starts when ``path`` cannot be written."""
    parent = path.parent if str(path.parent) else Path(".")
    if path.exists() and path.is_dir() and what != "bag":
        raise ParameterError(f"{what} output {path} is a directory; give a file name")
    probe = parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise ParameterError(f"cannot write {what} output {path}: {probe} is not a writable folder")


def run_ogm2pgbm(
    map_path: Path | None,
    output: Path,
    pbstream: Path | None = None,
    bag: Path | None = None,
    preview: Path | None = None,
    config: Path | None = None,
    lidar_overrides: dict[str, Any] | None = None,
    overrides: dict[str, Any] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """MAP.yaml -> .pgbm (+ .pbstream, ROS bag, preview); returns the summary."""
    import numpy as np

    from ..maps import builtin_map, load_map
    from ..pgbm.builder import PgbmConfig, ogm_to_pgbm
    from ..pgbm.io import save_pgbm
    from ..progress import Progress
    from ..sensors.lidar import LidarSpec

    t0 = time.perf_counter()
    outputs = [(output, "pgbm"), (pbstream, "pbstream"), (bag, "bag"), (preview, "preview")]
    for path, what in outputs:
        if path is not None:
            _check_writable(path, what)
    cfg = PgbmConfig.from_yaml(config) if config else PgbmConfig()
    if lidar_overrides:
        spec = cfg.lidar.to_dict()
        if "fov_deg" in lidar_overrides or "num_beams" in lidar_overrides:
            fov = lidar_overrides.get("fov_deg",
                                      np.degrees(spec["angle_increment"] * (spec["num_beams"] - 1)))
            beams = lidar_overrides.get("num_beams", spec["num_beams"])
            lidar = LidarSpec.from_fov(beams, fov, lidar_overrides.get("range_max",
                                                                       spec["range_max"]),
                                       spec["range_min"], name="custom")
        else:
            spec.update(lidar_overrides)
            lidar = LidarSpec(**spec)
        cfg = PgbmConfig.from_dict({**cfg.to_dict(), "lidar": lidar.to_dict(), **(overrides or {})})
    elif overrides:
        cfg = PgbmConfig.from_dict({**cfg.to_dict(), **overrides})
    grid = load_map(map_path) if map_path else builtin_map()
    name = str(map_path) if map_path else "built-in office map"
    _progress(f"map: {name}, {grid.width} x {grid.height} cells at {grid.resolution:g} m")
    # A line per stage, and in a log file a timer line at least every 30 s between them.
    with Progress(1, "ogm2pgbm", "map", bar=False, enabled=progress) as bar:
        pgbm = ogm_to_pgbm(grid, config=cfg, where=name, source={"map_file": name},
                           progress=lambda msg: (_progress(msg), bar.note(msg.split(":")[0])))
        bar.update()
    files = [str(save_pgbm(pgbm, output))]
    if pbstream is not None:
        from ..pgbm.pbstream import write_pbstream

        write_pbstream(pgbm, pbstream)
        files.append(str(pbstream))
    if bag is not None:
        from ..pgbm.rosbag import write_bag

        write_bag(pgbm, bag)
        files.append(str(bag))
    if preview is not None:
        from ..pgbm.preview import render_preview

        render_preview(grid, pgbm, preview, title=f"{Path(name).name}: PGBM")
        files.append(str(preview))
    counts = pgbm.constraint_counts()
    return {
        "map": name,
        "nodes": pgbm.num_nodes,
        "trajectories": pgbm.num_trajectories,
        "submaps": len(pgbm.submaps),
        "constraints": counts,
        "path_length_m": pgbm.path_length(),
        "coverage": pgbm.source["coverage"],
        "regions": pgbm.source["regions"],
        "lidar": f"{cfg.lidar.num_beams} beams, {_fov_deg(cfg.lidar):.1f} deg, "
                 f"{cfg.lidar.range_max:g} m",
        "timings": pgbm.source["timings"],
        "time_s": time.perf_counter() - t0,
        "files": files,
    }


def _fov_deg(lidar) -> float:
    import numpy as np

    full = lidar.num_beams * lidar.angle_increment
    span = (lidar.num_beams - 1) * lidar.angle_increment
    return 360.0 if abs(full - 2 * np.pi) < 1e-9 else float(np.degrees(span))


def _cmd_ogm2pgbm(args: argparse.Namespace) -> int:
    lidar = {}
    if args.beams is not None:
        lidar["num_beams"] = args.beams
    if args.fov is not None:
        lidar["fov_deg"] = args.fov
    if args.max_range is not None:
        lidar["range_max"] = args.max_range
    overrides = {}
    if args.largest_region:
        overrides["regions"] = "largest"
    if args.keep_outside:
        overrides["leak"] = "keep"
    out = Path(args.output) if args.output else (
        Path(args.map).with_suffix(".pgbm").name if args.map else Path("builtin.pgbm"))
    s = run_ogm2pgbm(args.map, Path(out), args.pbstream, args.bag, args.preview, args.config,
                     lidar, overrides, progress=not args.no_progress)
    c = s["constraints"]
    print(f"nodes        {s['nodes']} in {s['trajectories']} trajectory(ies)")
    print(f"submaps      {s['submaps']}")
    print(f"constraints  {c['INTRA_SUBMAP'] + c['INTER_SUBMAP']} "
          f"({c['INTRA_SUBMAP']} INTRA_SUBMAP, {c['INTER_SUBMAP']} INTER_SUBMAP)")
    print(f"path         {s['path_length_m']:.1f} m")
    print(f"coverage     {100 * s['coverage']:.2f} % of the free cells seen")
    print(f"lidar        {s['lidar']}")
    print(f"time         {s['time_s']:.2f} s (ray casting {s['timings']['raycast_s']:.2f} s "
          "with JIT)")
    print(f"wrote        {', '.join(s['files'])}")
    return 0


# --------------------------------------------------------------------------------------
# configs
# --------------------------------------------------------------------------------------
def _cmd_configs(args: argparse.Namespace) -> int:
    from ..configfiles import config_path, list_configs

    if args.name:
        path = config_path(args.name)
        print(f"# {path}")
        print(path.read_text(encoding="utf-8"), end="")
        return 0
    configs = list_configs()
    pad = max(len(c.name) for c in configs) + 2
    for c in configs:
        print(f"{c.name:<{pad}}{c.description}")
        if c.use:
            print(" " * pad + f"use: {c.use}")
    print(f"\n{len(configs)} built-in configs in {configs[0].path.parent}; "
          "`ogm2pgbm-jax configs NAME` prints one (copy it to edit)")
    return 0


# --------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ogm2pgbm-jax",
        description=(
            "BIM models -> occupancy grid maps -> pose-graph maps, and fast 2D LiDAR "
            "localization in JAX. Units: metres, radians unless an option says degrees."
        ),
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser(
        "map-info",
        help="summarize a ROS map (YAML + image)",
        description=(
            "Load a ROS map_server map (YAML + PGM/PNG) with map_server's rules and print its "
            "size in cells and metres, resolution (m/cell), origin (x m, y m, yaw rad), the "
            "counts of free (0) / occupied (100) / unknown (-1) cells and the bounding box of "
            "the free space in cells and in metres."
        ),
    )
    p.add_argument("map", type=Path, metavar="MAP.yaml", help="map_server YAML file")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=_cmd_map_info)

    p = sub.add_parser(
        "demo",
        help="run the current pipeline on the built-in building (or your map)",
        description=(
            "The most complete pipeline so far: write the built-in synthetic office as IFC and "
            "cut it into per-storey occupancy grid maps (merged into one), or load MAP.yaml; "
            "write it as map.yaml + map.pgm, simulate LiDAR scans at random free poses with "
            "the JAX ray caster (scans.npz, preview.png), and build its pose-graph map "
            "(map.pgbm, map.pbstream, map.bag, pgbm.png); summary.json sums it up. All in OUTDIR."
        ),
    )
    p.add_argument("-o", "--output", default="demo_out", metavar="OUTDIR",
                   help="output folder (default: demo_out)")
    p.add_argument("--map", type=Path, default=None, metavar="MAP.yaml",
                   help="a map_server YAML instead of the built-in synthetic building")
    p.add_argument("--poses", type=int, default=200, help="number of scans (default 200)")
    p.add_argument("--beams", type=int, default=1081,
                   help="beams per scan (default 1081, the Hokuyo UST-10LX)")
    p.add_argument("--fov", type=float, default=270.0, help="field of view in degrees (default 270)")
    p.add_argument("--max-range", type=float, default=10.0, help="max range in metres (default 10)")
    p.add_argument("--seed", type=int, default=0, help="random seed for the poses (default 0)")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser(
        "ogm2pgbm",
        help="build a pose-graph map (.pgbm, .pbstream, ROS bag) from a ROS map",
        description=(
            "Turn an occupancy grid map into a pose-graph-based map: skeleton of the free "
            "space, wavefront coverage path, simulated LiDAR scans along it (JAX ray casting, "
            "noise-free), Cartographer-style submaps (0.05 m, hit 0.55 / miss 0.49) and "
            "INTRA/INTER_SUBMAP constraints with exact relative poses. Writes the native .pgbm "
            "and optionally a Cartographer .pbstream, a ROS bag of /scan, /odom, /tf and a "
            "preview PNG. A map whose outside is painted free is detected and only the "
            "building is covered. All options of the pipeline can be set in a YAML file "
            "(--config; keys = the fields of ogm2pgbm_jax.pgbm.PgbmConfig)."
        ),
    )
    p.add_argument("map", type=Path, nargs="?", default=None, metavar="MAP.yaml",
                   help="map_server YAML (default: the built-in office map)")
    p.add_argument("-o", "--output", type=Path, default=None, metavar="MAP.pgbm",
                   help="native pose-graph map file (default: MAP.pgbm in the current folder)")
    p.add_argument("--pbstream", type=Path, default=None, metavar="F.pbstream",
                   help="also write a Cartographer .pbstream (format version 2)")
    p.add_argument("--bag", type=Path, default=None, metavar="F",
                   help="also write a ROS bag: F.bag = ROS 1, F.mcap or a folder = ROS 2 (MCAP)")
    p.add_argument("--preview", type=Path, default=None, metavar="PNG",
                   help="draw submaps, nodes and constraints over the map")
    p.add_argument("--config", type=Path, default=None, metavar="NAME|YAML",
                   help="pipeline options (robot radius, motion filter, submap size, lidar ...): "
                        "a YAML file or a built-in name (reference_laser)")
    p.add_argument("--beams", type=int, default=None,
                   help="LiDAR beams (default 1081, Hokuyo UST-10LX; 360 = the reference)")
    p.add_argument("--fov", type=float, default=None,
                   help="LiDAR field of view in degrees (default 270)")
    p.add_argument("--max-range", type=float, default=None,
                   help="LiDAR max range in metres (default 10)")
    p.add_argument("--largest-region", action="store_true",
                   help="cover only the largest free region (default: one trajectory each)")
    p.add_argument("--keep-outside", action="store_true",
                   help="cover free space outside the building too (no leak detection)")
    p.add_argument("--no-progress", action="store_true",
                   help="no timer lines (default: in a log file, one at least every 30 s)")
    p.set_defaults(func=_cmd_ogm2pgbm)

    p = sub.add_parser(
        "configs",
        help="list the built-in parameter files (or print one)",
        description=(
            "The parameter files installed with the package: the paper's AMCL and GMCL "
            "settings, recovery variants, nav2's defaults, the GBL's, the simulator's and the "
            "reference laser's. Every --config / --gbl-config option and og.amcl(...), "
            "og.gmcl(...) take their names (a file of that name in the working folder wins). "
            "Without NAME: one line each, with the option it goes with; with NAME: its text."
        ),
    )
    p.add_argument("name", nargs="?", default=None, metavar="NAME",
                   help="print this config (e.g. amcl_paper)")
    p.set_defaults(func=_cmd_configs)

    # The subsystems' commands (cli/<name>.py): each module has register(subparsers), and its
    # handlers take the parsed args and return an exit code.
    for module in (_bim, _sim, _mapping, _localize, _evaluate):
        module.register(sub)
    return parser


def _enable_compilation_cache() -> None:
    """Keep compiled JAX kernels on disk between runs (``OGM2PGBM_JAX_CACHE``: a folder, or
    ``0`` to switch the cache off; default ``~/.cache/ogm2pgbm_jax/xla``)."""
    where = os.environ.get("OGM2PGBM_JAX_CACHE", str(Path.home() / ".cache" / "ogm2pgbm_jax" / "xla"))
    if where in ("", "0", "off", "no"):
        return
    try:
        import jax

        jax.config.update("jax_compilation_cache_dir", where)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    except Exception:  # an old JAX without the option, or an unwritable home: no cache
        pass


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command != "map-info":
        _enable_compilation_cache()
    previous = warnings.showwarning
    warnings.showwarning = _show_warning
    try:
        return int(args.func(args) or 0)
    except Ogm2PgbmError as exc:
        print(f"ogm2pgbm-jax: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("ogm2pgbm-jax: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = previous


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning of ours (a ``UserWarning``: a repaired log, a storey map that is mostly
    obstacle) as one line, without the source line Python would print under it."""
    stream = file or sys.stderr
    if issubclass(category, UserWarning):
        print(f"ogm2pgbm-jax: warning: {message}", file=stream)
    else:
        stream.write(warnings.formatwarning(message, category, filename, lineno, line))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
