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
