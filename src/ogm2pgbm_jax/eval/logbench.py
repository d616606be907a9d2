"""Every method on a real log: :func:`log_benchmark` (``ogm2pgbm-jax reproduce --log LOG``).

What it does, in order (and says so in its result):

1. **Map**: the given occupancy grid, or one built from the log at its reference poses
   (:func:`~ogm2pgbm_jax.mapping.map_from_scans`); its pose-graph-based map for the GBL
   (:func:`~ogm2pgbm_jax.pgbm.ogm_to_pgbm`, simulated with the log's own scanner, its range
   capped at the mapping range).
2. **Odometry**: the log's own, or, where the log's odometry has been corrected along with
   its poses (it never strays more than :data:`CORRECTED_ODOMETRY` metres from the reference
   over the whole log, as in the corrected Radish logs), odometry synthesized from the
   reference poses' steps (:mod:`ogm2pgbm_jax.sim.odometry`: its noise model, with a seed).
3. **Runs**, ``seeds`` each: pose tracking by AMCL and GMCL (started at the reference pose
   with their initial covariance) and by the GBL (starts perturbed by 0.3 m / 10 deg, start 0
   unperturbed), and global localization by AMCL, GMCL and GMCL+GBL; the settings are the
   packaged ones for real logs (``amcl_logs``, ``gmcl_logs``, ``gbl_logs``) unless given.
4. **Scores**: the same robust rule as the simulated suite (:func:`~.metrics.convergence`)
   and the paper's rule beside it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..filters.config import DEFAULT_CONFIGS, DEFAULT_GBL_CONFIGS
from ..mapping.defaults import DEFAULT_MAX_RANGE

#: A log's odometry that stays this close (m) to its reference poses (after both start at
#: the same pose) has been corrected with them and cannot serve as odometry.
CORRECTED_ODOMETRY = 0.25

#: (method, global) pairs of the benchmark, in the order the tables show them.
RUNS = (("amcl", False), ("gmcl", False), ("gbl", False),
        ("amcl", True), ("gmcl", True), ("gmcl+gbl", True))
METHOD_NAMES = ("amcl", "gmcl", "gbl", "amcl-global", "gmcl-global", "gmcl+gbl")

#: The packaged settings for real logs, per method: what ``localize`` runs for a
#: differential robot (the logs' robots).
LOG_CONFIGS = {"amcl": DEFAULT_CONFIGS[("differential", "amcl", False)],
               "gmcl": DEFAULT_CONFIGS[("differential", "gmcl", False)],
               "gbl": DEFAULT_GBL_CONFIGS["differential"]}


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if len(values) else None


def _cell(v: float | None, scale: float = 100.0) -> str:
    return "-" if v is None else f"{v * scale:.2f}"


def _name(method: str, glob: bool) -> str:
    return f"{method}-global" if glob and method in ("amcl", "gmcl") else method


def odometry_drift(sequence: Any) -> float:
    """Largest distance (m) between the log's odometry and its reference poses at the scans,
    once the odometry is moved to start at the first reference pose."""
    from .. import se2

    odom = sequence.scan_odometry()
    ref = sequence.scan_groundtruth()
    rel = np.asarray(se2.between(odom[:1], odom))
    moved = np.asarray(se2.compose(ref[:1], rel))
    return float(np.hypot(*(moved[:, :2] - ref[:, :2]).T).max())


def _run_rows(method: str, glob: bool, metrics: dict[str, Any]) -> list[dict[str, Any]]:
    return [{"method": _name(method, glob), "global": glob, "seed": r["seed"],
             "success": r["success"], "trans_rmse_m": r["trans_rmse_m"],
             "rot_rmse_deg": r.get("rot_rmse_deg"), "max_error_m": r["max_error_m"],
             "final_error_m": r["final_error_m"], "time_lost_fraction": r["time_lost_fraction"],
             "convergence_time_s": r.get("convergence_time_s"),
             "relocalizations": r.get("relocalizations"),
             "paper_converged": (r.get("paper") or {}).get("converged")}
            for r in metrics["seeds"]]


def log_benchmark(sequence: Any, *, grid: Any = None, seeds: int = 10,
                  methods: Sequence[str] = METHOD_NAMES, odometry: str = "auto",
                  odom_seed: int = 0, odom_noise: Any = None, configs: dict[str, Any] | None = None,
                  seed: int = 0, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run every method on a real log (module docstring).

    Args:
        sequence: the log (a :class:`~ogm2pgbm_jax.sim.Sequence` with reference poses).
        grid: the map to localize in (default: built from the log).
        seeds: runs per method.
        methods: a subset of :data:`METHOD_NAMES`.
        odometry: ``"auto"`` (synthesize where the log's odometry is corrected), ``"log"`` or
            ``"synthetic"``.
        odom_seed, odom_noise: the synthetic odometry's seed and
            :class:`~ogm2pgbm_jax.sim.odometry.StepNoise` (default: its defaults).
        configs: ``{"amcl"|"gmcl"|"gbl": config}`` instead of the packaged log settings.
        seed: root seed of the runs.
        progress: called with one line per finished method.

    Returns:
        ``{"log", "map", "odometry", "settings", "seeds", "runs": [...], "summary":
        {method: {...}}, "timings_s"}``; ``runs`` holds one row per run with its success
        under the robust rule and the paper's.
    """
    import jax

    from ..filters import amcl, gmcl, run_filter
    from ..gbl import load_config, run_gbl, run_gmcl_gbl
    from ..mapping import map_from_scans
    from ..pgbm import ogm_to_pgbm
    from ..sensors.lidar import LidarSpec
    from ..sim.odometry import StepNoise, with_synthetic_odometry

    if not getattr(sequence, "has_groundtruth", False):
        raise ParameterError(f"log {getattr(sequence, 'name', '?')!r} has no reference poses: "
                             "a benchmark needs them to score the runs")
    if isinstance(seeds, bool) or not isinstance(seeds, (int, np.integer)) or seeds < 1:
        raise ParameterError(f"seeds must be an integer >= 1, got {seeds!r}")
    for m in methods:
        if m not in METHOD_NAMES:
            raise ParameterError(f"unknown method {m!r}; expected some of "
                                 f"{', '.join(METHOD_NAMES)}")
    if odometry not in ("auto", "log", "synthetic"):
        raise ParameterError(f"odometry must be 'auto', 'log' or 'synthetic', got {odometry!r}")
    say = progress or (lambda line: None)
    timings: dict[str, float] = {}
    t = time.perf_counter()
    map_note: dict[str, Any]
    if grid is None:
        built = map_from_scans(sequence)
        grid = built.grid
        map_note = {"source": "built from the log at its reference poses",
                    "max_range_m": built.max_range}
        cap = built.max_range
    else:
        map_note = {"source": "given"}
        cap = min(float(sequence.lidar.range_max), DEFAULT_MAX_RANGE)
    map_note.update(shape=list(grid.shape), resolution=grid.resolution,
                    origin=list(grid.origin))
    lid = sequence.lidar
    plid = LidarSpec(num_beams=lid.num_beams, angle_min=lid.angle_min,
                     angle_increment=lid.angle_increment, range_min=lid.range_min,
                     range_max=min(float(lid.range_max), cap), scan_time=lid.scan_time,
                     name=f"{lid.name} (to {min(float(lid.range_max), cap):g} m)")
    timings["map"] = time.perf_counter() - t
    say(f"map {grid.width} x {grid.height} cells ({map_note['source']}) in "
        f"{timings['map']:.1f} s")
    t = time.perf_counter()
    drift = odometry_drift(sequence)
    synth = odometry == "synthetic" or (odometry == "auto" and drift < CORRECTED_ODOMETRY)
    if synth:
        noise = odom_noise or StepNoise()
        sequence = with_synthetic_odometry(sequence, noise, odom_seed)
        odo = {"source": "synthesized from the reference poses", "seed": int(odom_seed),
               "model": "Thrun et al. odometry motion model (AMCL diff), "
                        "ogm2pgbm_jax.sim.odometry", **noise.to_dict(),
               "log_odometry_drift_m": drift}
    else:
        odo = {"source": "the log's", "log_odometry_drift_m": drift}
    need_pgbm = any(m in methods for m in ("gbl", "gmcl+gbl"))
    pgbm = ogm_to_pgbm(grid, plid, where=str(sequence.name)) if need_pgbm else None
    timings["pgbm"] = time.perf_counter() - t
    if need_pgbm:
        say(f"PGBM: {len(pgbm.submaps)} submaps, {len(pgbm.node_poses)} nodes in "
            f"{timings['pgbm']:.1f} s")
    cfgs = {k: (configs or {}).get(k, v) for k, v in LOG_CONFIGS.items()}
    filt = {"amcl": amcl(cfgs["amcl"]), "gmcl": gmcl(cfgs["gmcl"])}
    gbl_cfg = load_config(cfgs["gbl"]) if isinstance(cfgs["gbl"], str) else cfgs["gbl"]
    root = jax.random.key(int(seed))
    runs: list[dict[str, Any]] = []
    results: dict[str, Any] = {}
    gmcl_global = None
    for k, (method, glob) in enumerate(RUNS):
        name = _name(method, glob)
        if name not in methods and not (name == "gmcl-global" and "gmcl+gbl" in methods):
            continue
        t = time.perf_counter()
        key = jax.random.fold_in(root, k)
        if method in ("amcl", "gmcl"):
            res = run_filter(key, filt[method], grid, sequence, num_seeds=seeds,
                             global_localization=glob)
            if name == "gmcl-global":
                gmcl_global = res
        elif method == "gbl":
            res = run_gbl(key, pgbm, sequence, num_starts=seeds, config=gbl_cfg, grid=grid,
                          convert_lidar=True)
        else:
            res = run_gmcl_gbl(jax.random.fold_in(root, 4), pgbm, grid, sequence,
                               num_seeds=seeds, gmcl=filt["gmcl"], config=gbl_cfg,
                               convert_lidar=True, gmcl_result=gmcl_global)
        timings[name] = time.perf_counter() - t
        if name in methods:
            m = res.metrics()
            rows = _run_rows(method, glob, m)
            runs += rows
            results[name] = res
            ok = sum(r["success"] for r in rows)
            say(f"{name}: {ok}/{seeds} successful in {timings[name]:.1f} s")
    summary = {}
    for name in [n for n in METHOD_NAMES if n in methods]:
        rs = [r for r in runs if r["method"] == name]
        ok = [r for r in rs if r["success"]]
        summary[name] = {
            "runs": len(rs), "success_rate": len(ok) / len(rs),
            "trans_rmse_m_median": _median([r["trans_rmse_m"] for r in ok]),
            "trans_rmse_m_median_all": _median([r["trans_rmse_m"] for r in rs]),
            "max_error_m_successful": max((r["max_error_m"] for r in ok), default=None),
            "time_lost_fraction_max": max((r["time_lost_fraction"] for r in ok), default=None),
            "convergence_time_s_median": _median([r["convergence_time_s"] for r in ok]),
            "convergence_time_s_max": max((r["convergence_time_s"] for r in ok), default=None),
            "paper_converged": sum(bool(r["paper_converged"]) for r in rs)}
    return {"log": str(sequence.name), "scans": int(sequence.num_scans),
            "duration_s": float(sequence.duration), "map": map_note, "odometry": odo,
            "settings": {k: (v if isinstance(v, str) else "custom") for k, v in cfgs.items()},
            "seeds": int(seeds), "seed": int(seed), "methods": [n for n in METHOD_NAMES
                                                                 if n in methods],
            "runs": runs, "summary": summary, "timings_s": timings,
            "_results": results, "_grid": grid, "_sequence": sequence}


