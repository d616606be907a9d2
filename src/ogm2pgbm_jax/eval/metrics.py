"""Localization metrics: absolute pose error (evo's APE) and the paper's convergence rules.

APE (Grupp, evo): for estimate ``P`` and reference ``Q`` at the same stamp, the error pose
is ``E = Q^-1 P``; the translation error is ``|t(E)| = |t_P - t_Q|`` (metres) and the
rotation error the angle of ``E``, ``|wrap(yaw_P - yaw_Q)|`` in the plane (reported in
degrees).  ``RMSE = sqrt(mean(e^2))``.  No alignment: localization happens in the known map
frame.

Convergence (the paper, after Zimmerman et al. 2022): a run has *converged* at the first
stamp where its translation error is at most ``threshold`` (0.5 m); it *failed* if that
does not happen within the first ``horizon`` (95 %) of the sequence's duration.  The RMSE
of a run is taken over the converged part (from the convergence stamp on); a run that
never converges has NaN errors.  Convergence time is measured from the first stamp.  The
summary gives statistics over the runs that have a value, and the median convergence time
over all runs with failed ones counted as infinite (None when half or more fail).

Everything is vectorised over leading (seed) axes and works on numpy arrays; the summary
statistics skip NaN (a run without a value).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ParameterError


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def ape_errors(estimate: Any, reference: Any) -> tuple[np.ndarray, np.ndarray]:
    """Translation (m) and rotation (deg) errors of poses ``(..., T, 3)`` against ``(T, 3)``.

    Returns:
        ``(trans, rot_deg)``, each of the estimate's shape without the last axis.
    """
    est = np.asarray(estimate, np.float64)
    ref = np.asarray(reference, np.float64)
    if est.ndim < 2 or est.shape[-1] != 3 or ref.ndim != 2 or ref.shape[-1] != 3 \
            or est.shape[-2] != ref.shape[0]:
        raise ParameterError(f"poses must be (..., T, 3) against (T, 3), got {est.shape} and "
                             f"{ref.shape}")
    trans = np.hypot(est[..., 0] - ref[..., 0], est[..., 1] - ref[..., 1])
    rot = np.degrees(np.abs(_wrap(est[..., 2] - ref[..., 2])))
    return trans, rot


def rmse(errors: Any, mask: Any = None, axis: int = -1) -> np.ndarray:
    """``sqrt(mean(e^2))`` over ``axis``, only where ``mask`` (NaN where nothing is left)."""
    e = np.asarray(errors, np.float64)
    m = np.ones(e.shape, bool) if mask is None else np.broadcast_to(np.asarray(mask, bool), e.shape)
    n = m.sum(axis=axis)
    s = np.where(m, e * e, 0.0).sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.sqrt(s / np.maximum(n, 1)), np.nan)


def convergence(trans_errors: Any, stamps: Any, threshold: float = 0.5,
                horizon: float = 0.95) -> dict[str, np.ndarray]:
    """The paper's convergence rules for translation errors ``(..., T)`` at ``stamps`` (T,).

    Returns:
        dict of arrays over the leading axes: ``index`` (int, first converged stamp, -1 if
        never), ``converged`` (bool: converged at all), ``convergence_time_s`` (float, NaN
        if never), ``failed`` (bool: not converged within ``horizon`` of the duration).
    """
    e = np.asarray(trans_errors, np.float64)
    t = np.asarray(stamps, np.float64).reshape(-1)
    if e.shape[-1] != t.shape[0] or t.shape[0] == 0:
        raise ParameterError(f"errors {e.shape} and stamps {t.shape} differ in length")
    if not (threshold > 0 and 0 < horizon <= 1):
        raise ParameterError(f"threshold must be > 0 m and horizon in (0, 1], got {threshold!r}, "
                             f"{horizon!r}")
    ok = e <= threshold
    any_ok = ok.any(axis=-1)
    index = np.where(any_ok, ok.argmax(axis=-1), -1)
    time_s = np.where(any_ok, t[np.maximum(index, 0)] - t[0], np.nan)
    limit = horizon * (t[-1] - t[0])
    failed = ~any_ok | (time_s > limit + 1e-9)
    return {"index": index, "converged": any_ok, "convergence_time_s": time_s, "failed": failed}


def summary(values: Any) -> dict[str, float | None]:
    """Mean, median, std (population), min, max over the finite values (None if none)."""
    v = np.asarray(values, np.float64).reshape(-1)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": None, "median": None, "std": None, "min": None, "max": None, "count": 0}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "std": float(v.std()),
            "min": float(v.min()), "max": float(v.max()), "count": int(v.size)}


def localization_metrics(stamps: Any, estimates: Any, reference: Any, threshold: float = 0.5,
                         horizon: float = 0.95) -> dict[str, Any]:
    """Per-seed and summary metrics of runs ``(S, T, 3)`` against ``reference`` (T, 3).

    Returns:
        ``{"seeds": [{"seed", "trans_rmse_m", "rot_rmse_deg", "converged",
        "convergence_time_s", "failed"}, ...], "summary": {...}}`` (the ``metrics.json``
        layout; NaN becomes None).
    """
    est = np.asarray(estimates, np.float64)
    if est.ndim == 2:
        est = est[None]
    trans, rot = ape_errors(est, reference)
    conv = convergence(trans, stamps, threshold, horizon)
    t_idx = np.arange(trans.shape[-1])
    part = (conv["index"][:, None] >= 0) & (t_idx[None, :] >= conv["index"][:, None])
    t_rmse = rmse(trans, part)
    r_rmse = rmse(rot, part)

    def num(x):
        x = float(x)
        return x if np.isfinite(x) else None

    seeds = [
        {"seed": i, "trans_rmse_m": num(t_rmse[i]), "rot_rmse_deg": num(r_rmse[i]),
         "converged": bool(conv["converged"][i]),
         "convergence_time_s": num(conv["convergence_time_s"][i]),
         "failed": bool(conv["failed"][i])}
        for i in range(est.shape[0])
    ]
    n = est.shape[0]
    # Median over all runs with the failed ones counted as never converging: unlike the
    # median over the converged runs, it does not favour a method that converges only on
    # its easy runs.
    t_all = np.where(conv["failed"], np.inf, conv["convergence_time_s"])
    med_all = float(np.median(t_all)) if n else float("nan")
    return {
        "threshold_m": threshold,
        "horizon": horizon,
        "seeds": seeds,
        "summary": {
            "trans_rmse_m": summary(t_rmse),
            "rot_rmse_deg": summary(r_rmse),
            "convergence_time_s": summary(conv["convergence_time_s"]),
            "convergence_time_s_median_all": num(med_all),
            "converged_fraction": float(conv["converged"].mean()) if n else None,
            "failed_fraction": float(conv["failed"].mean()) if n else None,
            "num_failed": int(conv["failed"].sum()),
        },
    }
