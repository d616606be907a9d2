"""The result of running a localizer over a sequence, and its metrics."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..errors import ParameterError
from .metrics import localization_metrics


@dataclasses.dataclass(frozen=True)
class RunResult:
    """Result of a localization run over a sequence (numpy arrays, seeds first): what
    :func:`~ogm2pgbm_jax.filters.run_filter`, :func:`~ogm2pgbm_jax.gbl.run_gbl` and
    :func:`~ogm2pgbm_jax.gbl.run_gmcl_gbl` return.

    Attributes:
        method: ``"amcl"``, ``"gmcl"``, ``"gbl"`` or ``"gmcl+gbl"``.
        sequence: the sequence's name.
        stamps: (T,) scan stamps, seconds.
        poses: (S, T, 3) estimated ``T_map_base`` at every scan.
        covariances: (S, T, 3, 3).
        info: the method's per-scan information, (S, T, ...) arrays (the filters'
            :class:`~ogm2pgbm_jax.filters.Info`, the GBL's ``GBLRunInfo``).
        ground_truth: (T, 3) or None.
        global_localization: whether the runs started without a pose.
        wall_s: seconds for the whole call (compilation included on the first call).
    """

    method: str
    sequence: str
    stamps: np.ndarray
    poses: np.ndarray
    covariances: np.ndarray
    info: Any
    ground_truth: np.ndarray | None
    global_localization: bool
    wall_s: float

    @property
    def num_seeds(self) -> int:
        return int(self.poses.shape[0])

    def metrics(self, threshold: float = 0.5, horizon: float = 0.95) -> dict[str, Any]:
        """``metrics.json`` content (see :func:`ogm2pgbm_jax.localize.metrics.localization_metrics`)."""
        if self.ground_truth is None:
            raise ParameterError(f"sequence {self.sequence!r} has no ground truth to score against")
        reloc = getattr(self.info, "relocalized", None)    # GBL: (S, T) flags
        out = localization_metrics(self.stamps, self.poses, self.ground_truth, threshold, horizon,
                                   relocalizations=reloc)
        return {"method": self.method, "sequence": self.sequence, "num_seeds": self.num_seeds,
                "global_localization": self.global_localization, **out}