def markdown(result: dict[str, Any]) -> str:
    """The benchmark's summary as a Markdown table, with what it did above it."""
    odo = result["odometry"]
    if odo["source"].startswith("synthesized"):
        odo_line = (f"odometry synthesized from the reference poses (the log's own stays within "
                    f"{odo['log_odometry_drift_m']:.2f} m of them: corrected), motion model "
                    f"alpha1..4 = {odo['alpha1']:g}, {odo['alpha2']:g}, {odo['alpha3']:g}, "
                    f"{odo['alpha4']:g}, seed {odo['seed']}")
    else:
        odo_line = (f"the log's own odometry (it drifts up to {odo['log_odometry_drift_m']:.2f} m "
                    "from the reference poses)")
    s = result["settings"]
    intro = (f"Log {result['log']}: {result['scans']} scans, {result['duration_s']:.0f} s; map "
             f"{result['map']['source']} ({result['map']['shape'][1]} x "
             f"{result['map']['shape'][0]} cells at {result['map']['resolution']:g} m); "
             f"{odo_line}. {result['seeds']} runs per method; settings {s['amcl']}, "
             f"{s['gmcl']}, {s['gbl']}. Pose tracking: AMCL and GMCL from the reference pose "
             "with their initial covariance, GBL from starts perturbed by 0.3 m / 10 deg; "
             "global: from no pose, judged from where it first claims the pose (x, y, yaw "
             "variances below 0.05). A run succeeds when, after first coming within 0.5 m, it "
             "is farther for at most 5 % of its scans and ends within 0.5 m; it converges "
             "after its last excursion beyond 0.5 m of 2 s or more (with scans seconds apart "
             "one bad scan is such an excursion, so a global run's convergence time can be "
             "that of a late one-scan blip).")
    lines = [intro, "", "| method | runs | success | median RMSE (successful) [cm] | "
             "median RMSE (all) [cm] | max error after convergence (successful) [m] | "
             "time lost, max (successful) | global: convergence time, median / max "
             "(successful) [s] | converged, paper's rule |",
             "|---|---|---|---|---|---|---|---|---|"]
    f = _cell
    for name, row in result["summary"].items():
        lines.append(f"| {name.upper()} | {row['runs']} | {100 * row['success_rate']:.0f} % | "
                     f"{f(row['trans_rmse_m_median'])} | {f(row['trans_rmse_m_median_all'])} | "
                     f"{f(row['max_error_m_successful'], 1.0)} | "
                     f"{f(row['time_lost_fraction_max'])} % | "
                     + (f"{f(row['convergence_time_s_median'], 1.0)} / "
                        f"{f(row['convergence_time_s_max'], 1.0)}"
                        if name.endswith("global") or name == "gmcl+gbl" else "-")
                     + f" | {row['paper_converged']}/{row['runs']} |")
    return "\n".join(lines) + "\n"


