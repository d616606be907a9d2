"""The layer every localizer shares, below the filters and the GBL: what they read from a
sequence (:mod:`.sequence`), what they return (:mod:`.result`) and how a run is scored
(:mod:`.metrics`: evo's APE / RPE, the robust convergence rule and the paper's)."""

from .metrics import claimed_from_covariance, convergence, localization_metrics, paper_convergence
from .result import RunResult
from .sequence import SequenceArrays, sequence_arrays

__all__ = ["RunResult", "SequenceArrays", "claimed_from_covariance", "convergence", "localization_metrics",
           "paper_convergence", "sequence_arrays"]
