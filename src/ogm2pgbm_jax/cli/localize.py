"""The ``localize`` subcommand: a sequence -> AMCL / GMCL / GBL over many runs -> files.

``ogm2pgbm-jax localize SEQ --method amcl|gmcl [--map MAP.yaml] [--seeds 30] [--global]
[--config NAME|YAML] [--set NAME=VALUE ...] -o OUTDIR`` writes ``trajectory_seedNN.tum`` per
seed (stamps relative to the sequence start, as the sequence's ``groundtruth.tum``) and, when
the sequence has ground truth, ``metrics.json`` (:func:`run_localization`).  Without
``--config`` the settings fit the sequence's robot (:func:`filter_settings`).

``--method gbl --pgbm MAP.pgbm [--seeds 30]`` tracks with the graph-based localizer from
perturbed starts (:func:`ogm2pgbm_jax.gbl.run_gbl`); ``--method gmcl+gbl --pgbm MAP.pgbm``
localizes globally with GMCL and hands off to it (:func:`ogm2pgbm_jax.gbl.run_gmcl_gbl`).
Same files; one trajectory per start / seed.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from ..errors import ParameterError


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _parse_sets(items: list[str] | None) -> dict[str, Any]:
    import yaml

    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise ParameterError(f"--set expects NAME=VALUE, got {item!r}")
        name, value = item.split("=", 1)
        out[name.strip()] = yaml.safe_load(value)
    return out


def _check_count(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ParameterError(f"{name} must be an integer >= 1, got {value!r}")
    return value


def resolve_runs(method: str, num_seeds: int | None, num_starts: int | None) -> int:
    """Runs of a ``localize`` call: ``--seeds`` for every method, ``--starts`` its alias for
    GBL (the perturbed starts); both given and different is an error.  Default 30."""
    if num_seeds is not None:
        _check_count("--seeds", num_seeds)
    if num_starts is not None:
        _check_count("--starts", num_starts)
        if method != "gbl":
            raise ParameterError(f"--starts counts the perturbed starts of --method gbl; "
                                 f"--method {method} runs --seeds seeds")
        if num_seeds is not None and num_seeds != num_starts:
            raise ParameterError(f"--seeds {num_seeds} and --starts {num_starts} disagree; "
                                 "--starts is an alias of --seeds for gbl, give one")
    runs = num_seeds if num_seeds is not None else num_starts
    return 30 if runs is None else runs


def filter_settings(method: str, sequence: Any, config: Any, global_localization: bool
                    ) -> tuple[Any, str]:
    """(config to load, what it is) for ``method`` (``amcl`` / ``gmcl``) on ``sequence``:
    ``config`` when given, else the built-in config that fits the sequence's robot
    (:data:`~.config.DEFAULT_CONFIGS`), else the filter's defaults."""
    from ..filters.config import default_config_name

    if config is not None:
        return config, f"{config}"
    name = default_config_name(method, sequence.drive, global_localization)
    drive = sequence.drive or "of unknown drive"
    if name is None:
        base = "nav2's defaults" + (" with GMCL's filters" if method == "gmcl" else "")
        return None, f"{base} (differential drive; the robot is {drive}; --config to choose)"
    return name, f"built-in {name} (fits the {drive} robot; --config to choose)"


def _warn(msg: str) -> None:
    print(f"ogm2pgbm-jax: warning: {msg}", file=sys.stderr, flush=True)


