"""Graph-based localization: sliding-window Levenberg-Marquardt scan matching on the PGBM."""

from .lm import LMInfo, levenberg_marquardt, robust_cost, robust_weight
from .tracker import GBLConfig, TrackInfo, make_tracker, probability_field, scan_points

__all__ = [
    "GBLConfig",
    "LMInfo",
    "TrackInfo",
    "levenberg_marquardt",
    "make_tracker",
    "probability_field",
    "robust_cost",
    "robust_weight",
    "scan_points",
]