def figure(result: dict[str, Any], path: Any) -> None:
    """Left: the map with the reference path and seed 0 of every method; right: the
    translational error of every run over time (log scale), one colour per method."""
    from pathlib import Path

    from .report import _plt, _save

    plt = _plt()
    grid, seq, res = result["_grid"], result["_sequence"], result["_results"]
    gt = seq.scan_groundtruth()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 5.8),
                                  gridspec_kw={"width_ratios": [1.0, 1.25]})
    shade = np.full(grid.shape, 0.8)
    shade[grid.free] = 1.0
    shade[grid.occupied] = 0.0
    x0, y0 = grid.origin[0], grid.origin[1]
    ax.imshow(shade, cmap="gray", vmin=0, vmax=1, origin="lower", interpolation="nearest",
              extent=(x0, x0 + grid.width * grid.resolution, y0,
                      y0 + grid.height * grid.resolution))
    colors = plt.get_cmap("tab10")
    for k, (name, r) in enumerate(res.items()):
        ax.plot(r.poses[0, :, 0], r.poses[0, :, 1], lw=0.7, color=colors(k), alpha=0.8,
                label=f"{name.upper()} (seed 0)")
        err = np.hypot(*(r.poses[..., :2] - gt[None, :, :2]).transpose(2, 0, 1))
        for s in range(err.shape[0]):
            rate = 100 * result["summary"][name]["success_rate"]
            ax2.plot(seq.scan_stamps, np.maximum(err[s], 1e-3), lw=0.6, color=colors(k),
                     alpha=0.55, label=f"{name.upper()}: {rate:.0f} % ok" if s == 0 else None)
    ax.plot(gt[:, 0], gt[:, 1], "k--", lw=0.8, label="reference")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"{result['log']}: reference and seed 0 of every method", fontsize=10)
    ax2.axhline(0.5, color="red", lw=0.8, ls=":", label="0.5 m (lost)")
    ax2.set_yscale("log")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("translational error [m]")
    ax2.set_title(f"translational error of all {result['seeds']} runs per method",
                  fontsize=10)
    ax2.grid(True, alpha=0.3, which="both")
    ax2.legend(fontsize=7, loc="upper right", ncol=2)
    _save(fig, Path(path))
    plt.close(fig)


def public(result: dict[str, Any]) -> dict[str, Any]:
    """The result without its in-memory objects (what ``log_benchmark.json`` holds)."""
    return {k: v for k, v in result.items() if not k.startswith("_")}


__all__ = ["CORRECTED_ODOMETRY", "LOG_CONFIGS", "METHOD_NAMES", "figure", "log_benchmark",
           "markdown", "odometry_drift", "public"]
