"""Solvers shared by the graph-based localizer and map alignment: robust losses
(:mod:`.robust`) and the batched robust Levenberg-Marquardt solver (:mod:`.lm`)."""

from .lm import LMInfo, levenberg_marquardt
from .robust import ROBUST, robust_cost, robust_weight

__all__ = ["LMInfo", "ROBUST", "levenberg_marquardt", "robust_cost", "robust_weight"]
