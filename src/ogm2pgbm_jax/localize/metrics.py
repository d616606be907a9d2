"""Localization metrics: absolute pose error (evo's APE), the paper's convergence rule and
the robust rule that sees a lost robot.

APE (Grupp, evo): for estimate ``P`` and reference ``Q`` at the same stamp, the error pose
is ``E = Q^-1 P``; the translation error is ``|t(E)| = |t_P - t_Q|`` (metres) and the
rotation error the angle of ``E``, ``|wrap(yaw_P - yaw_Q)|`` in the plane (reported in
degrees).  ``RMSE = sqrt(mean(e^2))``.  No alignment: localization happens in the known map
frame.

Two convergence rules, side by side in every ``metrics.json``:

* **the paper's** (:func:`paper_convergence`, after Zimmerman et al. 2022): a run has
  converged at the first stamp where its translation error is at most ``threshold``
  (0.5 m); it failed if that does not happen within the first ``horizon`` (95 %) of the
  sequence.  A run that is lost one second after touching 0.5 m counts as converged.
* **the robust rule** (:func:`convergence`, the default): a run converges at the first stamp
  from which its error *stays* within ``threshold``, excursions shorter than
  ``max_excursion_s`` (2 s) allowed; it **failed** if it never does (or only after
  ``horizon``), if more than ``max_lost_fraction`` (5 %) of its scans after it first came
  within ``threshold`` are farther than that, or if its last pose is farther.  A global
  localizer is judged from the scan on where it first claims the pose (is confident:
  :func:`claimed_from_covariance`); before it, it has not found the robot yet, and its
  spread-out mean passing the truth by chance is no "first within ``threshold``".

Per run: RMSE from the (robust) convergence stamp on -- for a run that never converges from
the first stamp within ``threshold``, or over the whole run if there is none, so that a lost
run has a large RMSE rather than none --, the largest error after convergence, the time lost
(seconds and fraction of the scans after the first stamp within ``threshold``) and the
relocalizations when the method reports them.  Per cell: the success rate, the RMSE over the
successful runs and over all runs, and the paper's numbers beside them.

Everything works on numpy arrays with leading (seed) axes; the summary statistics skip NaN.
"""

from __future__ import annotations

import math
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


def paper_convergence(trans_errors: Any, stamps: Any, threshold: float = 0.5,
                      horizon: float = 0.95) -> dict[str, np.ndarray]:
    """The paper's convergence rule for translation errors ``(..., T)`` at ``stamps`` (T,).

    Returns:
        dict of arrays over the leading axes: ``index`` (int, first stamp within
        ``threshold``, -1 if never), ``converged`` (bool), ``convergence_time_s`` (float, NaN
        if never), ``failed`` (bool: not converged within ``horizon`` of the duration).
    """
    e, t = _check_rule(trans_errors, stamps, threshold, horizon)
    ok = e <= threshold
    any_ok = ok.any(axis=-1)
    index = np.where(any_ok, ok.argmax(axis=-1), -1)
    time_s = np.where(any_ok, t[np.maximum(index, 0)] - t[0], np.nan)
    limit = horizon * (t[-1] - t[0])
    failed = ~any_ok | (time_s > limit + 1e-9)
    return {"index": index, "converged": any_ok, "convergence_time_s": time_s, "failed": failed}


def _check_rule(trans_errors, stamps, threshold, horizon, *extra):
    e = np.asarray(trans_errors, np.float64)
    t = np.asarray(stamps, np.float64).reshape(-1)
    if e.shape[-1:] != t.shape or t.shape[0] == 0:
        raise ParameterError(f"errors {e.shape} and stamps {t.shape} differ in length")
    if not (threshold > 0 and 0 < horizon <= 1):
        raise ParameterError(f"threshold must be > 0 m and horizon in (0, 1], got {threshold!r}, "
                             f"{horizon!r}")
    for name, v, lo, hi in extra:
        if not (isinstance(v, (int, float)) and lo <= v <= hi):
            raise ParameterError(f"{name} must be in [{lo:g}, {hi:g}], got {v!r}")
    return e, t


