"""Robustness over world seeds: every method on many simulated worlds of each type.

:func:`world_seed_benchmark` simulates, for each world type and each world seed, one
sequence of the map (a new world: furniture, debris, humans and route all follow the seed;
humans in the worlds of odd seed), runs GBL pose tracking from perturbed starts on it and
scores every run with the robust rule (:func:`~.metrics.convergence`).  The result holds
one row per run and a summary per world type: success rate, median RMSE over the
successful runs and over all runs, the largest error of a successful run after convergence.

Tune on one set of world seeds and report on another: ``seeds`` is explicit for that.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..errors import ParameterError

#: World types of the simulator, in the order the tables show them.
WORLD_TYPES = ("empty", "reality", "disaster")


def _check(worlds: Sequence[str], seeds: Sequence[int], starts: int, duration: float) -> None:
    for w in worlds:
        if w not in WORLD_TYPES:
            raise ParameterError(f"unknown world type {w!r}; expected one of "
                                 f"{', '.join(WORLD_TYPES)}")
    if len(seeds) == 0:
        raise ParameterError("world seeds: need at least one")
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0:
            raise ParameterError(f"world seeds must be integers >= 0, got {s!r}")
    if isinstance(starts, bool) or not isinstance(starts, (int, np.integer)) or starts < 1:
        raise ParameterError(f"starts must be an integer >= 1, got {starts!r}")
    if not (isinstance(duration, (int, float)) and duration > 0):
        raise ParameterError(f"duration must be > 0 s, got {duration!r}")


METHODS = ("gbl", "gmcl+gbl")


def world_seed_benchmark(grid: Any, pgbm: Any, seeds: Sequence[int], *,
                         worlds: Sequence[str] = WORLD_TYPES, duration: float = 120.0,
                         starts: int = 3, perturbation: tuple[float, float] = (0.3, np.radians(10.0)),
                         num_humans: int = 3, gbl_config: Any = None,
                         methods: Sequence[str] = ("gbl",), global_seeds: int = 10,
                         progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """GBL pose tracking (and GMCL+GBL global localization) on ``len(seeds)`` worlds of each
    type in ``worlds``.

    Args:
        grid: the BIM occupancy grid the worlds are made from (and localized in).
        pgbm: its pose-graph-based map.
        seeds: world seeds (each gives a new world, route and humans); a world of odd seed
            has ``num_humans`` walking humans, so a seed's sequence never depends on the list.
        duration: seconds per sequence.
        starts: GBL's perturbed starts per sequence (start 0 unperturbed, as in ``run_gbl``).
        methods: ``gbl`` (pose tracking) and / or ``gmcl+gbl`` (from an unknown start,
            ``global_seeds`` seeds; GMCL's own global runs are scored too, as ``gmcl``).
        progress: called with one line per finished sequence.

    Returns:
        ``{"seeds", "worlds", "methods", "duration_s", "starts", "global_seeds",
        "runs": [{"method", "world", "seed", "humans", "start", "success",
        "trans_rmse_m", "max_error_m", "time_lost_fraction", "relocalizations",
        "final_error_m"}, ...], "summary": {method: {world: {"runs", "success_rate",
        "trans_rmse_m_median" (successful), "trans_rmse_m_median_all",
        "max_error_m_successful"}}}}``; for ``gmcl+gbl`` also ``"lost_where_gmcl_converged"``
        (runs that end lost although GMCL alone, same seed, succeeded).
    """
    import jax

    from ..filters import run_filter
    from ..gbl import default_gmcl, run_gbl, run_gmcl_gbl
    from ..sim import SimConfig, simulate
    from ..sim.pipeline import SUITE_AGENTS

    _check(worlds, seeds, starts, duration)
    seeds = [int(s) for s in seeds]
    for m in methods:
        if m not in METHODS:
            raise ParameterError(f"unknown method {m!r}; expected one of {', '.join(METHODS)}")
    runs: list[dict[str, Any]] = []

    def add(method, w, seed, humans, metrics):
        for r in metrics["seeds"]:
            runs.append({"method": method, "world": w, "seed": seed, "humans": humans,
                         "start": r["seed"], "success": r["success"],
                         "trans_rmse_m": r["trans_rmse_m"], "max_error_m": r["max_error_m"],
                         "time_lost_fraction": r["time_lost_fraction"],
                         "relocalizations": r["relocalizations"],
                         "final_error_m": r["final_error_m"]})

    gmcl = default_gmcl() if "gmcl+gbl" in methods else None
    for w in worlds:
        for seed in seeds:
            t0 = time.perf_counter()
            humans = num_humans if seed % 2 else 0
            cfg = SimConfig(world=w, seed=seed, duration=float(duration), num_agents=humans,
                            agent_mode=SUITE_AGENTS[w][1])
            seq = simulate(grid, cfg, map_name="map", name=f"{w}-{seed}").sequence
            line = []
            if "gbl" in methods:
                res = run_gbl(jax.random.key(seed), pgbm, seq, num_starts=starts,
                              perturbation=perturbation, config=gbl_config, grid=grid)
                m = res.metrics()
                add("gbl", w, seed, humans, m)
                line.append(f"GBL {starts - m['summary']['num_failed']}/{starts}")
            if "gmcl+gbl" in methods:
                key = jax.random.fold_in(jax.random.key(seed), 1)
                g = run_filter(key, gmcl, grid, seq, num_seeds=global_seeds,
                               global_localization=True)
                add("gmcl", w, seed, humans, g.metrics())
                res = run_gmcl_gbl(key, pgbm, grid, seq, num_seeds=global_seeds, gmcl=gmcl,
                                   config=gbl_config, gmcl_result=g)
                m = res.metrics()
                add("gmcl+gbl", w, seed, humans, m)
                line.append(f"GMCL+GBL {global_seeds - m['summary']['num_failed']}/{global_seeds}")
            if progress:
                progress(f"{w} world seed {seed} ({humans} humans): {', '.join(line)} "
                         f"successful, {time.perf_counter() - t0:.0f} s")
    methods_out = [m for m in ("gbl", "gmcl", "gmcl+gbl") if any(r["method"] == m for r in runs)]
    return {"seeds": seeds, "worlds": list(worlds), "methods": methods_out,
            "duration_s": float(duration), "starts": int(starts),
            "global_seeds": int(global_seeds), "runs": runs,
            "summary": {m: summarize_runs([r for r in runs if r["method"] == m], worlds)
                        for m in methods_out}}


def summarize_runs(runs: list[dict[str, Any]], worlds: Sequence[str]) -> dict[str, Any]:
    """Per world type: runs, success rate, median RMSE of the successful / all runs, the
    largest error of a successful run after convergence."""
    out = {}
    for w in worlds:
        rs = [r for r in runs if r["world"] == w]
        ok = [r for r in rs if r["success"]]
        med = lambda v: float(np.median(v)) if len(v) else None
        out[w] = {"runs": len(rs), "success_rate": len(ok) / len(rs) if rs else None,
                  "trans_rmse_m_median": med([r["trans_rmse_m"] for r in ok]),
                  "trans_rmse_m_median_all": med([r["trans_rmse_m"] for r in rs]),
                  "max_error_m_successful": max((r["max_error_m"] for r in ok), default=None)}
    return out


def lost_where_gmcl_converged(result: dict[str, Any]) -> list[dict[str, Any]]:
    """GMCL+GBL runs that end more than 0.5 m off although GMCL alone succeeded on the same
    world and seed (the hand-off must never lose a robot GMCL had)."""
    g = {(r["world"], r["seed"], r["start"]): r for r in result["runs"] if r["method"] == "gmcl"}
    return [r for r in result["runs"] if r["method"] == "gmcl+gbl"
            and g.get((r["world"], r["seed"], r["start"]), {}).get("success")
            and not (r["final_error_m"] is not None and r["final_error_m"] <= 0.5)]


def markdown(result: dict[str, Any]) -> str:
    """The summary as Markdown tables (one row per world type and method)."""
    seeds = result["seeds"]
    glob = (f"; GMCL and GMCL+GBL: global localization, {result['global_seeds']} seeds"
            if "gmcl+gbl" in result["methods"] else "")
    intro = (f"{len(seeds)} world seeds per world type ({seeds[0]}..{seeds[-1]}), "
             f"{result['duration_s']:g} s sequences, humans in the worlds of odd seed. GBL: "
             f"pose tracking from {result['starts']} starts perturbed by 0.3 m / 10 deg{glob}. "
             "A run succeeds when, after first coming within 0.5 m, it is farther for at most "
             "5 % of its scans and ends within 0.5 m; a global run (GMCL, GMCL+GBL) from the "
             "scan on where it first claims the pose (x, y, yaw variances all below 0.05).")
    header = ("| method | world | runs | success | median RMSE (successful) [cm] | "
              "median RMSE (all) [cm] | max error after convergence (successful) [m] |")
    lines = [intro, "", header, "|---|---|---|---|---|---|---|"]
    f = lambda v, k=100.0: "-" if v is None else f"{v * k:.2f}"
    for m in result["methods"]:
        for w, row in result["summary"][m].items():
            lines.append(f"| {m.upper()} | {w} | {row['runs']} | "
                         f"{100 * row['success_rate']:.1f} % | {f(row['trans_rmse_m_median'])} | "
                         f"{f(row['trans_rmse_m_median_all'])} | "
                         f"{f(row['max_error_m_successful'], 1.0)} |")
    if "gmcl+gbl" in result["methods"]:
        lost = lost_where_gmcl_converged(result)
        lines += ["", f"GMCL+GBL runs that end lost where GMCL alone succeeded: {len(lost)}"
                  + ("" if not lost else " (" + ", ".join(
                      f"{r['world']} {r['seed']}/{r['start']}" for r in lost) + ")")]
    return "\n".join(lines) + "\n"


def figure(result: dict[str, Any], path: Any) -> None:
    """Per-run translational RMSE per world type and method (log scale; every run, failed
    ones as red crosses), with the success rate above each group."""
    from pathlib import Path

    from .report import COLORS, LABELS, _plt, _save

    plt = _plt()
    methods, worlds = result["methods"], result["worlds"]
    fig, ax = plt.subplots(figsize=(max(6, 2.2 * len(worlds) * max(len(methods), 1) / 1.5), 4.5))
    width = 0.8 / max(len(methods), 1)
    rng = np.random.default_rng(0)     # horizontal jitter of the dots only
    for k, m in enumerate(methods):
        for j, w in enumerate(worlds):
            rs = [r for r in result["runs"] if r["method"] == m and r["world"] == w]
            x = j + (k - (len(methods) - 1) / 2) * width
            ok = np.array([100 * r["trans_rmse_m"] for r in rs if r["success"]])
            bad = np.array([100 * r["trans_rmse_m"] for r in rs if not r["success"]])
            if ok.size:
                ax.boxplot([ok], positions=[x], widths=width * 0.8, showfliers=False,
                           patch_artist=True, manage_ticks=False,
                           boxprops={"facecolor": COLORS[m], "alpha": 0.45},
                           medianprops={"color": "k"})
                ax.plot(x + rng.uniform(-0.25, 0.25, ok.size) * width, ok, ".",
                        color=COLORS[m], ms=3)
            if bad.size:
                ax.plot(x + rng.uniform(-0.25, 0.25, bad.size) * width, bad, "x", color="red",
                        ms=5, mew=1.2)
            rate = result["summary"][m][w]["success_rate"]
            ax.annotate(f"{100 * rate:.0f} %" if rate is not None else "-", (x, 1.0),
                        xycoords=("data", "axes fraction"), xytext=(0, 3),
                        textcoords="offset points", ha="center", va="bottom", fontsize=9)
        ax.plot([], [], "s", color=COLORS[m], alpha=0.6, label=LABELS[m])
    ax.plot([], [], "x", color="red", label="failed run")
    ax.set_xticks(range(len(worlds)))
    ax.set_xticklabels(worlds)
    ax.set_yscale("log")
    ax.set_ylabel("translational RMSE per run [cm]")
    ax.set_title(f"{len(result['seeds'])} world seeds per world type: success rate (top) and "
                 "RMSE of every run", fontsize=10, pad=18)
    ax.grid(True, axis="y", alpha=0.3, which="both")
    ax.legend(loc="upper left", fontsize=8)
    _save(fig, Path(path))
    plt.close(fig)


__all__ = ["METHODS", "WORLD_TYPES", "figure", "lost_where_gmcl_converged", "markdown",
           "summarize_runs", "world_seed_benchmark"]
