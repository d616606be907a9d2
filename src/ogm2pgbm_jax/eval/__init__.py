"""Evaluation: localization metrics (evo's APE / RPE, the paper's convergence rules), the
``reproduce`` job (runner, cache, tables, figures) and seed-axis scale-out over devices."""

from .metrics import (
    align_poses,
    ape,
    ape_errors,
    associate,
    convergence,
    distance_pairs,
    localization_metrics,
    paper_convergence,
    rmse,
    rpe,
    stats,
    summary,
    umeyama_se2,
)

__all__ = [
    "align_poses",
    "ape",
    "ape_errors",
    "associate",
    "convergence",
    "distance_pairs",
    "localization_metrics",
    "paper_convergence",
    "rmse",
    "rpe",
    "stats",
    "summary",
    "umeyama_se2",
]
