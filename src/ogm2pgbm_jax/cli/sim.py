"""``ogm2pgbm-jax simulate`` and ``ogm2pgbm-jax sequence``: thin layers over :mod:`.pipeline`
and the sequence readers / writers."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from ..errors import ParameterError

_WORLDS_HELP = "empty (the BIM map), reality (furnished office), disaster (large deviations)"


def _progress_bars(enabled: bool):
    """A ``progress(label, stage, fraction)`` callback reporting one stage at a time: a bar on
    a terminal, else a line at least every 30 s (:class:`~ogm2pgbm_jax.progress.Progress`)."""
    if not enabled:
        return None, lambda: None
    from ..progress import Progress

    current: dict[tuple[str, str], Progress] = {}

    def progress(label: str, stage: str, fraction: float) -> None:
        key = (label, stage)
        bar = current.get(key)
        if bar is None:
            close()
            bar = current[key] = Progress(100, f"{label} {stage}", "%")
        bar.update(100 * fraction - bar.done)

    def close() -> None:
        for bar in current.values():
            bar.close()
        current.clear()

    return progress, close


def _load_bim(path: Path | None):
    from ..maps import builtin_map, load_map

    if path is None or str(path) == "builtin":
        return builtin_map(), "built-in office map"
    return load_map(path), str(path)


def _config(args: argparse.Namespace):
    from ..sim.pipeline import SimConfig

    base = SimConfig.from_yaml(args.config).to_dict() if args.config else {}
    for key, value in (("world", args.world), ("num_agents", args.agents),
                       ("agent_mode", args.agent_mode), ("seed", args.seed),
                       ("duration", args.duration)):
        if value is not None:
            base[key] = value
    return SimConfig.from_dict(base, where=str(args.config) if args.config else "options")


def _check_output(path: Path) -> None:
    from .._fileio import check_output_dir

    check_output_dir(path, "output sequence folder")


def _summary_line(s: dict[str, Any]) -> str:
    t = s["timings"]
    return (f"{s['name']:<8} {s['world']:<9} agents {s['agents']:>2}  overlap {s['overlap']:.3f}  "
            f"rooms {s['rooms_visited']}/{s['rooms_reachable']}  path {s['path_length_m']:6.1f} m  "
            f"scans {s['scans']}  time {sum(t.values()):5.1f} s (scans {t.get('scans', 0):.1f} s)")


def _cmd_simulate(args: argparse.Namespace) -> int:
    from ..sim.bagio import write_sequence_bag
    from ..sim.pipeline import run_suite, save_simulation, simulate, summarize

    t_start = time.perf_counter()
    cfg = _config(args)   # validates world, duration, seed ... before any work
    out = Path(args.output)
    _check_output(out)
    bim, name = _load_bim(args.map)
    progress, close = _progress_bars(not args.no_progress)
    bag_kind = args.bag
    if args.suite:
        preview_dir = None
        if args.preview is not None:
            preview_dir = Path(args.preview) if args.preview else None
        print(f"map {name}: the six sequences of the paper into {out}/", file=sys.stderr)

        def done(s: dict[str, Any]) -> None:
            close()
            print(_summary_line(s), flush=True)
            if bag_kind:
                from ..sim.sequence import load_sequence_dir

                seq_dir = out / s["name"]
                target = seq_dir / ("sequence.bag" if bag_kind == "ros1" else "sequence.mcap")
                write_sequence_bag(load_sequence_dir(seq_dir), target)

        run_suite(bim, out, cfg, map_name=name, preview_dir=preview_dir,
                  previews=args.preview is not None and not args.preview, progress=progress,
                  on_done=done)
        close()
        print(f"wrote {out}/<1-1 .. 3-2>/ in {time.perf_counter() - t_start:.1f} s")
        return 0
    res = simulate(bim, cfg, map_name=name,
                   progress=(lambda st, f: progress("simulate", st, f)) if progress else None)
    close()
    preview = None
    if args.preview is not None:
        preview = Path(args.preview) if args.preview else out / "preview.png"
    save_simulation(res, out, preview=preview)
    files = [str(out)]
    if bag_kind:
        target = out / ("sequence.bag" if bag_kind == "ros1" else "sequence.mcap")
        write_sequence_bag(res.sequence, target)
        files.append(str(target))
    if preview is not None:
        files.append(str(preview))
    s = summarize(res, res.sequence.name)
    print(_summary_line(s))
    t = res.timings
    print("stages      " + ", ".join(f"{k} {v:.2f} s" for k, v in t.items()))
    print(f"wrote       {', '.join(files)} in {time.perf_counter() - t_start:.1f} s")
    return 0


def _cmd_sequence_info(args: argparse.Namespace) -> int:
    from ..sim import load_sequence

    seq = load_sequence(args.path, **_reader_options(args, args.path))
    lid = seq.lidar
    import math

    print(repr(seq))
    print(f"lidar       {lid.num_beams} beams from {math.degrees(lid.angle_min):.2f} deg in steps "
          f"of {math.degrees(lid.angle_increment):.4f} deg, {lid.range_min:g}..{lid.range_max:g} m")
    print(f"start time  {seq.start_time:.0f} (Unix s)")
    print(f"drive       {seq.drive or 'unknown'}")
    source = seq.metadata.get("source")
    for key in ("world", "overlap", "seed"):
        if key in seq.metadata:
            print(f"{key:<11} {seq.metadata[key]}")
    if isinstance(source, dict):
        from ..sim.repair import describe_repairs

        brief = {k: v for k, v in source.items() if k not in ("repairs", "skipped_messages")}
        print(f"source      {brief}")
        repairs = describe_repairs(source.get("repairs") or {})
        print(f"repairs     {'; '.join(repairs) if repairs else 'none'}")
        if source.get("skipped_messages"):
            skipped = ", ".join(f"{k} {v}" for k, v in sorted(source["skipped_messages"].items()))
            print(f"skipped     {skipped} (message types not read)")
    return 0


def _reader_options(args: argparse.Namespace, path: str) -> dict[str, Any]:
    p = Path(path)
    opts: dict[str, Any] = {}
    is_bag = p.suffix.lower() == ".bag" or (p.is_dir() and (p / "metadata.yaml").is_file())
    if is_bag:
        for key, attr in (("scan_topic", "scan_topic"), ("odom_topic", "odom_topic"),
                          ("groundtruth_topic", "gt_topic"), ("imu_topic", "imu_topic")):
            if getattr(args, attr, None) is not None:
                opts[key] = getattr(args, attr)
    elif getattr(args, "max_range", None) is not None and not (p / "meta.yaml").exists():
        opts["max_range"] = args.max_range
    return opts


def _cmd_sequence_convert(args: argparse.Namespace) -> int:
    from ..sim import load_sequence
    from ..sim.bagio import write_sequence_bag
    from ..sim.sequence import save_sequence

    seq = load_sequence(args.input, **_reader_options(args, args.input))
    out = Path(args.output)
    if Path(args.input).resolve() == out.resolve():
        raise ParameterError(f"output {out} is the input; choose another name")
    if out.suffix.lower() in (".bag", ".mcap") or args.format:
        write_sequence_bag(seq, out, args.format)
    else:
        save_sequence(seq, out)
    print(f"wrote {out}: {seq!r}")
    return 0


def register(subparsers: Any) -> None:
    """Add ``simulate`` and ``sequence`` to the ``ogm2pgbm-jax`` command."""
    p = subparsers.add_parser(
        "simulate",
        help="simulate LiDAR/odometry sequences in worlds with Scan-BIM deviations",
        description=(
            "Generate a world from a BIM map (an OGM: ROS map YAML) and a seed, drive a "
            "holonomic robot (radius 0.35 m, up to 1 m/s) through every room among walking "
            "humans, and record a sequence: Hokuyo UST-10LX scans (270 deg, 1081 beams, "
            "40 Hz, 0.06-10 m, noise 1-3 cm, 0.5 % dropouts, inf = no return), 50 Hz wheel "
            "odometry with nav2-style noise and drift, 100 Hz IMU yaw rate, 200 Hz ground "
            "truth. The sequence directory holds meta.yaml (with the Scan-BIM overlap), "
            "groundtruth.tum, odometry.tum, scans.npz, imu.txt, the BIM map (map.yaml) and the "
            "world maps (world.yaml: what the LiDAR saw; world_solid.yaml). With --suite, the "
            "paper's six sequences 1-1 .. 3-2 (empty / reality / disaster x without / with "
            "humans) go into SEQDIR/<name>/. Every option can be set in a YAML file "
            "(--config; keys = the fields of ogm2pgbm_jax.sim.SimConfig; the built-in `sim` spells them out)."
        ),
    )
    p.add_argument("map", type=Path, nargs="?", default=None, metavar="MAP.yaml",
                   help="BIM map (map_server YAML; default: the built-in office map)")
    p.add_argument("-o", "--output", type=Path, default=Path("sequence"), metavar="SEQDIR",
                   help="output sequence directory (default: ./sequence)")
    p.add_argument("--world", default=None, metavar="NAME",
                   help=f"world: {_WORLDS_HELP} (default empty)")
    p.add_argument("--agents", type=int, default=None, metavar="N",
                   help="walking humans (default 0; the suite uses 5, or 6 in disaster)")
    p.add_argument("--agent-mode", default=None, metavar="MODE",
                   help="auto (default: evacuate in disaster, else exit), exit (room -> nearest "
                        "exit, 1.0-1.4 m/s) or evacuate (-> main door, 1.5-2.5 m/s)")
    p.add_argument("--seed", type=int, default=None, help="random seed >= 0 (default 0)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="seconds to record, > 0 (default 120)")
    p.add_argument("--suite", action="store_true",
                   help="write the six sequences of the paper into SEQDIR/<name>/")
    p.add_argument("--preview", nargs="?", const="", default=None, metavar="PNG",
                   help="draw the trajectory (coloured by time) over the world map with the BIM "
                        "map in blue and the humans' paths in grey (default SEQDIR/preview.png; "
                        "with --suite: a folder for <name>.png, default SEQDIR/<name>/preview.png)")
    p.add_argument("--bag", default=None, choices=("ros1", "mcap"),
                   help="also export SEQDIR/sequence.bag (ros1) or SEQDIR/sequence.mcap/ (ROS 2)")
    p.add_argument("--config", type=Path, default=None, metavar="NAME|YAML",
                   help="simulation settings (robot, lidar, noise, agents, world densities): "
                        "a YAML file or a built-in name (sim)")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bars / lines (default: bars on a terminal, else a line "
                        "at least every 30 s)")
    p.set_defaults(func=_cmd_simulate)

    q = subparsers.add_parser(
        "sequence",
        help="inspect or convert sequences (directory, ROS bag, CARMEN log)",
        description=(
            "Read a sequence directory, a ROS 1 .bag, a ROS 2 bag directory or a CARMEN log "
            "(.log / .clf / .gz: FLASER, ROBOTLASER1, ODOM; the scan poses are the ground "
            "truth) and print it (info) or write it as a sequence directory or a bag (convert)."
        ),
    )
    sub = q.add_subparsers(dest="action", metavar="ACTION", required=True)
    for action, helptext, func in (("info", "summarize a sequence", _cmd_sequence_info),
                                   ("convert", "convert a sequence", _cmd_sequence_convert)):
        a = sub.add_parser(action, help=helptext, description=helptext)
        if action == "info":
            a.add_argument("path", metavar="PATH", help="sequence directory, bag or CARMEN log")
        else:
            a.add_argument("input", metavar="INPUT", help="sequence directory, bag or CARMEN log")
            a.add_argument("-o", "--output", required=True, metavar="OUTPUT",
                           help="a .bag (ROS 1), .mcap (ROS 2 bag directory) or a sequence "
                                "directory")
            a.add_argument("--format", default=None, choices=("ros1", "mcap"),
                           help="bag format (default: by the output's suffix)")
        a.add_argument("--scan-topic", default=None, help="LaserScan topic (default /scan)")
        a.add_argument("--odom-topic", default=None,
                       help="Odometry topic (default /odom; else TF odom -> base_link)")
        a.add_argument("--gt-topic", default=None,
                       help="ground-truth Odometry topic (default /ground_truth, optional)")
        a.add_argument("--imu-topic", default=None, help="Imu topic (default /imu, optional)")
        a.add_argument("--max-range", type=float, default=None, metavar="M",
                       help="CARMEN: readings >= M metres are no return (default: detected)")
        a.set_defaults(func=func)