def _scan_durations(t: np.ndarray) -> np.ndarray:
    """(T,) seconds each scan stands for: the gap to the next one (the last repeats the
    median gap; a single scan stands for 0 s)."""
    if t.size < 2:
        return np.zeros_like(t)
    d = np.diff(t)
    return np.r_[d, np.median(d)]


def convergence(trans_errors: Any, stamps: Any, threshold: float = 0.5, horizon: float = 0.95,
                max_excursion_s: float = 2.0, max_lost_fraction: float = 0.05,
                claimed: Any = None) -> dict[str, np.ndarray]:
    """The robust convergence rule for translation errors ``(..., T)`` at ``stamps`` (T,).

    A stretch of consecutive scans farther than ``threshold`` is an *excursion*; it lasts
    from its first scan to the next scan within ``threshold`` (to the last stamp when none
    follows).  The run converges at the first scan within ``threshold`` after its last
    excursion of ``max_excursion_s`` or longer (at its first scan within ``threshold`` when
    there is none).

    ``claimed`` (``(..., T)`` bool, or None: every scan): where the method claims to know the
    pose (a global localizer is confident, see :func:`claimed_from_covariance`).  The scans
    before a run's first claimed scan are *not yet localized*: they count as farther than
    ``threshold`` (no convergence, no first scan within it before the claim), so a filter's
    spread-out mean that passes the truth by chance before it has found the robot neither
    starts the clock of the lost time nor hides behind it; the time to the claim is
    convergence time.  A run that never claims never converges.

    Returns:
        dict of arrays over the leading axes: ``index`` (int, convergence scan, -1 if never),
        ``converged`` (bool), ``convergence_time_s`` (NaN if never), ``failed`` (bool: never
        converged or only after ``horizon`` of the duration, more than ``max_lost_fraction``
        of the scans after ``first_index`` beyond ``threshold``, or the last scan beyond
        it), ``first_index`` (first scan within ``threshold``, -1 if none), ``lost_fraction``
        (share of the scans from ``first_index`` on beyond ``threshold``; 1 if none),
        ``time_lost_s`` (seconds of those scans; the whole duration if none),
        ``ends_lost`` (bool, the last scan is beyond ``threshold``).
    """
    e, t = _check_rule(trans_errors, stamps, threshold, horizon,
                       ("max_excursion_s", max_excursion_s, 0.0, math.inf),
                       ("max_lost_fraction", max_lost_fraction, 0.0, 1.0))
    lead = e.shape[:-1]
    flat = e.reshape(-1, e.shape[-1])
    n, T = flat.shape
    if claimed is not None:
        c = np.asarray(claimed)
        if c.shape != e.shape or c.dtype != bool:
            raise ParameterError(f"claimed must be a bool array shaped like the errors {e.shape}, "
                                 f"got {c.dtype} {c.shape}")
        # Not yet localized before the first claimed scan (from then on every scan counts).
        flat = np.where(np.cumsum(c.reshape(n, T), axis=-1) > 0, flat, np.inf)
    dur = _scan_durations(t)
    index = np.full(n, -1, np.int64)
    first = np.full(n, -1, np.int64)
    lost = np.ones(n)
    lost_s = np.full(n, float(dur.sum()))
    for i in range(n):
        bad = ~(flat[i] <= threshold)          # NaN counts as lost
        good = np.flatnonzero(~bad)
        if good.size == 0:
            continue
        first[i] = good[0]
        after = bad[good[0]:]
        lost[i] = after.mean()
        lost_s[i] = float(dur[good[0]:][after].sum())
        # Excursions: starts where bad begins, ends at the next good scan (or T - 1).
        edges = np.diff(np.r_[0, bad.astype(np.int8), 0])
        starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        end_t = np.where(stops < T, t[np.minimum(stops, T - 1)], t[-1])
        long_ = (end_t - t[starts]) >= max_excursion_s
        if long_.any():
            last_stop = stops[long_][-1]
            later = good[good >= last_stop]
            index[i] = later[0] if later.size else -1
        else:
            index[i] = good[0]
    converged = index >= 0
    time_s = np.where(converged, t[np.maximum(index, 0)] - t[0], np.nan)
    ends_lost = ~(flat[:, -1] <= threshold)
    failed = ~converged | (time_s > horizon * (t[-1] - t[0]) + 1e-9) \
        | (lost > max_lost_fraction + 1e-12) | ends_lost
    out = {"index": index, "converged": converged, "convergence_time_s": time_s,
           "failed": failed, "first_index": first, "lost_fraction": lost,
           "time_lost_s": lost_s, "ends_lost": ends_lost}
    return {k: v.reshape(lead) for k, v in out.items()}


