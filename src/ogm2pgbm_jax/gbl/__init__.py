"""Graph-based localization: sliding-window Levenberg-Marquardt scan matching on the PGBM."""

from .lm import LMInfo, levenberg_marquardt, robust_cost, robust_weight

__all__ = ["LMInfo", "levenberg_marquardt", "robust_cost", "robust_weight"]
