"""Scan matching for the graph-based localizer: the correlative matcher around a prediction
(an exhaustive batched search over a small x, y, yaw window on a max-filtered copy of the
map, like Cartographer's real-time matcher) and the global search over the whole free space,
whose candidates are ranked on the window's newest scans."""

from __future__ import annotations

from typing import Any, NamedTuple

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from .. import se2
from ..errors import ParameterError
from ..maps.field import Field, sample
from .config import GBLConfig
from .residuals import _move


class Matching(NamedTuple):
    """Closures over one map: ``score(field, pose, pts, valid)`` (mean probability of the
    points), ``local_score`` (the better of the map and a local map per point),
    ``correlative(pred, pts, valid, local=None)``, ``wide_correlative`` (a start's wider
    search), ``global_candidates`` / ``global_search`` (one scan over the whole map),
    ``window_score`` / ``window_search`` (the same ranked on the window's newest nodes)."""

    score: Any
    local_score: Any
    correlative: Any
    wide_correlative: Any
    global_candidates: Any
    global_search: Any
    window_score: Any
    window_search: Any


def _offsets(xy_half, xy_step, yaw_half_deg, yaw_step_deg):
    n_xy = int(round(xy_half / xy_step))
    xy = np.arange(-n_xy, n_xy + 1) * xy_step
    n_yaw = int(round(yaw_half_deg / yaw_step_deg))
    yaw = np.radians(np.arange(-n_yaw, n_yaw + 1) * yaw_step_deg)
    gx, gy, gyaw = np.meshgrid(xy, xy, yaw, indexing="ij")
    return jnp.asarray(np.c_[gx.ravel(), gy.ravel(), gyaw.ravel()], jnp.float32)


