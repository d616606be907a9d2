"""The ``localize`` subcommand: a sequence directory -> AMCL / GMCL over many seeds -> files.

``ogm2pgbm-jax localize SEQDIR --method amcl|gmcl [--map MAP.yaml] [--seeds 30] [--global]
[--config YAML] [--set NAME=VALUE ...] -o OUTDIR`` writes ``trajectory_seedNN.tum`` per seed
(stamps relative to the sequence start, as the sequence's ``groundtruth.tum``) and, when the
sequence has ground truth, ``metrics.json`` (:func:`run_localization`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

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


def run_localization(
    seq_dir: Path, out_dir: Path, method: str = "amcl", map_path: Path | None = None,
    num_seeds: int = 30, global_localization: bool = False, config: Path | None = None,
    overrides: dict[str, Any] | None = None, seed: int = 0,
    initial_pose: tuple[float, float, float] | None = None,
) -> dict[str, Any]:
    """Run a filter over a sequence directory and write trajectories and metrics.

    Returns:
        The ``metrics.json`` content (or, without ground truth, the run's settings).
    """
    import jax

    from .. import __version__
    from .._fileio import write_text_atomic
    from ..maps.io import load_map
    from ..sim.sequence import format_tum, load_sequence_dir
    from .pf import amcl, gmcl
    from .runner import run_filter

    if method not in ("amcl", "gmcl"):
        raise ParameterError(f"--method must be amcl or gmcl, got {method!r}")
    if isinstance(num_seeds, bool) or int(num_seeds) < 1:
        raise ParameterError(f"--seeds must be at least 1, got {num_seeds!r}")
    seq_dir = Path(seq_dir)
    seq = load_sequence_dir(seq_dir)
    if map_path is None:
        map_path = seq_dir / "map.yaml"
        if not map_path.exists():
            raise ParameterError(f"{seq_dir}: no map.yaml in the sequence; give --map MAP.yaml")
    grid = load_map(map_path)
    factory = amcl if method == "amcl" else gmcl
    filt = factory(config, **(overrides or {}))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    mode = "global localization" if global_localization else "pose tracking"
    _progress(f"{method}: {seq!r} in {map_path} ({grid.width} x {grid.height} cells), "
              f"{num_seeds} seeds, {mode}")
    t0 = time.perf_counter()
    res = run_filter(jax.random.key(seed), filt, grid, seq, num_seeds=int(num_seeds),
                     initial_pose=initial_pose, global_localization=global_localization)
    _progress(f"ran in {res.wall_s:.1f} s (compilation included)")
    files = []
    for i in range(res.num_seeds):
        name = f"trajectory_seed{i:02d}.tum"
        write_text_atomic(out_dir / name, format_tum(res.stamps, res.poses[i].astype(np.float64)))
        files.append(name)
    settings = {
        "map": str(map_path), "sequence_dir": str(seq_dir), "seed": seed,
        "config_file": str(config) if config else None, "config": _plain(filt.config.to_dict()),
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


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()}


def _cmd_localize(args: argparse.Namespace) -> int:
    out = run_localization(
        Path(args.sequence), Path(args.output), args.method, args.map, args.seeds,
        args.global_localization, args.config, _parse_sets(args.set), args.seed,
        tuple(args.initial_pose) if args.initial_pose else None,
    )
    if "summary" in out:
        s = out["summary"]
        fmt = lambda v, scale=1.0, d=2: "-" if v is None else f"{v * scale:.{d}f}"  # noqa: E731
        print(f"{out['method']} on {out['sequence']}: {out['num_seeds']} seeds, "
              f"RMSE {fmt(s['trans_rmse_m']['median'], 100)} cm / "
              f"{fmt(s['rot_rmse_deg']['median'])} deg (median), convergence "
              f"{fmt(s['convergence_time_s']['median'], 1, 1)} s (median), "
              f"{s['num_failed']} failed")
    print(f"wrote {args.output}/: metrics.json, {len(out['settings']['trajectories'])} TUM "
          "trajectories")
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "localize",
        help="run AMCL or GMCL over a sequence for many seeds (one jitted call)",
        description=(
            "Localize a robot along a recorded or simulated sequence (a directory written by "
            "the simulator: scans.npz, odometry.tum, groundtruth.tum, meta.yaml) in an "
            "occupancy grid map with AMCL (nav2_amcl) or GMCL, running every seed at once "
            "in JAX. Writes one TUM trajectory per seed and metrics.json: per seed the "
            "translational / rotational RMSE of the absolute pose error over the converged "
            "part, the convergence time (first estimate within 0.5 m of the ground truth) "
            "and failure (not converged within the first 95 % of the sequence), and their "
            "mean / median / std. Parameters: a nav2 (amcl: ros__parameters: ...), ROS 1 "
            "amcl or GMCL parameter file (--config; see configs/) and --set NAME=VALUE."
        ),
    )
    p.add_argument("sequence", metavar="SEQDIR", help="sequence directory")
    p.add_argument("--method", choices=("amcl", "gmcl"), default="amcl",
                   help="particle filter (default amcl)")
    p.add_argument("--map", type=Path, default=None, metavar="MAP.yaml",
                   help="map to localize in (default: SEQDIR/map.yaml, the BIM map)")
    p.add_argument("--seeds", type=int, default=30, help="runs with different seeds (default 30)")
    p.add_argument("--seed", type=int, default=0, help="root random seed (default 0)")
    p.add_argument("--global", dest="global_localization", action="store_true",
                   help="global localization: start without a pose (default: pose tracking "
                        "from the ground truth's first pose)")
    p.add_argument("--initial-pose", type=float, nargs=3, metavar=("X", "Y", "YAW"),
                   default=None, help="start pose for pose tracking (metres, radians)")
    p.add_argument("--config", type=Path, default=None, metavar="YAML",
                   help="filter parameters (nav2, ROS 1 amcl or GMCL names)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override one parameter (repeatable), e.g. --set max_particles=5000")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output folder")
    p.set_defaults(func=_cmd_localize)
