"""``ogm2pgbm-jax reproduce``: the paper's evaluation on a building, in one command."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from ..errors import ParameterError


def _list(value: str | None) -> tuple[str, ...] | None:
    if value is None:
        return None
    return tuple(v.strip() for v in value.split(",") if v.strip())


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from ..eval.runner import ReproduceConfig, reproduce

    t0 = time.perf_counter()
    if args.seeds is not None and (args.seeds < 1):
        raise ParameterError(f"--seeds must be an integer >= 1, got {args.seeds}")
    if args.seed is not None and args.seed < 0:
        raise ParameterError(f"--seed must be an integer >= 0, got {args.seed}")
    if args.coordinator or args.num_processes > 1:
        from ..eval.distributed import initialize

        if not args.coordinator:
            raise ParameterError("--num-processes > 1 needs --coordinator HOST:PORT")
        initialize(args.coordinator, args.num_processes, args.process_id)
    if args.log is not None:
        return _cmd_log(args, t0)
    if args.world_seeds is not None:
        return _cmd_world_seeds(args, t0)
    cfg = ReproduceConfig.preset(
        args.quick, building=str(args.building) if args.building else None, seeds=args.seeds,
        gbl_starts=args.gbl_starts, duration=args.duration, sequences=_list(args.sequences),
        methods=_list(args.methods), seed=args.seed)
    out = Path(args.output)
    res = reproduce(cfg, out, force=args.force, progress=None if not args.no_progress else False,
                    figures=not args.no_figures)
    import jax

    if jax.process_index() != 0:
        return 0
    print((out / "table.md").read_text(encoding="utf-8"))
    tp = res["throughput"]
    if tp:
        print("throughput (simulated sensor seconds localized per wall second, summed over "
              "seeds, JIT included): " + ", ".join(
                  f"{k} {v['sensor_s_per_wall_s']:.1f}" for k, v in tp.items() if "/" not in k))
    if res["cache_recomputed"]:
        print(f"recomputed {len(res['cache_recomputed'])} corrupt cache entr"
              f"{'y' if len(res['cache_recomputed']) == 1 else 'ies'}")
    done = sum(len(c["computed_seeds"]) for c in res["cells"])
    cached = sum(c["num_seeds"] - len(c["computed_seeds"]) for c in res["cells"])
    print(f"wrote {out}/: {', '.join(res['files'])} ({done} cells computed, {cached} from the "
          f"cache) in {time.perf_counter() - t0:.1f} s")
    return 0


def _cmd_world_seeds(args: argparse.Namespace, t0: float) -> int:
    """``reproduce --world-seeds K``: GBL pose tracking on K new worlds of every type."""

    from ..maps.io import save_map
    from ..pgbm import ogm_to_pgbm
    from ..eval.robustness import METHODS, WORLD_TYPES, figure, markdown, world_seed_benchmark
    from ..eval.runner import load_building

    k = args.world_seeds
    if k < 1:
        raise ParameterError(f"--world-seeds must be an integer >= 1, got {k}")
    if args.world_seed_start < 0:
        raise ParameterError(f"--world-seed-start must be >= 0, got {args.world_seed_start}")
    worlds = _list(args.worlds) or WORLD_TYPES
    for w in worlds:
        if w not in WORLD_TYPES:
            raise ParameterError(f"--worlds: unknown world type {w!r}; expected one of "
                                 f"{', '.join(WORLD_TYPES)}")
    methods = _list(args.methods) or ("gbl",)
    for m in methods:
        if m not in METHODS:
            raise ParameterError(f"--methods with --world-seeds: unknown method {m!r}; "
                                 f"expected {' and / or '.join(METHODS)}")
    if args.seeds is not None and args.seeds < 1:
        raise ParameterError(f"--seeds must be an integer >= 1, got {args.seeds}")
    if args.gbl_starts is not None and args.gbl_starts < 1:
        raise ParameterError(f"--gbl-starts must be an integer >= 1, got {args.gbl_starts}")
    if args.duration is not None and not args.duration > 0:
        raise ParameterError(f"--duration must be > 0 s, got {args.duration}")
    from .._fileio import check_output_dir

    out = check_output_dir(Path(args.output))
    if (out / "robustness.json").exists() and not args.force:
        raise ParameterError(f"{out} already holds robustness.json; use --force to overwrite "
                             "or choose another -o")
    grid, name, _ = load_building(str(args.building) if args.building else None, out / "work")
    save_map(grid, out / "work" / "map.yaml")
    pgbm = ogm_to_pgbm(grid, where=name)
    seeds = list(range(args.world_seed_start, args.world_seed_start + k))
    duration = args.duration if args.duration is not None else (30.0 if args.quick else 120.0)
    starts = args.gbl_starts if args.gbl_starts is not None else 3
    from ..progress import Progress

    # One line per finished sequence, and in a log file a timer line at least every 30 s.
    bar = Progress(len(seeds) * len(worlds), "world seeds", "sequences", bar=False,
                   enabled=not args.no_progress)

    def log(line: str) -> None:
        if not args.no_progress:
            print(line, file=sys.stderr, flush=True)
        bar.update()

    with bar:
        res = world_seed_benchmark(grid, pgbm, seeds, worlds=worlds, duration=duration,
                                   starts=starts, methods=methods,
                                   global_seeds=args.seeds or 10, progress=log)
    res["building"] = name
    files = _write_report(out, "robustness", f"Building: {name}.\n\n" + markdown(res), res,
                          None if args.no_figures else lambda path: figure(res, path))
    print(f"wrote {out}/: {', '.join(files)} in {time.perf_counter() - t0:.1f} s")
    return 0


def _cmd_log(args: argparse.Namespace, t0: float) -> int:
    """``reproduce --log LOG``: every method on a real log (:mod:`.logbench`)."""

    from .._fileio import check_output_dir
    from ..maps.io import load_map, save_map
    from ..sim.load import load_sequence
    from ..eval.logbench import METHOD_NAMES, figure, log_benchmark, markdown, public

    if args.world_seeds is not None:
        raise ParameterError("--log and --world-seeds are two benchmarks; give one")
    methods = _list(args.methods) or METHOD_NAMES
    for m in methods:
        if m not in METHOD_NAMES:
            raise ParameterError(f"--methods with --log: unknown method {m!r}; expected some "
                                 f"of {','.join(METHOD_NAMES)}")
    seeds = args.seeds if args.seeds is not None else 10
    if seeds < 1:
        raise ParameterError(f"--seeds must be an integer >= 1, got {seeds}")
    if args.odom_seed < 0:
        raise ParameterError(f"--odom-seed must be an integer >= 0, got {args.odom_seed}")
    out = check_output_dir(Path(args.output))
    if (out / "log_benchmark.json").exists() and not args.force:
        raise ParameterError(f"{out} already holds log_benchmark.json; use --force to overwrite "
                             "or choose another -o")
    grid = load_map(args.map) if args.map else None
    seq = load_sequence(args.log)
    say = (lambda line: None) if args.no_progress else (
        lambda line: print(line, file=sys.stderr, flush=True))
    res = log_benchmark(seq, grid=grid, seeds=seeds, methods=methods, odometry=args.odometry,
                        odom_seed=args.odom_seed, seed=args.seed or 0, progress=say)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    if grid is None:
        save_map(res["_grid"], out / "map.yaml")
        files += ["map.yaml", "map.pgm"]
    files += _write_report(out, "log_benchmark", markdown(res), public(res),
                           None if args.no_figures else lambda path: figure(res, path))
    print(f"wrote {out}/: {', '.join(files)} in {time.perf_counter() - t0:.1f} s")
    return 0


def _write_report(out: Path, stem: str, md: str, data: dict[str, Any],
                  draw: Any = None) -> list[str]:
    """OUT/STEM.md and .json (atomic), the figure STEM.png when ``draw`` is given; prints
    the Markdown and returns the file names."""
    import json

    from .._fileio import write_text_atomic

    write_text_atomic(out / f"{stem}.md", md)
    write_text_atomic(out / f"{stem}.json", json.dumps(data, indent=1) + "\n")
    files = [f"{stem}.md", f"{stem}.json"]
    if draw is not None:
        draw(out / f"{stem}.png")
        files.append(f"{stem}.png")
    print(md)
    return files


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "reproduce",
        help="the paper's evaluation: building -> maps -> six sequences -> AMCL, GMCL, GBL -> "
             "tables and figures",
        description=(
            "Reproduce the paper's evaluation on a building. Without --building, the built-in "
            "synthetic office: IFC -> occupancy grid map (storeys merged) -> pose-graph map -> "
            "the six simulated sequences (worlds 1 empty, 2 reality, 3 disaster; x-1 without, "
            "x-2 with walking humans) -> pose tracking with AMCL and GMCL (--seeds runs each, "
            "the paper's settings) and graph-based localization (GBL, --gbl-starts perturbed "
            "starts), and global localization with AMCL, GMCL and GMCL+GBL. Writes table.md / "
            "table.csv / table.tex (the paper's Table 1: translational RMSE in cm and "
            "rotational RMSE in degrees, mean +- std over the seeds, failures; and the "
            "convergence times of global localization in seconds), results.json (every seed's "
            "metrics, the configuration, package / git / JAX versions, device), figures "
            "(boxplot_trans.png, convergence.png, trajectories.png) and prints the table. "
            "Finished cells are cached in OUTDIR/cache: a run killed halfway resumes where it "
            "stopped. The seeds are sharded over all JAX devices; --coordinator etc. join a "
            "multi-host run (one process per host)."
        ),
    )
    p.add_argument("-o", "--output", default="results", metavar="OUTDIR",
                   help="output folder (default: results)")
    p.add_argument("--building", type=Path, default=None, metavar="MODEL.ifc|MAP.yaml",
                   help="an IFC model (storeys merged) or a ROS map YAML (default: the built-in "
                        "synthetic office)")
    p.add_argument("--seeds", type=int, default=None,
                   help="runs per particle-filter job and of GMCL+GBL (default 30; --quick 5)")
    p.add_argument("--gbl-starts", type=int, default=None,
                   help="perturbed starts of GBL pose tracking (default 5; --quick 2)")
    p.add_argument("--quick", action="store_true",
                   help="a quick look: 5 seeds, 30 s sequences, 2 GBL starts")
    p.add_argument("--duration", type=float, default=None,
                   help="seconds per simulated sequence (default 120; --quick 30)")
    p.add_argument("--sequences", default=None, metavar="LIST",
                   help="comma-separated subset of 1-1,1-2,2-1,2-2,3-1,3-2 (default all)")
    p.add_argument("--methods", default=None, metavar="LIST",
                   help="comma-separated subset of amcl,gmcl,gbl,gmcl+gbl (default all)")
    p.add_argument("--seed", type=int, default=None, help="root random seed (default 0)")
    r = p.add_argument_group(
        "robustness over world seeds (instead of the paper's six sequences)")
    r.add_argument("--world-seeds", type=int, default=None, metavar="K",
                   help="simulate K new worlds of every world type (world seeds "
                        "--world-seed-start .. +K-1, humans in those of odd seed) and run GBL "
                        "pose tracking on each from --gbl-starts (default 3) starts perturbed "
                        "by 0.3 m / 10 deg (--methods gbl,gmcl+gbl adds global localization "
                        "by GMCL and GMCL+GBL, --seeds seeds each, default 10); writes "
                        "robustness.md / robustness.json with the success rate and the RMSE "
                        "of the successful and of all runs per world type and method "
                        "(--duration default 120 s, 30 s with --quick)")
    r.add_argument("--world-seed-start", type=int, default=1000, metavar="N",
                   help="first world seed of --world-seeds (default 1000; the GBL was tuned "
                        "on world seeds 1-6)")
    r.add_argument("--worlds", default=None, metavar="LIST",
                   help="world types for --world-seeds (default empty,reality,disaster)")
    lg = p.add_argument_group("a real log (instead of the simulated sequences)")
    lg.add_argument("--log", default=None, metavar="LOG",
                    help="run every method on a real log with reference poses (a CARMEN log, "
                         "a ROS bag with ground truth, a sequence directory): builds the map "
                         "from the log (or takes --map), synthesizes odometry from the "
                         "reference poses where the log's own has been corrected with them "
                         "(--odometry), runs AMCL, GMCL, GBL pose tracking and AMCL, GMCL, "
                         "GMCL+GBL global localization, --seeds runs each (default 10), with "
                         "the packaged real-log settings; writes log_benchmark.md / .json / "
                         ".png (and map.yaml)")
    lg.add_argument("--map", type=Path, default=None, metavar="MAP.yaml",
                    help="with --log: the map to localize in (default: built from the log)")
    lg.add_argument("--odometry", choices=("auto", "log", "synthetic"), default="auto",
                    help="with --log: the log's odometry, odometry synthesized from the "
                         "reference poses, or auto (synthesize when the log's odometry stays "
                         "within 0.25 m of the reference: a corrected log)")
    lg.add_argument("--odom-seed", type=int, default=0, metavar="N",
                    help="with --log: seed of the synthesized odometry's noise (default 0)")
    p.add_argument("--force", action="store_true",
                   help="write into OUTDIR even if it holds results of another configuration")
    p.add_argument("--no-figures", action="store_true", help="tables and results.json only")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar / progress lines (default: a bar on a terminal, else "
                        "a line at least every 30 s)")
    g = p.add_argument_group("multi-host (one process per host; all take the same options)")
    g.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="address of process 0 (jax.distributed)")
    g.add_argument("--num-processes", type=int, default=1, help="processes in all (default 1)")
    g.add_argument("--process-id", type=int, default=0, help="this process's rank (default 0)")
    p.set_defaults(func=_cmd_reproduce)


__all__ = ["register"]

