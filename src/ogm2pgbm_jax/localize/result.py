"""The result of running a localizer over a sequence, and its metrics."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..errors import ParameterError
from .metrics import claimed_from_covariance, localization_metrics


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

    def metrics(self, threshold: float = 0.5, horizon: float = 0.95,
                claim_variance: float = 0.05) -> dict[str, Any]:
        """``metrics.json`` content (see :func:`ogm2pgbm_jax.localize.metrics.localization_metrics`).

        A global localization run is judged from the scan on where it first claims the pose:
        its x, y and yaw variances all below ``claim_variance`` (m^2, m^2, rad^2; GMCL+GBL's
        hand-off test, ``run_gmcl_gbl(handoff_cov=0.05)``), see
        :func:`~ogm2pgbm_jax.localize.metrics.convergence`.  Pose tracking: every scan."""
        if self.ground_truth is None:
            raise ParameterError(f"sequence {self.sequence!r} has no ground truth to score against")
        reloc = getattr(self.info, "relocalized", None)    # GBL: (S, T) flags
        claimed = claimed_from_covariance(self.covariances, claim_variance) \
            if self.global_localization else None
        out = localization_metrics(self.stamps, self.poses, self.ground_truth, threshold, horizon,
                                   relocalizations=reloc, claimed=claimed)
        return {"method": self.method, "sequence": self.sequence, "num_seeds": self.num_seeds,
                "global_localization": self.global_localization,
                "claim_variance": claim_variance if self.global_localization else None, **out}
