"""Evaluation: localization metrics (APE, the paper's convergence rules)."""

from .metrics import ape_errors, convergence, localization_metrics, rmse, summary

__all__ = ["ape_errors", "convergence", "localization_metrics", "rmse", "summary"]