def run_localization(
    seq_dir: Path, out_dir: Path, method: str = "amcl", map_path: Path | None = None,
    num_seeds: int | None = None, global_localization: bool = False, config: Any = None,
    overrides: dict[str, Any] | None = None, seed: int = 0,
    initial_pose: tuple[float, float, float] | None = None, pgbm_path: Path | None = None,
    num_starts: int | None = None, perturbation: tuple[float, float] = (0.3, 10.0),
    gbl_config: Any = None, gbl_overrides: dict[str, Any] | None = None,
    convert_lidar: bool = False, build_pgbm: bool = False, progress: bool = True,
) -> dict[str, Any]:
    """Run a filter (or the graph-based localizer) over a sequence and write trajectories
    and metrics.

    ``seq_dir`` is a sequence directory, a ROS bag or a CARMEN log
    (:func:`~ogm2pgbm_jax.sim.load_sequence`).  ``num_seeds`` runs (default 30) for every
    method; for ``gbl`` they are perturbed starts (``num_starts`` is an alias).  Without
    ``config`` the filter takes the built-in settings that fit the sequence's robot
    (:func:`filter_settings`).  ``method`` ``gbl`` / ``gmcl+gbl`` need ``pgbm_path`` (or
    ``build_pgbm``: build it from the map first); ``perturbation`` is (metres, degrees);
    ``gbl_config`` / ``gbl_overrides`` are :class:`~ogm2pgbm_jax.gbl.GBLConfig` fields.

    Returns:
        The ``metrics.json`` content (or, without ground truth, the run's settings).
    """
    from .._fileio import check_output_dir

    if method not in METHODS:
        raise ParameterError(f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    runs = resolve_runs(method, num_seeds, num_starts)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError(f"--seed must be an integer >= 0, got {seed!r}")
    seq_dir, out_dir = Path(seq_dir), check_output_dir(Path(out_dir))
    if method in ("gbl", "gmcl+gbl"):
        return _run_gbl_localization(
            seq_dir, out_dir, method, map_path, pgbm_path, runs, perturbation, config,
            overrides, gbl_config, gbl_overrides, seed, initial_pose, convert_lidar, build_pgbm,
            progress)

    import jax

    from .._version import __version__
    from .._fileio import write_text_atomic
    from ..maps.io import load_map
    from ..sim import load_sequence
    from ..filters.config import motion_model_mismatch
    from ..filters.pf import amcl, gmcl
    from ..filters.runner import run_filter

    seq = load_sequence(seq_dir)
    map_path = _default_map(seq_dir, map_path, required=True)
    grid = load_map(map_path)
    chosen, about = filter_settings(method, seq, config, global_localization)
    filt = (amcl if method == "amcl" else gmcl)(chosen, **(overrides or {}))
    why = motion_model_mismatch(filt.config, seq.drive)
    if why:
        _warn(f"{about.split(' (')[0]}: {why}")
    mode = "global localization" if global_localization else "pose tracking"
    _progress(f"{method}: {seq!r} in {map_path} ({grid.width} x {grid.height} cells), "
              f"{runs} seeds, {mode}; settings: {about}")
    t0 = time.perf_counter()
    with _running(f"{method} {mode}", runs, progress):
        res = run_filter(jax.random.key(seed), filt, grid, seq, num_seeds=runs,
                         initial_pose=initial_pose, global_localization=global_localization)
    _progress(f"ran in {res.wall_s:.1f} s (compilation included)")
    out_dir.mkdir(parents=True, exist_ok=True)
    files = _write_trajectories(out_dir, res)
    settings = {
        "map": str(map_path), "sequence": str(seq_dir), "seed": seed,
        "config_file": str(chosen) if chosen is not None else None, "config_source": about,
        "drive": seq.drive, "config": _plain(filt.config.to_dict()),
        "wall_s": time.perf_counter() - t0, "device": str(jax.devices()[0]),
        "jax": jax.__version__, "version": __version__, "trajectories": files,
    }
    if seq.has_groundtruth:
        out = {**res.metrics(), "settings": settings}
    else:
        out = {"method": method, "sequence": seq.name, "num_seeds": res.num_seeds,
               "global_localization": global_localization, "settings": settings}
    write_text_atomic(out_dir / "metrics.json", json.dumps(out, indent=2) + "\n")
    return out


METHODS = ("amcl", "gmcl", "gbl", "gmcl+gbl")


def _default_map(seq_path: Path, map_path: Path | None, required: bool) -> Path | None:
    """``--map``, else the sequence directory's ``map.yaml`` (the BIM map)."""
    if map_path is not None:
        return Path(map_path)
    if seq_path.is_dir() and (seq_path / "map.yaml").is_file():
        return seq_path / "map.yaml"
    if required:
        raise ParameterError(f"{seq_path}: no map.yaml with the sequence; give --map MAP.yaml")
    return None


@contextlib.contextmanager
def _running(label: str, runs: int, enabled: bool):
    """A progress report for one long jitted call (a line at least every 30 s in a log)."""
    from ..progress import Progress

    with Progress(runs, label, "runs", enabled=enabled, bar=False) as bar:
        yield
        bar.update(runs)


def _run_gbl_localization(seq_dir, out_dir, method, map_path, pgbm_path, runs, perturbation,
                          config, overrides, gbl_config, gbl_overrides, seed, initial_pose,
                          convert_lidar, build_pgbm, progress) -> dict[str, Any]:
    import dataclasses

    import jax
    import numpy as np

    from .._version import __version__
    from .._fileio import write_text_atomic
    from ..gbl import check_lidar, check_map_frame, run_gbl, run_gmcl_gbl
    from ..gbl.config import load_config
    from ..maps.io import load_map
    from ..pgbm.io import load_pgbm
    from ..sim import load_sequence
    from ..filters.config import DEFAULT_GBL_CONFIGS, motion_model_mismatch
    from ..filters.pf import gmcl

    seq = load_sequence(seq_dir)
    if gbl_config is None and seq.drive in DEFAULT_GBL_CONFIGS:
        gbl_config = DEFAULT_GBL_CONFIGS[seq.drive]
        _progress(f"gbl settings: built-in {gbl_config} (fits the {seq.drive} robot; "
                  "--gbl-config to choose)")
    cfg = load_config(gbl_config, **(gbl_overrides or {}))
    map_path = _default_map(seq_dir, map_path, required=False)
    grid = load_map(map_path) if map_path is not None else None
    if method == "gmcl+gbl" and grid is None:
        raise ParameterError(f"{seq_dir}: no map.yaml with the sequence; --method gmcl+gbl "
                             "needs --map MAP.yaml for GMCL")
    if pgbm_path is not None:
        pgbm = load_pgbm(pgbm_path)
        pgbm_source = str(pgbm_path)
    elif build_pgbm:
        if grid is None:
            raise ParameterError(f"{seq_dir}: --build-pgbm needs a map (SEQDIR/map.yaml or "
                                 "--map MAP.yaml)")
        from ..pgbm.builder import ogm_to_pgbm

        _progress(f"no --pgbm given: building the pose-graph map of {map_path} with the "
                  f"sequence's lidar ({seq.lidar.name}); save it with `ogm2pgbm-jax ogm2pgbm` "
                  "to skip this next time")
        pgbm = ogm_to_pgbm(grid, lidar=seq.lidar, where=str(map_path), progress=_progress)
        pgbm_source = f"built from {map_path}"
    else:
        raise ParameterError(f"--method {method} needs the pose-graph map: --pgbm MAP.pgbm "
                             "(build one with `ogm2pgbm-jax ogm2pgbm MAP.yaml`), or "
                             "--build-pgbm to build it from the map now")
    check_lidar(pgbm, seq.lidar, f"{seq_dir}", convert=convert_lidar)
    if grid is not None:
        check_map_frame(pgbm, grid, str(map_path))
    key = jax.random.key(seed)
    t0 = time.perf_counter()
    if method == "gbl":
        try:
            dxy, ddeg = (float(v) for v in perturbation)
        except (TypeError, ValueError):
            raise ParameterError(f"--perturbation expects METRES DEGREES, got "
                                 f"{perturbation!r}") from None
        _progress(f"gbl: {seq!r} on {pgbm_source} ({len(pgbm.submaps)} submaps), "
                  f"{runs} starts perturbed by {dxy:g} m / {ddeg:g} deg")
        with _running("gbl pose tracking", runs, progress):
            res = run_gbl(key, pgbm, seq, num_starts=runs,
                          perturbation=(dxy, float(np.radians(ddeg))), config=cfg, grid=grid,
                          initial_pose=initial_pose, convert_lidar=convert_lidar)
        extra: dict[str, Any] = {"num_starts": runs, "perturbation": [dxy, ddeg]}
    else:
        chosen, about = filter_settings("gmcl", seq, config, True)
        filt = gmcl(chosen, **(overrides or {}))
        why = motion_model_mismatch(filt.config, seq.drive)
        if why:
            _warn(f"{about.split(' (')[0]}: {why}")
        _progress(f"gmcl+gbl: {seq!r} in {map_path} and {pgbm_source}, {runs} seeds, "
                  f"global localization; GMCL settings: {about}")
        with _running("gmcl+gbl global localization", runs, progress):
            res = run_gmcl_gbl(key, pgbm, grid, seq, num_seeds=runs, gmcl=filt, config=cfg,
                               convert_lidar=convert_lidar)
        extra = {"gmcl_config_source": about, "gmcl_config": _plain(filt.config.to_dict()),
                 "handoff_index": res.info.handoff_index.tolist(),
                 "handoff_time_s": [None if h < 0 else float(res.stamps[h])
                                    for h in res.info.handoff_index]}
    _progress(f"ran in {res.wall_s:.1f} s (compilation included)")
    out_dir.mkdir(parents=True, exist_ok=True)
    files = _write_trajectories(out_dir, res)
    settings = {
        "map": str(map_path) if map_path else None, "pgbm": pgbm_source,
        "sequence": str(seq_dir), "seed": seed, "drive": seq.drive,
        "gbl_config_file": str(gbl_config) if gbl_config else None,
        "gbl_config": _plain({k: list(v) if isinstance(v, tuple) else v
                              for k, v in dataclasses.asdict(cfg).items()}),
        **extra, "relocalizations": int(res.info.relocalized.sum()),
        "wall_s": time.perf_counter() - t0, "device": str(jax.devices()[0]),
        "jax": jax.__version__, "version": __version__, "trajectories": files,
    }
    if seq.has_groundtruth:
        out = {**res.metrics(), "settings": settings}
    else:
        out = {"method": method, "sequence": seq.name, "num_seeds": runs,
               "global_localization": res.global_localization, "settings": settings}
    write_text_atomic(out_dir / "metrics.json", json.dumps(out, indent=2) + "\n")
    return out


def _write_trajectories(out_dir: Path, res: Any) -> list[str]:
    """One TUM file per seed / start of ``res`` in ``out_dir``; returns their names."""
    import numpy as np

    from .._fileio import write_text_atomic
    from ..sim.sequence import format_tum

    files = []
    for i in range(res.num_seeds):
        name = f"trajectory_seed{i:02d}.tum"
        write_text_atomic(out_dir / name, format_tum(res.stamps, res.poses[i].astype(np.float64)))
        files.append(name)
    return files


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in d.items()}