def build_matching(field: Field, cfg: GBLConfig, mode: str) -> Matching:
    """The scan matchers on ``field`` (closures over it and ``cfg``), see :class:`Matching`."""
    if mode not in ("probability", "distance"):
        raise ParameterError(f"mode must be 'probability' or 'distance', got {mode!r}")
    K = cfg.window
    # The correlative matcher scores candidates on a max-filtered field (a wider basin).
    k = 2 * int(round(cfg.csm_xy_step / float(field.resolution))) + 1
    vals = np.asarray(field.values)
    maxed = cv2.dilate(vals, np.ones((k, k), np.uint8)) if mode == "probability" else \
        cv2.erode(vals, np.ones((k, k), np.uint8))
    csm_field = field._replace(values=jnp.asarray(maxed))
    candidates = _offsets(cfg.csm_xy, cfg.csm_xy_step, cfg.csm_yaw_deg, cfg.csm_yaw_step_deg)
    if cfg.init_search_xy > 0 and cfg.init_search_yaw_deg > 0:
        wide = _offsets(cfg.init_search_xy, cfg.csm_xy_step, cfg.init_search_yaw_deg,
                        cfg.csm_yaw_step_deg)
    else:
        wide = candidates

    def score(f, pose, pts, valid):
        v = sample(f, _move(pose, pts))
        s = v if mode == "probability" else jnp.exp(-0.5 * (v / cfg.sigma_d) ** 2)
        return jnp.sum(jnp.where(valid, s, 0.0)) / jnp.maximum(jnp.sum(valid), 1)

    def local_score(f, local, pose, pts, valid):
        xy = _move(pose, pts)
        v = jnp.maximum(sample(f, xy), sample(local, xy))
        return jnp.sum(jnp.where(valid, v, 0.0)) / jnp.maximum(jnp.sum(valid), 1)

    def _search(cands, pred, pts, valid, local=None):
        poses = se2.compose(pred[None], cands)
        if local is None:
            scores = jax.vmap(lambda p: score(csm_field, p, pts, valid))(poses)
        else:
            scores = jax.vmap(lambda p: local_score(csm_field, local, p, pts, valid))(poses)
        # Prefer the prediction among equal scores (the search is only a refinement).
        penalty = 1e-3 * jnp.hypot(cands[:, 0], cands[:, 1]) + 1e-3 * jnp.abs(cands[:, 2])
        return poses[jnp.argmax(scores - penalty)]

    # Two levels: every candidate scored with a subset of the points on the max-filtered
    # field, then the half-step neighbourhood of the best with all points on the map itself.
    half = _offsets(cfg.csm_xy_step / 2, cfg.csm_xy_step / 2, cfg.csm_yaw_step_deg / 2,
                    cfg.csm_yaw_step_deg / 2)

    def _subset(pts, valid, n):
        b = pts.shape[0]
        if n <= 0 or n >= b:
            return pts, valid
        sub = jnp.asarray(np.unique(np.linspace(0, b - 1, n).round().astype(int)))
        return pts[sub], valid[sub]

    def correlative(pred, pts, valid, local=None):
        ps, vs = _subset(pts, valid, cfg.csm_points)
        coarse = _search(candidates, pred, ps, vs, local)
        if not cfg.csm_refine:
            return coarse
        poses = se2.compose(coarse[None], half)
        if local is None:
            sc = lambda p: score(field, p, pts, valid)
        else:
            sc = lambda p: local_score(field, local, p, pts, valid)
        scores = jax.vmap(sc)(poses)
        return jnp.where(jnp.max(scores) > sc(coarse), poses[jnp.argmax(scores)], coarse)

    def wide_correlative(pred, pts, valid):
        # A start's uncertainty: many candidates, so a subset of the points.
        b = pts.shape[0]
        sub = jnp.asarray(np.unique(np.linspace(0, b - 1, min(cfg.reloc_points, b)).round().astype(int)))
        return _search(wide, pred, pts[sub], valid[sub])

    # Global search: poses on a grid over the free space x yaws, scored coarsely on a strongly
    # max-filtered field with a subset of the points; the best are refined by the correlative
    # matcher on the usual window.
    free = (vals < 0.3) if mode == "probability" else (vals > 0.3)
    step_cells = max(1, int(round(cfg.reloc_xy / float(field.resolution))))
    rr, cc = np.nonzero(free[::step_cells, ::step_cells])
    rr, cc = rr * step_cells, cc * step_cells
    if len(rr) == 0:
        rr, cc = np.nonzero(free)
    ox, oy = float(field.origin[0]), float(field.origin[1])
    res = float(field.resolution)
    cand_xy = np.c_[ox + (cc + 0.5) * res, oy + (rr + 0.5) * res]
    yaws = np.radians(np.arange(-180.0, 180.0, cfg.reloc_yaw_deg))
    gxy = np.repeat(cand_xy, len(yaws), axis=0)
    global_cands = jnp.asarray(np.c_[gxy, np.tile(yaws, len(cand_xy))], jnp.float32)
    kc = 2 * step_cells + 1
    coarse_vals = cv2.dilate(vals, np.ones((kc, kc), np.uint8)) if mode == "probability" else \
        cv2.erode(vals, np.ones((kc, kc), np.uint8))
    coarse_field = field._replace(values=jnp.asarray(coarse_vals))
    n_ref = int(round(cfg.reloc_xy / cfg.csm_xy_step / 2))
    rxy = np.arange(-n_ref, n_ref + 1) * cfg.csm_xy_step
    n_ryaw = int(round(cfg.reloc_yaw_deg / 2 / cfg.csm_yaw_step_deg))
    ryaw = np.radians(np.arange(-n_ryaw, n_ryaw + 1) * cfg.csm_yaw_step_deg)
    fx, fy, fyaw = np.meshgrid(rxy, rxy, ryaw, indexing="ij")
    fine_cands = jnp.asarray(np.c_[fx.ravel(), fy.ravel(), fyaw.ravel()], jnp.float32)
    top = min(cfg.reloc_top, len(global_cands))

    def global_candidates(pts, valid):
        """(reloc_top, 3) poses: the best grid poses over the whole map for one scan (coarse,
        a subset of the points), each refined by the correlative matcher."""
        b = pts.shape[0]
        sub = jnp.asarray(np.unique(np.linspace(0, b - 1, min(cfg.reloc_points, b)).round().astype(int)))
        ps, vs = pts[sub], valid[sub]
        coarse = jax.vmap(lambda q: score(coarse_field, q, ps, vs))(global_cands)
        _, best = jax.lax.top_k(coarse, top)

        def refine(q):
            poses = se2.compose(q[None], fine_cands)
            sc = jax.vmap(lambda r: score(csm_field, r, pts, valid))(poses)
            return poses[jnp.argmax(sc)]

        return jax.vmap(refine)(global_cands[best])

    def global_search(pts, valid):
        poses = global_candidates(pts, valid)
        scores = jax.vmap(lambda q: score(field, q, pts, valid))(poses)
        return poses[jnp.argmax(scores)]

    M = min(int(cfg.reloc_window), K)

    def window_score(pose, wpts, wv, wo):
        """Mean score of the newest ``reloc_window`` node scans of the ring (``wpts`` (K, P,
        2), ``wv`` (K, P), ``wo`` (K, 3) odometry) when the newest node is at ``pose`` and
        the others where the odometry puts them relative to it."""
        rel = se2.between(wo[-1][None], wo[-M:])                                # (M, 3)
        poses = se2.compose(jnp.broadcast_to(pose, rel.shape), rel)
        v = sample(field, _move(poses, wpts[-M:]))                              # (M, P)
        sv = v if mode == "probability" else jnp.exp(-0.5 * (v / cfg.sigma_d) ** 2)
        use = wv[-M:]
        return jnp.sum(jnp.where(use, sv, 0.0)) / jnp.maximum(jnp.sum(use), 1)

    def window_search(wpts, wv, wo):
        """The global search on the ring's newest scan, its refined candidates ranked by
        :func:`window_score`: ``(pose, window score)`` of the best."""
        poses = global_candidates(wpts[-1], wv[-1])
        ws = jax.vmap(lambda q: window_score(q, wpts, wv, wo))(poses)
        i = jnp.argmax(ws)
        return poses[i], ws[i]

    return Matching(score, local_score, correlative, wide_correlative, global_candidates,
                    global_search, window_score, window_search)
