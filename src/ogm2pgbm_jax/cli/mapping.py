"""``ogm2pgbm-jax mapping``: a ROS occupancy grid map from a log whose poses are known."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

from ..errors import ParameterError


def _time_range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START:END in seconds, got {text!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise argparse.ArgumentTypeError(f"expected START < END, got {text!r}")
    return lo, hi


def _check_map_output(path: Path, inputs: list[Path]) -> None:
    from .._fileio import check_output_dir

    if path.suffix.lower() not in (".yaml", ".yml"):
        raise ParameterError(f"{path}: the map's name must end in .yaml (the .pgm is written "
                             "beside it)")
    if path.is_dir():
        raise ParameterError(f"map output {path} is a folder; give MAP.yaml")
    check_output_dir(path.parent if str(path.parent) else Path("."), "map folder")
    written = {path.resolve(), path.with_suffix(".pgm").resolve()}
    for p in inputs:
        if p.resolve() in written:
            raise ParameterError(f"map output {path} would overwrite the input {p}")


def render_scan_map(scan_map: Any, sequence: Any, path: Path, alignment: float,
                    every: int | None = None) -> None:
    """The map, the laser's path and the end points of every ``every``-th scan (red): where
    the walls line up with the log's own scans, the dots lie on the black cells."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from .._fileio import atomic_write

    grid = scan_map.grid
    shade = np.full(grid.shape, 0.8)
    shade[grid.free] = 1.0
    shade[grid.occupied] = 0.0
    x0, y0 = grid.origin[0], grid.origin[1]
    extent = (x0, x0 + grid.width * grid.resolution, y0, y0 + grid.height * grid.resolution)
    n = len(scan_map.scan_indices)
    every = every or max(1, n // 60)
    pick = np.arange(0, n, every)
    poses = scan_map.laser_poses
    r = sequence.ranges[scan_map.scan_indices[pick]].astype(np.float64)
    ok = np.isfinite(r) & (r <= scan_map.max_range)
    heading = poses[pick, 2:3] + sequence.lidar.angles[None, :]
    ex = (poses[pick, 0:1] + r * np.cos(heading))[ok]
    ey = (poses[pick, 1:2] + r * np.sin(heading))[ok]
    fig, ax = plt.subplots(figsize=(8, 8 * grid.height / max(grid.width, 1) + 0.6), dpi=150)
    ax.imshow(shade, cmap="gray", vmin=0, vmax=1, origin="lower", extent=extent,
              interpolation="nearest")
    ax.plot(poses[:, 0], poses[:, 1], color="tab:blue", lw=0.6, label="laser path")
    ax.scatter(ex, ey, s=0.6, color="tab:red", linewidths=0,
               label=f"end points of every {every}th scan")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.set_title(f"{sequence.name}: {n} scans at {grid.resolution:g} m/cell, poses from "
                 f"{scan_map.poses}\n{100 * alignment:.1f} % of the end points within 2 cells "
                 "of an occupied cell", fontsize=9)
    ax.legend(loc="upper right", fontsize=7, markerscale=8, framealpha=0.9)
    fig.tight_layout()
    with atomic_write(path) as f:
        fig.savefig(f, format="png")
    plt.close(fig)


def _cmd_mapping(args: argparse.Namespace) -> int:
    from ..maps.io import save_map
    from ..progress import Progress
    from ..sim.load import load_sequence
    from ..mapping.build import endpoint_alignment, map_from_scans

    if not (args.resolution > 0 and math.isfinite(args.resolution)):
        raise ParameterError(f"--resolution must be > 0 m, got {args.resolution:g}")
    if args.max_range is not None and not (args.max_range > 0 and math.isfinite(args.max_range)):
        raise ParameterError(f"--max-range must be > 0 m, got {args.max_range:g}")
    if args.max_scans is not None and args.max_scans < 1:
        raise ParameterError(f"--max-scans must be >= 1, got {args.max_scans}")
    out = Path(args.output)
    inputs = [Path(args.log)]
    poses: Any = args.poses
    if poses not in ("log", "odometry"):
        poses = Path(poses)
        if not poses.is_file():
            raise ParameterError(f"--poses {poses}: not 'log', 'odometry' or a TUM file")
        inputs.append(poses)
    _check_map_output(out, inputs)
    preview = None if args.no_preview else (
        Path(args.preview) if args.preview else out.with_name(out.stem + "_preview.png"))
    if preview is not None and preview.resolve() in {p.resolve() for p in inputs}:
        raise ParameterError(f"--preview {preview} would overwrite an input")
    t0 = time.perf_counter()
    seq = load_sequence(args.log)
    with Progress(100, "mapping", "%", enabled=not args.no_progress) as bar:
        done = [0.0]

        def progress(k: int, total: int) -> None:
            bar.update(100.0 * k / total - done[0])
            done[0] = 100.0 * k / total

        scan_map = map_from_scans(seq, poses, args.resolution, max_range=args.max_range,
                                  time_range=args.time_range, max_scans=args.max_scans,
                                  p_hit=args.p_hit, p_miss=args.p_miss, progress=progress)
    grid = scan_map.grid
    align = endpoint_alignment(grid, seq, scan_map.laser_poses, scan_map.scan_indices)
    save_map(grid, out)
    written = [str(out), str(out.with_suffix(".pgm"))]
    if preview is not None:
        render_scan_map(scan_map, seq, preview, align)
        written.append(str(preview))
    n = len(scan_map.scan_indices)
    print(f"map         {grid.width} x {grid.height} cells at {grid.resolution:g} m, origin "
          f"({grid.origin[0]:.3f}, {grid.origin[1]:.3f}); {grid.occupied.sum()} occupied, "
          f"{grid.free.sum()} free")
    print(f"scans       {n} of {seq.num_scans} (t = {seq.scan_stamps[scan_map.scan_indices[0]]:.2f}"
          f"..{seq.scan_stamps[scan_map.scan_indices[-1]]:.2f} s), poses from {scan_map.poses}, "
          f"no-return beams free up to {scan_map.max_range:g} m")
    print(f"alignment   {100 * align:.1f} % of the scans' end points within 2 cells of an "
          "occupied cell")
    print(f"wrote       {', '.join(written)} in {time.perf_counter() - t0:.1f} s")
    return 0


def register(subparsers: Any) -> None:
    """Add ``mapping`` to the ``ogm2pgbm-jax`` command."""
    from ..mapping.defaults import DEFAULT_MAX_RANGE, P_HIT, P_MISS

    p = subparsers.add_parser(
        "mapping",
        help="build an occupancy grid map from a log whose poses are known",
        description=(
            "Build a ROS occupancy grid map (MAP.yaml + MAP.pgm) from the scans of a log at "
            "known poses: a CARMEN log (.log/.clf/.gz; its poses are the corrected reference "
            "poses in the corrected logs), a ROS bag or a sequence directory. Every beam is "
            "traced through the grid (log-odds: the cells it passes are seen free, the cell it "
            "ends in occupied; a beam without a return is free up to --max-range). Writes a "
            "preview with the scans' end points on the map, where a person can see that the "
            "walls line up. Use --time-range to map from part of a log and localize in "
            "another part."),
    )
    p.add_argument("log", metavar="LOG", help="CARMEN log, ROS bag or sequence directory")
    p.add_argument("-o", "--output", required=True, metavar="MAP.yaml",
                   help="the map to write (the .pgm goes beside it)")
    p.add_argument("--resolution", type=float, default=0.05, metavar="R",
                   help="metres per cell (default 0.05)")
    p.add_argument("--poses", default="log", metavar="log|odometry|TUM",
                   help="the poses of the scans: 'log' (the log's reference poses, default), "
                        "'odometry', or a TUM trajectory file (stamps since the log's start or "
                        "Unix time; they must cover the scans)")
    p.add_argument("--time-range", type=_time_range, default=None, metavar="START:END",
                   help="map from the scans between these seconds since the log's start only")
    p.add_argument("--max-scans", type=int, default=None, metavar="N",
                   help="stop after N scans (of the time range)")
    p.add_argument("--max-range", type=float, default=None, metavar="M",
                   help="metres a beam without a return is traced free; longer readings count "
                        f"as no return (default: the scanner's range, at most "
                        f"{DEFAULT_MAX_RANGE:g} m)")
    p.add_argument("--p-hit", type=float, default=P_HIT, metavar="P",
                   help=f"probability that a beam's end cell is occupied (default {P_HIT:g})")
    p.add_argument("--p-miss", type=float, default=P_MISS, metavar="P",
                   help=f"probability that a cell a beam passes is occupied (default "
                        f"{P_MISS:g})")
    p.add_argument("--preview", default=None, metavar="PNG",
                   help="the preview figure (default: MAP_preview.png beside the map)")
    p.add_argument("--no-preview", action="store_true", help="write no preview")
    p.add_argument("--no-progress", action="store_true", help="no progress lines")
    p.set_defaults(func=_cmd_mapping)