def claimed_from_covariance(covariances: Any, max_variance: float = 0.05) -> np.ndarray:
    """``(..., T)`` bool: from the first scan on whose x, y and yaw variances (``(..., T, 3,
    3)``) are all below ``max_variance`` (m^2, m^2, rad^2) -- a global localizer claims the
    pose once it is that confident (GMCL+GBL hands off to the GBL by the same test,
    :func:`~ogm2pgbm_jax.gbl.run_gmcl_gbl`'s ``handoff_cov``)."""
    c = np.asarray(covariances, np.float64)
    if c.ndim < 3 or c.shape[-2:] != (3, 3):
        raise ParameterError(f"covariances must be (..., T, 3, 3), got {c.shape}")
    if not (isinstance(max_variance, (int, float)) and math.isfinite(max_variance)
            and max_variance > 0):
        raise ParameterError(f"max_variance must be a variance > 0, got {max_variance!r}")
    var = np.diagonal(c, axis1=-2, axis2=-1)
    ok = (var < max_variance).all(-1) & np.isfinite(var).all(-1)
    return np.cumsum(ok, axis=-1) > 0


def summary(values: Any) -> dict[str, float | None]:
    """Mean, median, std (population), min, max over the finite values (None if none)."""
    v = np.asarray(values, np.float64).reshape(-1)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": None, "median": None, "std": None, "min": None, "max": None, "count": 0}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "std": float(v.std()),
            "min": float(v.min()), "max": float(v.max()), "count": int(v.size)}


