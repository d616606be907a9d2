"""Robustness over world seeds: every method on many simulated worlds of each type.

:func:`world_seed_benchmark` simulates, for each world type and each world seed, one
sequence of the map (a new world: furniture, debris, humans and route all follow the seed;
humans in every second world), runs GBL pose tracking from perturbed starts on it and
scores every run with the robust rule (:func:`~.metrics.convergence`).  The result holds
one row per run and a summary per world type: success rate, median RMSE over the
successful runs and over all runs, the largest error of a successful run after convergence.

Tune on one set of world seeds and report on another: ``seeds`` is explicit for that.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Sequence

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


def world_seed_benchmark(grid: Any, pgbm: Any, seeds: Sequence[int], *,
                         worlds: Sequence[str] = WORLD_TYPES, duration: float = 120.0,
                         starts: int = 3, perturbation: tuple[float, float] = (0.3, np.radians(10.0)),
                         num_humans: int = 3, gbl_config: Any = None,
                         progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """GBL pose tracking on ``len(seeds)`` worlds of each type in ``worlds``.

    Args:
        grid: the BIM occupancy grid the worlds are made from (and localized in).
        pgbm: its pose-graph-based map.
        seeds: world seeds (each gives a new world, route and humans); world ``i`` of the
            list has ``num_humans`` walking humans when ``i`` is odd.
        duration: seconds per sequence.
        starts: perturbed starts per sequence (start 0 unperturbed, as in ``run_gbl``).
        progress: called with one line per finished sequence.

    Returns:
        ``{"seeds", "worlds", "duration_s", "starts", "runs": [{"world", "seed",
        "humans", "start", "success", "trans_rmse_m", "max_error_m", "time_lost_fraction",
        "relocalizations"}, ...], "summary": {world: {"runs", "success_rate",
        "trans_rmse_m_median" (successful), "trans_rmse_m_median_all",
        "max_error_m_successful"}}}``.
    """
    import jax

    from ..gbl import run_gbl
    from ..sim import SimConfig, simulate
    from ..sim.simulate import SUITE_AGENTS

    seeds = [int(s) for s in seeds]
    _check(worlds, seeds, starts, duration)
    runs: list[dict[str, Any]] = []
    for w in worlds:
        for i, seed in enumerate(seeds):
            t0 = time.perf_counter()
            humans = num_humans if i % 2 else 0
            cfg = SimConfig(world=w, seed=seed, duration=float(duration), num_agents=humans,
                            agent_mode=SUITE_AGENTS[w][1])
            seq = simulate(grid, cfg, map_name="map", name=f"{w}-{seed}").sequence
            res = run_gbl(jax.random.key(seed), pgbm, seq, num_starts=starts,
                          perturbation=perturbation, config=gbl_config, grid=grid)
            m = res.metrics()
            for r in m["seeds"]:
                runs.append({"world": w, "seed": seed, "humans": humans, "start": r["seed"],
                             "success": r["success"], "trans_rmse_m": r["trans_rmse_m"],
                             "max_error_m": r["max_error_m"],
                             "time_lost_fraction": r["time_lost_fraction"],
                             "relocalizations": r["relocalizations"]})
            if progress:
                ok = sum(r["success"] for r in m["seeds"])
                progress(f"{w} world seed {seed} ({humans} humans): {ok}/{starts} successful, "
                         f"median RMSE {100 * m['summary']['trans_rmse_m_all']['median']:.1f} cm, "
                         f"{time.perf_counter() - t0:.0f} s")
    return {"seeds": seeds, "worlds": list(worlds), "duration_s": float(duration),
            "starts": int(starts), "runs": runs, "summary": summarize_runs(runs, worlds)}


def summarize_runs(runs: list[dict[str, Any]], worlds: Sequence[str]) -> dict[str, Any]:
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


def markdown(result: dict[str, Any]) -> str:
    """The summary as a Markdown table (one row per world type)."""
    s = result["summary"]
    lines = [f"GBL pose tracking, {len(result['seeds'])} world seeds per world type "
             f"({result['seeds'][0]}..{result['seeds'][-1]}), {result['starts']} perturbed "
             f"starts each, {result['duration_s']:g} s sequences, humans in every second world.",
             "", "| world | runs | success | median RMSE (successful) [cm] | median RMSE (all) [cm] "
             "| max error after convergence (successful) [m] |", "|---|---|---|---|---|---|"]
    f = lambda v, k=100.0: "-" if v is None else f"{v * k:.2f}"
    for w, row in s.items():
        lines.append(f"| {w} | {row['runs']} | {100 * row['success_rate']:.1f} % | "
                     f"{f(row['trans_rmse_m_median'])} | {f(row['trans_rmse_m_median_all'])} | "
                     f"{f(row['max_error_m_successful'], 1.0)} |")
    return "\n".join(lines) + "\n"


__all__ = ["WORLD_TYPES", "markdown", "summarize_runs", "world_seed_benchmark"]