def _cmd_localize(args: argparse.Namespace) -> int:
    out = run_localization(
        Path(args.sequence), Path(args.output), args.method, args.map, args.seeds,
        args.global_localization, args.config, _parse_sets(args.set), args.seed,
        tuple(args.initial_pose) if args.initial_pose else None, args.pgbm, args.starts,
        tuple(args.perturbation), args.gbl_config, _parse_sets(args.gbl_set),
        args.convert_lidar, args.build_pgbm, progress=not args.no_progress,
    )
    if "summary" in out:
        s = out["summary"]
        fmt = lambda v, scale=1.0, d=2: "-" if v is None else f"{v * scale:.{d}f}"
        n = out["num_seeds"]
        print(f"{out['method']} on {out['sequence']}: {n - s['num_failed']}/{n} runs "
              f"successful; RMSE {fmt(s['trans_rmse_m']['median'], 100)} cm / "
              f"{fmt(s['rot_rmse_deg']['median'])} deg (median of the successful), "
              f"{fmt(s['trans_rmse_m_all']['median'], 100)} cm (median of all); convergence "
              f"{fmt(s['convergence_time_s']['median'], 1, 1)} s (median); "
              f"paper's rule: {s['paper']['num_failed']} failed")
    print(f"wrote {args.output}/: metrics.json, {len(out['settings']['trajectories'])} TUM "
          "trajectories")
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "localize",
        help="run AMCL, GMCL or the graph-based localizer over a sequence, many runs in one call",
        description=(
            "Localize a robot along a recorded or simulated sequence (a directory written by "
            "the simulator: scans.npz, odometry.tum, groundtruth.tum, meta.yaml; a ROS bag or "
            "a CARMEN log) in an occupancy grid map with AMCL (nav2_amcl) or GMCL, running "
            "every seed at once in JAX. Writes one TUM trajectory per seed and metrics.json: "
            "per seed the translational / rotational RMSE of the absolute pose error from "
            "convergence on, the convergence time (from when the error stays within 0.5 m), "
            "success (converged, lost for at most 5 % of the run, within 0.5 m at the end), "
            "and their median over the successful and over all runs, plus the paper's rule. "
            "Settings: without --config, the built-in ones that fit the sequence's robot "
            "(holonomic, e.g. the simulator's: the paper's amcl_paper / gmcl_paper, with "
            "recovery for --global; differential or unknown: nav2's defaults), printed at the "
            "start; --config takes a built-in name (`ogm2pgbm-jax configs` lists them) or a "
            "nav2 / ROS 1 amcl / GMCL parameter file, --set NAME=VALUE overrides one value. "
            "--method gbl tracks with the sliding-window graph-based localizer on a pose-graph "
            "map (--pgbm, from `ogm2pgbm-jax ogm2pgbm`) from --seeds starts perturbed by "
            "--perturbation metres / degrees around the first ground-truth pose (start 0 "
            "unperturbed); --method gmcl+gbl localizes globally with GMCL (--config, --set) and "
            "hands each seed off to the GBL once GMCL's x, y and yaw variances are all below "
            "0.05. GBL parameters: --gbl-config (e.g. gbl_clutter) and --gbl-set NAME=VALUE."
        ),
    )
    p.add_argument("sequence", metavar="SEQ",
                   help="sequence directory, ROS bag or CARMEN log")
    p.add_argument("--method", choices=METHODS, default="amcl",
                   help="particle filter, graph-based localizer (gbl) or GMCL handing off to "
                        "it (gmcl+gbl) (default amcl)")
    p.add_argument("--seeds", type=int, default=None,
                   help="runs, each with its own seed (default 30); for gbl: perturbed starts")
    p.add_argument("--starts", type=int, default=None,
                   help="gbl: an alias of --seeds")
    p.add_argument("--seed", type=int, default=0, help="root random seed >= 0 (default 0)")
    p.add_argument("--global", dest="global_localization", action="store_true",
                   help="global localization: start without a pose (default: pose tracking "
                        "from the ground truth's first pose)")
    p.add_argument("--initial-pose", type=float, nargs=3, metavar=("X", "Y", "YAW"),
                   default=None, help="start pose for pose tracking (metres, radians)")
    p.add_argument("--map", type=Path, default=None, metavar="MAP.yaml",
                   help="map to localize in (default: SEQDIR/map.yaml, the BIM map)")
    p.add_argument("--config", type=Path, default=None, metavar="NAME|YAML",
                   help="filter parameters: a built-in name (amcl_paper, gmcl_recovery, ...) "
                        "or a nav2 / ROS 1 amcl / GMCL file (default: fits the robot)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override one parameter (repeatable), e.g. --set max_particles=5000")
    p.add_argument("--pgbm", type=Path, default=None, metavar="MAP.pgbm",
                   help="pose-graph map for gbl / gmcl+gbl")
    p.add_argument("--build-pgbm", action="store_true",
                   help="gbl / gmcl+gbl without --pgbm: build the pose-graph map from the map "
                        "first (slow; says so)")
    p.add_argument("--perturbation", type=float, nargs=2, default=(0.3, 10.0),
                   metavar=("METRES", "DEGREES"),
                   help="gbl: start offsets, distance in metres and turn in degrees "
                        "(default 0.3 10)")
    p.add_argument("--gbl-config", type=Path, default=None, metavar="NAME|YAML",
                   help="graph-based localizer parameters: a built-in name (gbl, gbl_clutter) "
                        "or a YAML file of GBLConfig names")
    p.add_argument("--gbl-set", action="append", metavar="NAME=VALUE",
                   help="override one GBL parameter (repeatable), e.g. --gbl-set window=10")
    p.add_argument("--convert-lidar", action="store_true",
                   help="gbl: accept a pose-graph map built with another lidar spec (returns "
                        "beyond the map's range are dropped)")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output folder")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress lines (default: a line at least every 30 s)")
    p.set_defaults(func=_cmd_localize)