def _num(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def _median_time_all(time_s: np.ndarray, failed: np.ndarray) -> float | None:
    # Median over all runs with the failed ones counted as never converging: unlike the
    # median over the converged runs, it does not favour a method that converges only on
    # its easy runs.
    if time_s.size == 0:
        return None
    return _num(np.median(np.where(failed, np.inf, time_s)))


def localization_metrics(stamps: Any, estimates: Any, reference: Any, threshold: float = 0.5,
                         horizon: float = 0.95, relocalizations: Any = None,
                         max_excursion_s: float = 2.0, max_lost_fraction: float = 0.05,
                         claimed: Any = None) -> dict[str, Any]:
    """Per-seed and summary metrics of runs ``(S, T, 3)`` against ``reference`` (T, 3).

    Args:
        relocalizations: (S,) counts (or (S, T) flags) of the method's relocalizations, or
            None when it reports none.
        claimed: (S, T) (or (T,)) bool, where the method claims the pose (see
            :func:`convergence`); None: every scan (pose tracking).
        others: the two rules' parameters (:func:`convergence`, :func:`paper_convergence`).

    Returns:
        the ``metrics.json`` layout (NaN becomes None)::

            {"rule": "robust", "threshold_m", "horizon", "max_excursion_s",
             "max_lost_fraction",
             "seeds": [{"seed", "success", "failed", "converged", "convergence_time_s",
                        "trans_rmse_m", "rot_rmse_deg", "max_error_m", "final_error_m",
                        "time_lost_s", "time_lost_fraction", "relocalizations",
                        "paper": {"converged", "convergence_time_s", "failed",
                                  "trans_rmse_m", "rot_rmse_deg"}}, ...],
             "summary": {"success_rate", "num_failed", "failed_fraction",
                         "converged_fraction", "trans_rmse_m" (successful runs),
                         "trans_rmse_m_all", "rot_rmse_deg", "rot_rmse_deg_all",
                         "max_error_m", "time_lost_fraction", "convergence_time_s",
                         "convergence_time_s_median_all", "relocalizations",
                         "paper": {the paper's rule: "trans_rmse_m", "rot_rmse_deg" over
                                   its converged runs, "convergence_time_s",
                                   "convergence_time_s_median_all", "converged_fraction",
                                   "failed_fraction", "num_failed"}}}
    """
    est = np.asarray(estimates, np.float64)
    if est.ndim == 2:
        est = est[None]
    trans, rot = ape_errors(est, reference)
    n, T = trans.shape
    paper = paper_convergence(trans, stamps, threshold, horizon)
    if claimed is not None:
        claimed = np.asarray(claimed)
        claimed = claimed[None] if claimed.ndim == 1 else claimed
    conv = convergence(trans, stamps, threshold, horizon, max_excursion_s, max_lost_fraction,
                       claimed)
    t_idx = np.arange(T)[None, :]
    p_part = (paper["index"][:, None] >= 0) & (t_idx >= paper["index"][:, None])
    # The robust RMSE is over the converged part; a run that never converges is measured
    # from its first scan within the threshold (or over all its scans): never hidden.
    frm = np.where(conv["index"] >= 0, conv["index"], np.maximum(conv["first_index"], 0))
    part = t_idx >= frm[:, None]
    t_rmse, r_rmse = rmse(trans, part), rmse(rot, part)
    max_err = np.where(conv["converged"], np.where(part, trans, -np.inf).max(-1), np.nan)
    pt_rmse, pr_rmse = rmse(trans, p_part), rmse(rot, p_part)
    if relocalizations is None:
        reloc = [None] * n
    else:
        r = np.asarray(relocalizations)
        r = r.reshape(n, -1).sum(-1) if r.ndim == 2 else r.reshape(n)
        reloc = [int(v) for v in r]
    success = ~conv["failed"]
    seeds = [
        {"seed": i, "success": bool(success[i]), "failed": bool(conv["failed"][i]),
         "converged": bool(conv["converged"][i]),
         "convergence_time_s": _num(conv["convergence_time_s"][i]),
         "trans_rmse_m": _num(t_rmse[i]), "rot_rmse_deg": _num(r_rmse[i]),
         "max_error_m": _num(max_err[i]), "final_error_m": _num(trans[i, -1]),
         "time_lost_s": _num(conv["time_lost_s"][i]),
         "time_lost_fraction": _num(conv["lost_fraction"][i]),
         "relocalizations": reloc[i],
         "paper": {"converged": bool(paper["converged"][i]),
                   "convergence_time_s": _num(paper["convergence_time_s"][i]),
                   "failed": bool(paper["failed"][i]),
                   "trans_rmse_m": _num(pt_rmse[i]), "rot_rmse_deg": _num(pr_rmse[i])}}
        for i in range(n)
    ]
    ok = lambda a: np.where(success, a, np.nan)
    frac = lambda m: float(np.mean(m)) if n else None
    return {
        "rule": "robust",
        "threshold_m": threshold,
        "horizon": horizon,
        "max_excursion_s": max_excursion_s,
        "max_lost_fraction": max_lost_fraction,
        "seeds": seeds,
        "summary": {
            "success_rate": frac(success),
            "num_failed": int(conv["failed"].sum()),
            "failed_fraction": frac(conv["failed"]),
            "converged_fraction": frac(conv["converged"]),
            "trans_rmse_m": summary(ok(t_rmse)),
            "trans_rmse_m_all": summary(t_rmse),
            "rot_rmse_deg": summary(ok(r_rmse)),
            "rot_rmse_deg_all": summary(r_rmse),
            "max_error_m": summary(ok(max_err)),
            "time_lost_fraction": summary(conv["lost_fraction"]),
            "convergence_time_s": summary(ok(conv["convergence_time_s"])),
            "convergence_time_s_median_all": _median_time_all(conv["convergence_time_s"],
                                                              conv["failed"]),
            "relocalizations": None if relocalizations is None
            else summary(np.asarray(reloc, np.float64)),
            "paper": {
                "trans_rmse_m": summary(pt_rmse),
                "rot_rmse_deg": summary(pr_rmse),
                "convergence_time_s": summary(paper["convergence_time_s"]),
                "convergence_time_s_median_all": _median_time_all(
                    paper["convergence_time_s"], paper["failed"]),
                "converged_fraction": frac(paper["converged"]),
                "failed_fraction": frac(paper["failed"]),
                "num_failed": int(paper["failed"].sum()),
            },
        },
    }


# --------------------------------------------------------------------------------------
# Timestamp association, alignment, relative pose error (evo's conventions)
# --------------------------------------------------------------------------------------
def associate(stamps_ref: Any, stamps_est: Any, max_diff: float = 0.01,
              offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Pair stamps by nearest neighbour within ``max_diff`` seconds (evo's association).

    As evo (``associate_trajectories``): every stamp of the *shorter* list is matched with
    the nearest stamp of the longer one (``offset`` added to the estimate's stamps) and the
    pair is kept when they are at most ``max_diff`` apart.

    Returns:
        ``(i_ref, i_est)``: index arrays of equal length into the two lists.

    Raises:
        ParameterError: ``max_diff`` < 0, or no pair found.
    """
    a = np.asarray(stamps_ref, np.float64).reshape(-1)
    b = np.asarray(stamps_est, np.float64).reshape(-1) + float(offset)
    if not (max_diff >= 0):
        raise ParameterError(f"max_diff must be >= 0 s, got {max_diff!r}")
    if a.size == 0 or b.size == 0:
        raise ParameterError("cannot associate an empty trajectory")
    est_longer = b.size > a.size
    short, long_ = (a, b) if est_longer else (b, a)
    order = np.argsort(long_, kind="stable")
    ls = long_[order]
    pos = np.clip(np.searchsorted(ls, short), 1, ls.size - 1) if ls.size > 1 \
        else np.zeros(short.size, int)
    if ls.size > 1:
        left, right = pos - 1, pos
        # evo takes argmin of |diff|, i.e. the first index on ties: the smaller original index
        dl, dr = np.abs(ls[left] - short), np.abs(ls[right] - short)
        pick = np.where(dr < dl, right, left)
        tie = dr == dl
        pick = np.where(tie, np.where(order[right] < order[left], right, left), pick)
    else:
        pick = pos
    idx_long = order[pick]
    keep = np.abs(long_[idx_long] - short) <= max_diff
    idx_short = np.nonzero(keep)[0]
    idx_long = idx_long[keep]
    if idx_short.size == 0:
        raise ParameterError(f"no matching stamps within {max_diff:g} s (offset {offset:g} s)")
    return (idx_short, idx_long) if est_longer else (idx_long, idx_short)


def umeyama_se2(source_xy: Any, target_xy: Any, with_scale: bool = False) -> tuple[
        float, float, float, float]:
    """Least-squares similarity ``target ~ s R(yaw) source + t`` (Umeyama 1991) in the plane.

    Returns:
        ``(x, y, yaw, scale)``: the transform that maps the source points onto the target
        (``scale`` 1 unless ``with_scale``).
    """
    p = np.asarray(source_xy, np.float64).reshape(-1, 2)
    q = np.asarray(target_xy, np.float64).reshape(-1, 2)
    if p.shape != q.shape or p.shape[0] < 2:
        raise ParameterError(f"alignment needs two equal sets of >= 2 points, got {p.shape} and "
                             f"{q.shape}")
    mp, mq = p.mean(0), q.mean(0)
    pc, qc = p - mp, q - mq
    cov = qc.T @ pc / p.shape[0]
    u, d, vt = np.linalg.svd(cov)
    s = np.eye(2)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s[1, 1] = -1
    r = u @ s @ vt
    scale = float(np.trace(np.diag(d) @ s) / (pc ** 2).sum(1).mean()) if with_scale else 1.0
    t = mq - scale * r @ mp
    return float(t[0]), float(t[1]), float(np.arctan2(r[1, 0], r[0, 0])), scale


def align_poses(estimate: Any, reference: Any, with_scale: bool = False) -> np.ndarray:
    """The estimate's poses (T, 3) moved by :func:`umeyama_se2` of its positions onto the
    reference's (for odometry-like estimates; localization in a known map uses none)."""
    est = np.asarray(estimate, np.float64)
    x, y, yaw, s = umeyama_se2(est[:, :2], np.asarray(reference, np.float64)[:, :2], with_scale)
    c, si = np.cos(yaw), np.sin(yaw)
    out = np.empty_like(est)
    out[:, 0] = s * (c * est[:, 0] - si * est[:, 1]) + x
    out[:, 1] = s * (si * est[:, 0] + c * est[:, 1]) + y
    out[:, 2] = _wrap(est[:, 2] + yaw)
    return out


def stats(errors: Any) -> dict[str, float]:
    """evo's statistics of an error vector: rmse, mean, median, std, min, max, sse."""
    e = np.asarray(errors, np.float64).reshape(-1)
    if e.size == 0:
        raise ParameterError("no errors to summarize")
    return {"rmse": float(np.sqrt(np.mean(e * e))), "mean": float(e.mean()),
            "median": float(np.median(e)), "std": float(e.std()), "min": float(e.min()),
            "max": float(e.max()), "sse": float((e * e).sum())}


def ape(stamps_ref: Any, reference: Any, stamps_est: Any, estimate: Any, max_diff: float = 0.01,
        align: bool = False, with_scale: bool = False) -> dict[str, Any]:
    """evo_ape on (T, 3) poses with stamps: associate, optionally align, per-pose errors.

    Returns:
        ``{"trans_m": stats, "rot_deg": stats, "pairs": n, "trans_errors": (n,),
        "rot_errors_deg": (n,)}``.
    """
    i_ref, i_est = associate(stamps_ref, stamps_est, max_diff)
    ref = np.asarray(reference, np.float64)[i_ref]
    est = np.asarray(estimate, np.float64)[i_est]
    if align:
        est = align_poses(est, ref, with_scale)
    trans, rot = ape_errors(est, ref)
    return {"trans_m": stats(trans), "rot_deg": stats(rot), "pairs": int(i_ref.size),
            "trans_errors": trans, "rot_errors_deg": rot}


def _between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a^-1 b`` for (N, 3) poses."""
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    return np.stack([c * dx + s * dy, -s * dx + c * dy, _wrap(b[:, 2] - a[:, 2])], -1)


def distance_pairs(poses: Any, delta: float) -> np.ndarray:
    """Consecutive index pairs ``(i, j)`` about ``delta`` metres of path apart (evo's
    ``filter_pairs_by_path`` without ``all_pairs``): the path is cut at its first pose and
    then every time its length since the last cut reaches ``delta``."""
    p = np.asarray(poses, np.float64)
    if not delta > 0:
        raise ParameterError(f"RPE distance delta must be > 0 m, got {delta!r}")
    step = np.r_[0.0, np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1]))]
    ids, acc = [0], 0.0
    for i, d in enumerate(step[1:], start=1):
        acc += float(d)
        if acc >= delta:
            ids.append(i)
            acc = 0.0
    return np.asarray(list(zip(ids, ids[1:])), int).reshape(-1, 2)


def rpe(reference: Any, estimate: Any, delta: float = 1.0,
        pairs_from: str = "estimate") -> dict[str, Any]:
    """Relative pose error per ``delta`` metres travelled (evo_rpe ``--delta D --delta_unit m``).

    For pairs ``(i, j)`` from :func:`distance_pairs` of the estimate (evo's default) or the
    reference: ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``; translation ``|t(E)|`` (m), rotation
    the angle of ``E`` (deg).  Poses must be associated already ((T, 3) each).
    """
    ref = np.asarray(reference, np.float64)
    est = np.asarray(estimate, np.float64)
    if ref.shape != est.shape or ref.ndim != 2 or ref.shape[1] != 3:
        raise ParameterError(f"RPE needs two associated (T, 3) trajectories, got {ref.shape} "
                             f"and {est.shape}")
    if pairs_from not in ("estimate", "reference"):
        raise ParameterError(f"pairs_from must be estimate or reference, got {pairs_from!r}")
    pairs = distance_pairs(est if pairs_from == "estimate" else ref, delta)
    if pairs.shape[0] == 0:
        raise ParameterError(f"the trajectory is shorter than two RPE segments of {delta:g} m")
    i, j = pairs[:, 0], pairs[:, 1]
    e = _between(_between(ref[i], ref[j]), _between(est[i], est[j]))
    trans = np.hypot(e[:, 0], e[:, 1])
    rot = np.degrees(np.abs(e[:, 2]))
    return {"trans_m": stats(trans), "rot_deg": stats(rot), "pairs": int(pairs.shape[0]),
            "delta_m": float(delta)}
