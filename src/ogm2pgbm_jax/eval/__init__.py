"""Evaluation: localization metrics (evo's APE / RPE, the paper's convergence rules), the
``reproduce`` job (runner, cache, tables, figures) and seed-axis scale-out over devices."""

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, globals(), {
    "..localize.metrics": ["align_poses", "ape", "ape_errors", "associate",
                 "claimed_from_covariance", "convergence",
                 "distance_pairs", "localization_metrics", "paper_convergence", "rmse", "rpe",
                 "stats", "summary", "umeyama_se2"],
})


__all__ = [
    "align_poses",
    "ape",
    "ape_errors",
    "associate",
    "claimed_from_covariance",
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
