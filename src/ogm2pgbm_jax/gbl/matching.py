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
from ..sensors.raycast import RayCastMap, cast_rays, ray_cast_map
from .config import GBLConfig, GBLKernel, GBLParams
from .residuals import _move


class GBLMaps(NamedTuple):
    """The maps the tracker reads, a pytree argument of the compiled program (a new map of
    the same size runs the same program): the scored ``field``, its max-filtered copies for
    the correlative search (``csm``) and the global search (``coarse``), the global search's
    grid poses over the free space (padded to a multiple of :data:`GLOBAL_BUCKET`, ``global_ok``
    marks the real ones), half the local map's side (m) and the occupancy grid's ray-casting
    map for the free-space check (``GBLConfig.free_space``; None without a grid)."""

    field: Field
    csm: Field
    coarse: Field
    global_poses: Any     # (G, 3)
    global_ok: Any        # (G,) bool
    local_half: Any       # ()
    occupancy: RayCastMap | None = None


#: The global search's grid poses are padded to a multiple of this, so maps of one size
#: whose free space differs share one compiled program.
GLOBAL_BUCKET = 4096


def prepare_maps(field: Field, cfg: GBLConfig, mode: str = "probability",
                 grid: Any = None) -> GBLMaps:
    """The :class:`GBLMaps` of ``field`` for ``cfg`` (numpy, once per map): the correlative
    search scores on a copy max-filtered over one search step (a wider basin), the global
    search on one filtered over its grid step, at poses on a ``reloc_xy`` grid over the free
    space times ``reloc_yaw_deg`` yaws; with an occupancy ``grid`` (the OGM the PGBM was
    built from, in the same frame) and ``free_space`` > 0, its ray-casting map."""
    if mode not in ("probability", "distance"):
        raise ParameterError(f"mode must be 'probability' or 'distance', got {mode!r}")
    vals = np.asarray(field.values)
    res = float(field.resolution)
    filt = cv2.dilate if mode == "probability" else cv2.erode
    k = 2 * int(round(cfg.csm_xy_step / res)) + 1
    csm_field = field._replace(values=jnp.asarray(filt(vals, np.ones((k, k), np.uint8))))
    free = (vals < 0.3) if mode == "probability" else (vals > 0.3)
    step_cells = max(1, int(round(cfg.reloc_xy / res)))
    rr, cc = np.nonzero(free[::step_cells, ::step_cells])
    rr, cc = rr * step_cells, cc * step_cells
    if len(rr) == 0:
        rr, cc = np.nonzero(free)
    ox, oy = float(field.origin[0]), float(field.origin[1])
    cand_xy = np.c_[ox + (cc + 0.5) * res, oy + (rr + 0.5) * res]
    yaws = np.radians(np.arange(-180.0, 180.0, cfg.reloc_yaw_deg))
    gxy = np.repeat(cand_xy, len(yaws), axis=0)
    poses = np.c_[gxy, np.tile(yaws, len(cand_xy))].astype(np.float32)
    n = len(poses)
    if n == 0:
        raise ParameterError("the map has no free cell to search for the robot in")
    m = -(-n // GLOBAL_BUCKET) * GLOBAL_BUCKET
    ok = np.arange(m) < n
    poses = np.concatenate([poses, np.repeat(poses[-1:], m - n, 0)])
    kc = 2 * step_cells + 1
    coarse = field._replace(values=jnp.asarray(filt(vals, np.ones((kc, kc), np.uint8))))
    half = np.float32(0.5 * int(cfg.local_map_cells) * res)
    occupancy = ray_cast_map(grid) if grid is not None and cfg.free_space > 0 else None
    return GBLMaps(field, csm_field, coarse, jnp.asarray(poses), jnp.asarray(ok),
                   jnp.asarray(half), occupancy)


def evenly(b: int, n: int) -> np.ndarray:
    """Indices of ``min(n, b)`` evenly spaced items of ``b`` (the points a search scores)."""
    return np.unique(np.linspace(0, b - 1, min(n, b)).round().astype(int))


class Matching(NamedTuple):
    """Closures over one map: ``score(field, pose, pts, valid)`` (mean probability of the
    points), ``local_score`` (the better of the map and a local map per point),
    ``correlative(pred, pts, valid, local=None)``, ``wide_correlative`` (a start's wider
    search), ``global_candidates`` / ``global_search`` (one scan over the whole map),
    ``window_score`` / ``window_search`` (the same ranked on the window's newest nodes;
    ``window_search_top``: its best separate places),
    ``drift_search`` (the drift check) and ``free_space_factor`` (the free-space check's
    factor on a node's score; None when the check is off)."""

    score: Any
    local_score: Any
    correlative: Any
    wide_correlative: Any
    global_candidates: Any
    global_search: Any
    window_score: Any
    window_search: Any
    drift_search: Any
    free_space_factor: Any = None
    window_search_top: Any = None


def build_matching(maps: GBLMaps, k: GBLKernel, p: GBLParams) -> Matching:
    """The scan matchers on ``maps`` (called while tracing: the maps and the numbers ``p``
    are traced), see :class:`Matching`."""
    mode, field, csm_field = k.mode, maps.field, maps.csm
    candidates, wide = p.csm_offsets, p.wide_offsets
    free = k.free_space and maps.occupancy is not None

    def free_space_factor(poses, pts, valid):
        """The free-space check (``GBLConfig.free_space``): ``1 - free_space x`` the share of
        the valid points ``pts`` (..., P, 2) seen from ``poses`` (..., 3) whose beam crosses
        an obstacle of the occupancy grid more than ``free_space_tol`` before its end (a
        beam cannot pass through a wall: clutter and people only shorten beams), at least
        0; one number over all of them."""
        r = jnp.hypot(pts[..., 0], pts[..., 1])
        ang = poses[..., None, 2] + jnp.arctan2(pts[..., 1], pts[..., 0])
        rays = jnp.concatenate([jnp.broadcast_to(poses[..., None, :2], pts.shape),
                                ang[..., None]], -1).reshape(-1, 3)
        reach = jnp.max(jnp.where(valid, r, 0.0)) + 1e-3
        e = cast_rays(maps.occupancy, rays, jnp.zeros(1, jnp.float32), reach).reshape(r.shape)
        through = valid & (r > e + p.free_space_tol)
        share = jnp.sum(through) / jnp.maximum(jnp.sum(valid), 1)
        return jnp.maximum(1.0 - p.free_space * share, 0.0)

    def score(f, pose, pts, valid):
        v = sample(f, _move(pose, pts))
        s = v if mode == "probability" else jnp.exp(-0.5 * (v / p.sigma_d) ** 2)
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
    half = p.half_offsets

    def _subset(pts, valid, n):
        b = pts.shape[0]
        if n <= 0 or n >= b:
            return pts, valid
        sub = jnp.asarray(evenly(b, n))
        return pts[sub], valid[sub]

    def correlative(pred, pts, valid, local=None):
        ps, vs = _subset(pts, valid, k.csm_points)
        coarse = _search(candidates, pred, ps, vs, local)
        if not k.csm_refine:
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
        ps, vs = _subset(pts, valid, k.reloc_points)
        return _search(wide, pred, ps, vs)

    # Global search: poses on a grid over the free space x yaws (``maps.global_poses``),
    # scored coarsely on a strongly max-filtered field with a subset of the points; the best
    # are refined by the correlative matcher on the usual window.
    global_cands, coarse_field, fine_cands = maps.global_poses, maps.coarse, p.fine_offsets
    top = min(k.reloc_top, global_cands.shape[0])

    def global_candidates(pts, valid):
        """(reloc_top, 3) poses: the best grid poses over the whole map for one scan (coarse,
        a subset of the points), each refined by the correlative matcher."""
        ps, vs = _subset(pts, valid, k.reloc_points)
        coarse = jax.vmap(lambda q: score(coarse_field, q, ps, vs))(global_cands)
        coarse = jnp.where(maps.global_ok, coarse, -jnp.inf)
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

    M = k.reloc_window

    def window_poses(pose, wo):
        # The newest ``reloc_window`` nodes where the odometry puts them, the newest at pose.
        rel = se2.between(wo[-1][None], wo[-M:])                                # (M, 3)
        return se2.compose(jnp.broadcast_to(pose, rel.shape), rel)

    def window_score(pose, wpts, wv, wo, free_space=False):
        """Mean score of the newest ``reloc_window`` node scans of the ring (``wpts`` (K, P,
        2), ``wv`` (K, P), ``wo`` (K, 3) odometry) when the newest node is at ``pose`` and
        the others where the odometry puts them relative to it; with ``free_space`` (and the
        check on) times their free-space factor."""
        poses = window_poses(pose, wo)
        use = wv[-M:]
        mean = score(field, poses, wpts[-M:], use)
        if free and free_space:
            return mean * free_space_factor(poses, wpts[-M:], use)
        return mean

    def ranked(wpts, wv, wo):
        # The global search's refined candidates on the newest scan and their window scores.
        poses = global_candidates(wpts[-1], wv[-1])
        return poses, jax.vmap(lambda q: window_score(q, wpts, wv, wo, True))(poses)

    def window_search_top(wpts, wv, wo, n):
        """The global search on the ring's newest scan, its refined candidates ranked by
        :func:`window_score` with the free-space factor: ``(poses (n, 3), their scores
        (n,))`` of the ``n`` best separate places (each the best pose left once those within
        ``reloc_same_*`` of the ones before are set aside), best first; a score is ``-inf``
        where no place is left."""
        poses, ws = ranked(wpts, wv, wo)

        def place(ws, _):
            i = jnp.argmax(ws)
            d = se2.between(poses[i][None], poses)
            same = (jnp.hypot(d[:, 0], d[:, 1]) <= p.same_xy) & (jnp.abs(d[:, 2]) <= p.same_yaw)
            return jnp.where(same, -jnp.inf, ws), (poses[i], ws[i])

        _, (best, scores) = jax.lax.scan(place, ws, None, length=n)
        return best, scores

    def window_search(wpts, wv, wo):
        """:func:`window_search_top`'s best place: ``(pose, its score)``."""
        poses, ws = ranked(wpts, wv, wo)
        i = jnp.argmax(ws)
        return poses[i], ws[i]

    D = k.drift_points

    def drift_search(pose, wpts, wv, wo):
        """The drift check around the tracked ``pose`` of the newest node: ``(best pose,
        its window score / the tracked pose's)``.  Every pose of the grid
        ``drift_offsets`` is scored on the newest ``reloc_window`` nodes (placed by the
        odometry) with ``drift_points`` points each on the max-filtered map; the best and
        the tracked pose are then compared with every point on the map itself
        (:func:`window_score`)."""
        sub = jnp.asarray(evenly(wpts.shape[1], D))
        ps, vs = wpts[-M:][:, sub], wv[-M:][:, sub]
        cands = se2.compose(pose[None], p.drift_offsets)                       # (C, 3)
        coarse = lambda q: score(csm_field, window_poses(q, wo), ps, vs)
        off = jnp.asarray(p.drift_offsets)
        penalty = 1e-3 * jnp.hypot(off[:, 0], off[:, 1]) + 1e-3 * jnp.abs(off[:, 2])
        coarse_scores = jax.vmap(coarse)(cands) - penalty
        # Both near the tracked pose, seeing much the same missing walls: both with the
        # free-space factor (unless ``free_space_near`` is off).
        near = free and k.free_space_near
        mine = window_score(pose, wpts, wv, wo, near)
        if not near:
            best = cands[jnp.argmax(coarse_scores)]
            return best, window_score(best, wpts, wv, wo) / jnp.maximum(mine, 1e-6)

        # With the free-space check the coarse best may be the slid pose itself (the map
        # alone prefers it): the ``drift_peaks`` best separate peaks of the coarse scores
        # (each taken with its neighbourhood of ``drift_peak_xy`` / ``drift_peak_yaw``) are
        # ranked by the window score with the free-space factor.
        def peak(sc, _):
            i = jnp.argmax(sc)
            d = off - off[i]
            near = (jnp.hypot(d[:, 0], d[:, 1]) < p.drift_peak_xy) & \
                (jnp.abs(d[:, 2]) < p.drift_peak_yaw)
            return jnp.where(near, -jnp.inf, sc), cands[i]

        _, peaks = jax.lax.scan(peak, coarse_scores, None, length=k.drift_peaks)
        ws = jax.vmap(lambda q: window_score(q, wpts, wv, wo, True))(peaks)
        i = jnp.argmax(ws)
        return peaks[i], ws[i] / jnp.maximum(mine, 1e-6)

    return Matching(score, local_score, correlative, wide_correlative, global_candidates,
                    global_search, window_score, window_search, drift_search,
                    free_space_factor if free else None, window_search_top)
