"""Sliding-window graph-based localization on a pose-graph map, as one ``lax.scan``.

Per scan: the pose is predicted from odometry (the last node's estimate composed with the
odometry increment since that node).  When the motion filter fires, the scan becomes a
**node**: the prediction is refined by a correlative scan matcher (an exhaustive batched
search over a small x, y, yaw window on a max-filtered copy of the map, like Cartographer's
real-time matcher), the node enters the window of the last ``window`` nodes, and
Levenberg-Marquardt (:func:`~ogm2pgbm_jax.optim.lm.levenberg_marquardt`) solves the window:

* **scan factors**: each node's points, moved by its pose, against the prior map; residual
  ``(1 - p) / sigma_p`` with ``p`` the bilinearly interpolated, lightly blurred probability of
  the PGBM's submaps (or ``d / sigma_d`` on the OGM's distance field);
* **odometry factors** between consecutive nodes, whitened by a motion-model standard
  deviation that grows with the distance and the turn;
* a **prior** on the oldest node, carried over from its estimate when the node before it left
  the window.

The robust loss (``loss``, ``loss_scale``) acts on the scan residuals only: points on clutter
or people the map lacks are down-weighted, while the odometry and prior factors stay
quadratic (``robust_odometry`` puts them under the loss too, as before).

When the score of ``fail_nodes`` consecutive nodes stays below ``fail_ratio`` times the
typical score (an exponential average over good nodes), the tracker raises an alarm: a
**global search** scores poses on a grid over the whole free space (coarse, on a strongly
max-filtered map), refines the best ones with the correlative matcher, and restarts the
window there (:func:`make_tracker`).  Debris, clutter and people lower the score as much
as a wrong pose does, so the batched tracker checks an alarm before it acts on it:

* the refined candidates are ranked by how well they explain the newest ``reloc_window``
  nodes (their scans placed by the odometry between them), not one scan, and the best
  becomes a *candidate* only when it is another place than the tracked pose and explains
  those nodes ``reloc_check`` times better;
* the candidate is then tracked **side by side** with the tracked pose (its own window over
  the same scans) for ``verify_nodes`` nodes, and replaces it only when its mean score over
  them is ``verify_check`` times higher -- a look-alike place that explains a cluttered
  stretch better loses once the robot has left it, while after a real kidnapping the tracked
  pose keeps failing and the candidate wins.  The output stays the tracked pose meanwhile.

**Local map** (``local_map``, batched tracker): the window's older scans, at their current
estimates, are rolled along as a small probability grid around the newest node (a Gaussian
bump per cell that at least ``local_map_min_nodes`` nodes hit, so people walking along do not
enter it); the newest node's points (in the correlative search and in LM) score on
whichever of the prior map and the local map explains them better, so furniture and clutter
that the BIM lacks help instead of hurt.

:func:`make_batch_tracker` runs many starts at once over the node scans only (the motion
filter reads the odometry, so the schedule is shared; :func:`node_schedule`) and keeps the
global search out of ``vmap`` (see there); :func:`ogm2pgbm_jax.gbl.run_gbl` drives it.

Everything is fixed-shape (the window is a ring of ``window`` slots with a validity mask), so
one compiled function tracks any sequence of the same shape, and ``vmap`` runs many starts
or sequences together (under ``vmap`` both sides of every ``lax.cond`` run, so batched
tracking should switch ``relocalize`` off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from .. import se2
from ..maps.field import Field, sample
from ..configfiles import read_config
from ..errors import ParameterError
from ..optim.lm import levenberg_marquardt


@dataclass(frozen=True)
class GBLConfig:
    """Parameters of the tracker (metres, radians unless named otherwise)."""

    window: int = 10
    points: int = 360                 # scan points per node (evenly subsampled beams)
    # Motion filter for new nodes.  0.2 m: the 10-node window spans ~2 m of path, enough
    # context to ride through clutter and people (0.1 m: 1 m, which drifts in disaster), and
    # half the nodes per second.
    node_distance: float = 0.20
    node_angle_deg: float = 6.0
    sigma_p: float = 0.2              # scan residual scale on the probability field
    sigma_d: float = 0.05             # ... or on the distance field (m)
    loss: str = "huber"
    loss_scale: float = 1.0           # on whitened residuals
    robust_odometry: bool = False     # the robust loss also on the odometry / prior factors
    # Odometry factors: a + b * distance (m), a + b * |turn| (rad).  Wheel odometry is good
    # over a window (the simulator's: ~1 % of the distance, ~0.2 deg per metre); a loose model
    # (0.02 + 0.10 d) lets the scans of clutter bend the window and the track drift away.
    odom_sigma_xy: tuple[float, float] = (0.005, 0.03)
    odom_sigma_yaw: tuple[float, float] = (0.002, 0.03)
    # ... plus this many radians per metre driven on the yaw (real odometry's heading drifts
    # with distance; the simulator's hardly does: 0).
    odom_sigma_yaw_per_m: float = 0.0
    prior_sigma: tuple[float, float, float] = (0.05, 0.05, 0.02)
    lm_iterations: int = 8
    lm_tol: float = 1e-6              # LM stops when the relative cost change is below this
    init_sigma: tuple[float, float, float] = (0.3, 0.3, 0.2)   # prior on the first node
    init_search_xy: float = 0.45      # batched tracker: wider correlative search at the start
    init_search_yaw_deg: float = 15.0 # (0 switches it off)
    covariance: bool = True           # batched tracker: Laplace covariance of the newest node
    # Local map (batched tracker, probability mode): the window's older scans, rolled along
    # as a small probability grid around the newest node, also explain its points (and its
    # correlative search), so furniture the BIM lacks helps instead of hurting.  Without it
    # the correlative matcher snaps onto clutter (the cause of the divergences in the
    # disaster worlds); with the tight odometry model above it no longer lets the window slide.
    local_map: bool = True
    local_map_cells: int = 256        # grid side (cells of the PGBM's resolution)
    local_map_blur: float = 1.0       # Gaussian bump per hit (cells)
    local_map_min_nodes: int = 3      # a cell enters when this many window nodes hit it
    local_map_p: float = 0.6          # probability of a hit cell (below the map's walls:
                                      # where the prior map explains a point it wins)
    csm: bool = True
    csm_xy: float = 0.15              # half-width of the correlative search window
    csm_xy_step: float = 0.05
    csm_yaw_deg: float = 4.0
    csm_yaw_step_deg: float = 1.0
    csm_points: int = 120             # points scoring the coarse candidates (0: all)
    csm_refine: bool = True           # then the half-step neighbourhood with all points
    # failure detection and relocalization
    relocalize: bool = True
    fail_ratio: float = 0.7           # a node fails when its score < fail_ratio * typical score
    fail_nodes: int = 3               # consecutive failed nodes before a global search
    score_memory: float = 0.9         # exponential average of the scores of good nodes
    reloc_xy: float = 0.3             # global search grid over the free space (m)
    reloc_yaw_deg: float = 10.0
    reloc_points: int = 90
    reloc_top: int = 32               # coarse candidates refined by the correlative matcher
    # A handed-off start (run_gmcl_gbl) begins at the global search's best pose instead when
    # that scores this many times better than the handed-off pose (0: trust the hand-off).
    handoff_check: float = 1.5
    # A lost start moves to the global search's pose only when that scores this many times
    # better than its tracked pose (1.0: whenever it is better; 0: always, as before).
    reloc_check: float = 1.3
    # Batched tracker: the global search's candidates, the tracked pose and a hand-off pose
    # are compared on the newest ``reloc_window`` nodes of the window (their scans placed by
    # the odometry between them), not on one scan: a look-alike place that explains the
    # newest scan rarely explains the path that led there.  1: the newest scan only (at most
    # ``window`` nodes are used).
    reloc_window: int = 6
    # ... and a candidate closer than this to the tracked pose (m, deg) is the tracked pose:
    # the alarm was false, tracking goes on.
    reloc_same_xy: float = 0.5
    reloc_same_yaw_deg: float = 15.0
    # Batched tracker: a relocalization candidate is tracked side by side with the tracked
    # pose for ``verify_nodes`` nodes and replaces it only when its mean score over them is
    # ``verify_check`` times the tracked pose's (a look-alike place that explains a few scans
    # better loses once the robot has left the cluttered stretch that raised the alarm).
    verify_nodes: int = 15
    verify_check: float = 1.6
    # ... and the start: the wide search's pose (``init_search_*``) is tracked beside the
    # given start and replaces it when its mean score is this many times higher (1.0:
    # whichever explains the first ``verify_nodes`` nodes better).
    init_check: float = 1.0
    # A relocalization candidate also needs the tracked pose to fail (score below
    # ``fail_ratio`` x typical) at this share of the verification nodes.
    verify_fail: float = 0.5
    # gmcl+gbl: after the hand-off, a node where GMCL (still running) is confident at another
    # place (``reloc_same_*``) offers its pose as a candidate, verified like a relocalization
    # but without the failure requirement: it replaces the tracked pose when its mean score
    # over ``verify_nodes`` nodes is this many times the tracked pose's (a look-alike
    # hand-off that the GBL cannot see is wrong is undone once GMCL has found the truth;
    # 0: no offers).
    offer_check: float = 1.3

    def __post_init__(self) -> None:
        if not isinstance(self.window, int) or self.window < 1:
            raise ParameterError(f"window must be an integer >= 1 node, got {self.window!r}")
        if not isinstance(self.verify_nodes, int) or self.verify_nodes < 0:
            raise ParameterError(f"verify_nodes must be an integer >= 0, got "
                                 f"{self.verify_nodes!r}")
        if not isinstance(self.reloc_window, int) or self.reloc_window < 1:
            raise ParameterError(f"reloc_window must be an integer >= 1 node (at most the "
                                 f"window is used), got {self.reloc_window!r}")
        if not isinstance(self.points, int) or self.points < 1:
            raise ParameterError(f"points must be an integer >= 1, got {self.points!r}")
        for name in ("node_distance", "node_angle_deg", "sigma_p", "sigma_d", "loss_scale",
                     "csm_xy_step", "csm_yaw_step_deg"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("verify_check", "init_check", "verify_fail", "offer_check",
                     "handoff_check", "reloc_check"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v < 0:
                raise ParameterError(f"{name} must be a number >= 0, got {v!r}")


def probability_field(pgbm: Any, blur_cells: float = 1.0, unknown: float = 0.1) -> Field:
    """The PGBM's submaps merged into one probability field (mean log-odds where several
    submaps know a cell; ``unknown`` elsewhere), blurred by ``blur_cells`` for smooth
    Gauss-Newton steps.  The submaps must share one lattice (as the builder makes them)."""
    subs = pgbm.submaps
    if not subs:
        raise ParameterError("the pose-graph map has no submaps")
    res = subs[0].resolution
    lo = np.min([s.grid_origin for s in subs], axis=0)
    hi = np.max([s.grid_origin + np.array(s.shape[::-1]) * s.resolution for s in subs], axis=0)
    shape = tuple(np.ceil((hi - lo) / res - 1e-6).astype(int)[::-1])
    total = np.zeros(shape)
    count = np.zeros(shape)
    for s in subs:
        off = (s.grid_origin - lo) / res
        if s.resolution != res or np.abs(off - np.round(off)).max() > 1e-6:
            raise ParameterError("submaps are not on one lattice; render them with "
                                 "pgbm.submaps_to_grid first")
        c0, r0 = np.round(off).astype(int)
        p = s.probability.astype(np.float64)
        known = ~np.isnan(p)
        pk = np.clip(np.where(known, p, 0.5), 1e-6, 1 - 1e-6)
        h, w = s.shape
        total[r0:r0 + h, c0:c0 + w] += np.where(known, np.log(pk / (1 - pk)), 0.0)
        count[r0:r0 + h, c0:c0 + w] += known
    prob = np.full(shape, unknown)
    seen = count > 0
    prob[seen] = 1.0 / (1.0 + np.exp(-total[seen] / count[seen]))
    if blur_cells > 0:
        prob = cv2.GaussianBlur(prob, (0, 0), blur_cells, borderType=cv2.BORDER_REPLICATE)
    return Field(jnp.asarray(prob, jnp.float32), jnp.asarray([lo[0], lo[1], 0.0], jnp.float32),
                 jnp.float32(res), jnp.float32(unknown))


def scan_points(ranges: np.ndarray, angles: np.ndarray, range_min: float, range_max: float,
                num_points: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, B) ranges -> (T, P, 2) sensor-frame points of P evenly chosen beams, and (T, P)
    validity (finite, within the range limits)."""
    b = ranges.shape[1]
    sel = np.unique(np.linspace(0, b - 1, min(num_points, b)).round().astype(int))
    if len(sel) < num_points:   # fewer beams than points: pad with invalid slots
        sel = np.r_[sel, np.full(num_points - len(sel), sel[-1])]
    r = ranges[:, sel].astype(np.float64)
    valid = np.isfinite(r) & (r >= range_min) & (r < range_max)
    valid[:, len(np.unique(sel)):] = False
    r = np.where(valid, r, 0.0)
    pts = np.stack([r * np.cos(angles[sel]), r * np.sin(angles[sel])], -1)
    return pts.astype(np.float32), valid


class TrackInfo(NamedTuple):
    """Per scan: node (a node was added), score (mean probability / closeness of the node's
    points after the solve), cost (LM), iterations (LM), relocalized (a global search reset
    the window at this scan)."""

    node: jax.Array
    score: jax.Array
    cost: jax.Array
    iterations: jax.Array
    relocalized: jax.Array


def _move(pose, pts):
    c, s = jnp.cos(pose[..., 2:3]), jnp.sin(pose[..., 2:3])
    x = pose[..., 0:1] + c * pts[..., 0] - s * pts[..., 1]
    y = pose[..., 1:2] + s * pts[..., 0] + c * pts[..., 1]
    return jnp.stack([x, y], -1)


def _scan_residual(field: Field, mode: str, poses, pts, valid, cfg: GBLConfig):
    v = sample(field, _move(poses, pts))
    r = (1.0 - v) / cfg.sigma_p if mode == "probability" else v / cfg.sigma_d
    return jnp.where(valid, r, 0.0)


def _local_residual(field: Field, local: Field, pose, pts, valid, cfg: GBLConfig):
    """The newest node's scan residual on the prior map *or* the local map of the window's
    older scans, whichever explains a point better."""
    xy = _move(pose[None], pts[None])[0]
    v = jnp.maximum(sample(field, xy), sample(local, xy))
    return jnp.where(valid, (1.0 - v) / cfg.sigma_p, 0.0)


def _odom_residual(a, b, meas, cfg: GBLConfig):
    ca, sa = jnp.cos(a[:, 2]), jnp.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    rel = jnp.stack([ca * dx + sa * dy, -sa * dx + ca * dy], -1)
    dist = jnp.hypot(meas[:, 0], meas[:, 1])
    s_xy = cfg.odom_sigma_xy[0] + cfg.odom_sigma_xy[1] * dist
    s_yaw = cfg.odom_sigma_yaw[0] + cfg.odom_sigma_yaw[1] * jnp.abs(meas[:, 2])
    if cfg.odom_sigma_yaw_per_m:
        s_yaw = s_yaw + cfg.odom_sigma_yaw_per_m * dist
    r_xy = (rel - meas[:, :2]) / s_xy[:, None]
    r_yaw = jnp.sin(b[:, 2] - a[:, 2] - meas[:, 2]) / s_yaw
    return jnp.concatenate([r_xy, r_yaw[:, None]], -1)


class _Parts(NamedTuple):
    """The tracker's building blocks (closures over the map), shared by both trackers."""

    score: Any
    correlative: Any
    wide_correlative: Any
    global_search: Any
    solve: Any
    K: int
    local_map: Any
    window_score: Any
    window_search: Any


def _offsets(xy_half, xy_step, yaw_half_deg, yaw_step_deg):
    n_xy = int(round(xy_half / xy_step))
    xy = np.arange(-n_xy, n_xy + 1) * xy_step
    n_yaw = int(round(yaw_half_deg / yaw_step_deg))
    yaw = np.radians(np.arange(-n_yaw, n_yaw + 1) * yaw_step_deg)
    gx, gy, gyaw = np.meshgrid(xy, xy, yaw, indexing="ij")
    return jnp.asarray(np.c_[gx.ravel(), gy.ravel(), gyaw.ravel()], jnp.float32)


def _build(field: Field, cfg: GBLConfig, mode: str) -> _Parts:
    if mode not in ("probability", "distance"):
        raise ParameterError(f"mode must be 'probability' or 'distance', got {mode!r}")
    K = cfg.window
    prior_sigma_default = jnp.asarray(cfg.prior_sigma, jnp.float32)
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

    def solve(win_pose, win_pts, win_valid, win_odom, slot_ok, prior, prior_sigma=None,
              want_cov=False, local=None):
        prior_sigma = prior_sigma_default if prior_sigma is None else prior_sigma
        use = win_valid & slot_ok[:, None]
        meas = se2.between(win_odom[:-1], win_odom[1:])
        pair_ok = slot_ok[:-1] & slot_ok[1:]
        first = jnp.argmax(slot_ok)     # the oldest valid slot

        def scan_part(poses):
            r = _scan_residual(field, mode, poses, win_pts, use, cfg)         # (K, P)
            if local is None:
                return r
            return r.at[-1].set(_local_residual(field, local, poses[-1], win_pts[-1], use[-1], cfg))

        def other_part(x):
            poses = x.reshape(K, 3)
            r_odo = jnp.where(pair_ok[:, None], _odom_residual(poses[:-1], poses[1:], meas, cfg), 0.0)
            d = poses[first] - prior
            r_prior = jnp.concatenate([d[:2], jnp.sin(d[2:])]) / prior_sigma
            # Empty slots are pinned where they are (keeps the normal equations regular).
            r_pin = jnp.where(slot_ok[:, None], 0.0, (poses - win_pose) * 1e3).reshape(-1)
            return jnp.concatenate([r_odo.reshape(-1), r_prior, r_pin])

        def residuals(x):
            return jnp.concatenate([scan_part(x.reshape(K, 3)).reshape(-1), other_part(x)])

        def normal_equations(x, r, w):
            # A node's scan residuals depend on its own pose only: K blocks of (P, 3) by
            # forward mode on 3 tangents each give a block-diagonal J^T W J; the few
            # odometry / prior rows are dense.
            poses = x.reshape(K, 3)
            p = win_pts.shape[1]
            one = lambda q, pts, v: _scan_residual(field, mode, q[None], pts[None], v[None], cfg)[0]
            blocks = jax.vmap(jax.jacfwd(one))(poses, win_pts, use)             # (K, P, 3)
            if local is not None:
                last = jax.jacfwd(lambda q: _local_residual(field, local, q, win_pts[-1],
                                                            use[-1], cfg))(poses[-1])
                blocks = blocks.at[-1].set(last)
            ws = w[:K * p].reshape(K, p)
            rs = r[:K * p].reshape(K, p)
            hb = jnp.einsum("kpi,kp,kpj->kij", blocks, ws, blocks)              # (K, 3, 3)
            gb = jnp.einsum("kpi,kp,kp->ki", blocks, ws, rs)                    # (K, 3)
            eye = jnp.eye(K, dtype=hb.dtype)
            H = (hb[:, :, None, :] * eye[:, None, :, None]).reshape(3 * K, 3 * K)
            Jo = jax.jacfwd(other_part)(x)
            wo = w[K * p:]
            H = H + (Jo * wo[:, None]).T @ Jo
            g = gb.reshape(-1) + (Jo * wo[:, None]).T @ r[K * p:]
            return H, g

        # The robust loss is for the scan points (clutter, people); the odometry and prior
        # factors stay quadratic unless ``robust_odometry`` (a huge scale keeps r^2 / 2).
        n_scan = K * win_pts.shape[1]
        n_other = other_part(win_pose.reshape(-1)).shape[0]
        if cfg.robust_odometry:
            scale = jnp.float32(cfg.loss_scale)
        else:
            scale = jnp.concatenate([jnp.full(n_scan, cfg.loss_scale, jnp.float32),
                                     jnp.full(n_other, 1e6, jnp.float32)])
        out = levenberg_marquardt(residuals, win_pose.reshape(-1), loss=cfg.loss,
                                  scale=scale, max_iterations=cfg.lm_iterations,
                                  tol=cfg.lm_tol, normal_equations=normal_equations,
                                  return_hessian=want_cov)
        if not want_cov:
            x, info = out
            return x.reshape(K, 3), info
        # Laplace approximation: the newest node's block of (J^T W J)^-1 at the last
        # linearisation (whitened residuals, so this is a covariance in m^2 / rad^2).
        x, info, H = out
        cov = jnp.linalg.inv(H + 1e-6 * jnp.eye(3 * K, dtype=H.dtype))[-3:, -3:]
        return x.reshape(K, 3), info, 0.5 * (cov + cov.T)

    L = int(cfg.local_map_cells)
    lres = float(field.resolution)
    taps = np.exp(-0.5 * (np.arange(-2, 3) / max(cfg.local_map_blur, 1e-3)) ** 2)
    taps = jnp.asarray(taps / taps.max(), jnp.float32)

    def local_map(poses, pts, use, center):
        """A probability grid of ``L x L`` cells around ``center`` from the hits of the
        window's older nodes (``poses`` (K, 3), ``pts`` (K, P, 2), ``use`` (K, P)): each hit
        adds a Gaussian bump of ``local_map_blur`` cells, capped at ``local_map_p``."""
        xy = _move(poses, pts)                                                # (K, P, 2)
        o = jnp.floor((center[:2] - 0.5 * L * lres - field.origin[:2]) / lres) * lres + field.origin[:2]
        ij = jnp.floor((xy - o) / lres).astype(jnp.int32)
        inside = use & (ij >= 0).all(-1) & (ij < L).all(-1)
        flat = jnp.sort(jnp.where(inside, ij[..., 1] * L + ij[..., 0], L * L), axis=-1)
        # Each node counts once per cell (its first point there), so a cell's count is the
        # number of window nodes that saw it: static clutter is seen by many, a person
        # walking along leaves a streak of cells seen by one or two -- kept out, or the
        # window would slide with them.
        first = jnp.concatenate([jnp.ones_like(flat[:, :1], bool), flat[:, 1:] != flat[:, :-1]], 1)
        count = jnp.zeros(L * L + 1, jnp.float32).at[flat.reshape(-1)].add(
            first.reshape(-1).astype(jnp.float32))[:-1].reshape(L, L)
        hits = (count >= cfg.local_map_min_nodes).astype(jnp.float32)
        pad = jnp.pad(hits, 2)
        g = sum(taps[k] * pad[k:k + L, :] for k in range(5))
        g = sum(taps[k] * g[:, k:k + L] for k in range(5))
        vals = cfg.local_map_p * jnp.minimum(g, 1.0)
        return Field(vals, jnp.concatenate([o, jnp.zeros(1, jnp.float32)]), field.resolution,
                     jnp.float32(0.0))

    return _Parts(score, correlative, wide_correlative, global_search, solve, K, local_map,
                  window_score, window_search)


def make_tracker(field: Field, cfg: GBLConfig = GBLConfig(), mode: str = "probability"):
    """A jitted ``track(init_pose (3,), points (T, P, 2), valid (T, P), odom (T, 3)) ->
    (poses (T, 3), TrackInfo)`` for one start (see :func:`make_batch_tracker` for many)."""
    parts = _build(field, cfg, mode)
    score, correlative, global_search, solve, K = (parts.score, parts.correlative,
                                                   parts.global_search, parts.solve, parts.K)

    def step(state, inp):
        (win_pose, win_pts, win_valid, win_odom, slot_ok, prior, last_pose, last_odom,
         typical, bad) = state
        pts, valid, odom = inp
        pred = se2.compose(last_pose, se2.between(last_odom, odom))
        delta = se2.between(last_odom, odom)
        is_node = (jnp.hypot(delta[0], delta[1]) > cfg.node_distance) | \
                  (jnp.abs(delta[2]) > math.radians(cfg.node_angle_deg)) | ~slot_ok.any()

        def add_node(_):
            guess = correlative(pred, pts, valid) if cfg.csm else pred
            # The oldest node leaves: the next one takes its estimate as the new prior.
            leaving = slot_ok[0] & slot_ok.all()
            new_prior = jnp.where(leaving, win_pose[1], jnp.where(slot_ok.any(), prior, guess))
            wp = jnp.concatenate([win_pose[1:], guess[None]])
            wpts = jnp.concatenate([win_pts[1:], pts[None]])
            wv = jnp.concatenate([win_valid[1:], valid[None]])
            wo = jnp.concatenate([win_odom[1:], odom[None]])
            ok = jnp.concatenate([slot_ok[1:], jnp.ones(1, bool)])
            sol, info = solve(wp, wpts, wv, wo, ok, new_prior)
            est = sol[-1]
            sc = score(field, est, pts, valid)
            failed = sc < cfg.fail_ratio * typical
            new_bad = jnp.where(failed, bad + 1, 0)
            new_typical = jnp.where(failed | jnp.isnan(typical), jnp.where(jnp.isnan(typical), sc, typical),
                                    cfg.score_memory * typical + (1 - cfg.score_memory) * sc)
            out = ((sol, wpts, wv, wo, ok, new_prior, est, odom, new_typical, new_bad),
                   (est, sc.astype(jnp.float32), info.cost.astype(jnp.float32),
                    info.iterations.astype(jnp.int32), jnp.asarray(False)))
            if not cfg.relocalize:
                return out

            def reset(_):
                pose = global_search(pts, valid)
                sc2 = score(field, pose, pts, valid)
                st = (jnp.tile(pose, (K, 1)), wpts, wv, jnp.tile(odom, (K, 1)),
                      jnp.zeros(K, bool).at[-1].set(True), pose, pose, odom, sc2, jnp.int32(0))
                return st, (pose, sc2.astype(jnp.float32), jnp.float32(0.0), jnp.int32(0),
                            jnp.asarray(True))

            return jax.lax.cond(new_bad >= cfg.fail_nodes, reset, lambda _: out, None)

        def predict(_):
            # Between nodes: odometry from the last node; the state stays.
            return state, (pred, jnp.float32(jnp.nan), jnp.float32(0.0), jnp.int32(0),
                           jnp.asarray(False))

        new_state, (est, sc, cost, its, reloc) = jax.lax.cond(is_node, add_node, predict, None)
        return new_state, (est, TrackInfo(is_node, sc, cost, its, reloc))

    @jax.jit
    def track(init_pose, points, valid, odom):
        p = points.shape[1]
        init_pose = jnp.asarray(init_pose, jnp.float32)
        state = (jnp.tile(init_pose, (K, 1)), jnp.zeros((K, p, 2), jnp.float32),
                 jnp.zeros((K, p), bool), jnp.tile(odom[0], (K, 1)), jnp.zeros(K, bool),
                 init_pose, init_pose, odom[0], jnp.float32(jnp.nan), jnp.int32(0))
        _, (poses, info) = jax.lax.scan(step, state, (points, valid, odom))
        return poses, info

    return track


class BatchInfo(NamedTuple):
    """Per start and node scan (S, N): score (mean probability / closeness of the node's
    points after the solve), cost and iterations (LM), relocalized (a global search reset
    the start's window at this node)."""

    score: jax.Array
    cost: jax.Array
    iterations: jax.Array
    relocalized: jax.Array


def node_schedule(odom: np.ndarray, cfg: GBLConfig) -> np.ndarray:
    """Indices of the scans that become nodes: the first scan, then every scan whose odometry
    moved more than ``node_distance`` or turned more than ``node_angle_deg`` since the last
    node.  It depends on the odometry only, so it is the same for every start."""
    odom = np.asarray(odom, np.float64)
    out = [0]
    ref = odom[0]
    lim = math.radians(cfg.node_angle_deg)
    for t in range(1, len(odom)):
        d = se2.between(ref, odom[t])
        if math.hypot(d[0], d[1]) > cfg.node_distance or abs(d[2]) > lim:
            out.append(t)
            ref = odom[t]
    return np.asarray(out, np.int64)


class Track(NamedTuple):
    """One start's window in the batched tracker (a leading start axis when batched)."""

    win_pose: Any     # (K, 3) window node poses, oldest first
    slot_ok: Any      # (K,) bool, the slot holds a node
    prior: Any        # (3,) prior on the oldest node
    prior_sigma: Any  # (3,)
    last_pose: Any    # (3,) the newest node's estimate
    typical: Any      # () exponential average of the good nodes' scores (NaN: none yet)
    bad: Any          # () int, consecutive failed nodes


class Candidate(NamedTuple):
    """A pose tracked beside a start's until one wins (relocalization, start, offer)."""

    track: Track      # the candidate's own window
    on: Any           # () bool, under way
    age: Any          # () int, nodes verified
    score_sum: Any    # () the candidate's scores summed over them
    tracked_sum: Any  # () ... and the tracked pose's
    tracked_fails: Any  # () int, nodes where the tracked pose failed meanwhile
    need: Any         # () ratio of the sums to win
    is_reloc: Any     # () bool, a relocalization (needs the tracked pose to fail too)
    is_offer: Any     # () bool, offered from outside (counted as a relocalization)


def make_batch_tracker(field: Field, cfg: GBLConfig = GBLConfig(), mode: str = "probability"):
    """Many starts along one sequence in one jitted call.

    Returns ``track(init_poses (S, 3), points (N, P, 2), valid (N, P), odom (N, 3)) ->
    (poses (S, N, 3), covariances (S, N, 3, 3), BatchInfo)`` over the **node scans only**
    (:func:`node_schedule`; the poses in between are the last node's estimate moved by the
    odometry, see :func:`ogm2pgbm_jax.gbl.run.run_gbl`).

    Unlike ``vmap(make_tracker(...))`` the scans' ring buffer is shared by the starts, the
    first node gets a wider correlative search (``init_search_*``) and a prior of
    ``init_sigma``, and the global search runs unbatched behind a ``lax.cond`` on "some start
    is lost" (its result depends on the scan only), so batched tracking keeps
    relocalization at no cost while every start tracks.  Covariances (with
    ``cfg.covariance``) are the Laplace approximation of the newest node's marginal in the
    window; zeros otherwise.  A restart from ``override`` with ``wide`` (a hand-off) is
    checked against the global search on that scan (``cfg.handoff_check``).
    """
    parts = _build(field, cfg, mode)
    K = parts.K
    init_sigma = jnp.asarray(cfg.init_sigma, jnp.float32)
    prior_sigma = jnp.asarray(cfg.prior_sigma, jnp.float32)

    def one_start(st, shared, new_shared, inp):
        win_pose, slot_ok, prior, psig, last_pose, typical, bad = st
        _, _, _, last_odom = shared
        wpts, wv, wo, _ = new_shared
        pts, valid, odom = inp
        pred = se2.compose(last_pose, se2.between(last_odom, odom))
        local = None
        if cfg.local_map and mode == "probability":
            # The older nodes: slots 1.. of the old window, slots 0..K-2 of the new one.
            old_ok = jnp.concatenate([slot_ok[1:], jnp.zeros(1, bool)])
            local = parts.local_map(jnp.concatenate([win_pose[1:], pred[None]]), wpts,
                                    wv & old_ok[:, None], pred)
        if cfg.csm and local is not None:
            guess = parts.correlative(pred, pts, valid, local)
        else:
            guess = parts.correlative(pred, pts, valid) if cfg.csm else pred
        leaving = slot_ok[0] & slot_ok.all()
        new_prior = jnp.where(leaving, win_pose[1], prior)
        new_psig = jnp.where(leaving, prior_sigma, psig)
        wp = jnp.concatenate([win_pose[1:], guess[None]])
        ok = jnp.concatenate([slot_ok[1:], jnp.ones(1, bool)])
        if cfg.covariance:
            sol, info, cov = parts.solve(wp, wpts, wv, wo, ok, new_prior, new_psig, True, local)
        else:
            sol, info = parts.solve(wp, wpts, wv, wo, ok, new_prior, new_psig, False, local)
            cov = jnp.zeros((3, 3), jnp.float32)
        est = sol[-1]
        sc = parts.score(field, est, pts, valid)
        failed = sc < cfg.fail_ratio * typical
        new_bad = jnp.where(failed, bad + 1, 0)
        new_typical = jnp.where(jnp.isnan(typical), sc,
                                jnp.where(failed, typical,
                                          cfg.score_memory * typical + (1 - cfg.score_memory) * sc))
        st2 = Track(sol, ok, new_prior, new_psig, est, new_typical, new_bad)
        return st2, (est, cov.astype(jnp.float32), sc.astype(jnp.float32),
                     info.cost.astype(jnp.float32), info.iterations.astype(jnp.int32))

    def fresh(pose, odom, last_odom):
        # A restarted window whose prediction at this node is ``pose``.
        return Track(jnp.tile(pose, (K, 1)), jnp.zeros(K, bool), pose, init_sigma,
                     se2.compose(pose, se2.between(odom, last_odom)), jnp.float32(jnp.nan),
                     jnp.int32(0))

    def select(mask, new, old):
        return jax.tree_util.tree_map(
            lambda a, b: jnp.where(mask.reshape((-1,) + (1,) * (a.ndim - 1)), b, a), old, new)

    def step(carry, inp):
        if inp[-1] is None:
            return real_step(carry, inp[:-1])
        # Padding (``active`` False): the state passes through untouched, so sequences whose
        # node counts round up to the same bucket share one compiled program.
        return jax.lax.cond(inp[-1], real_step, skip_step, carry, inp[:-1])

    def skip_step(carry, inp):
        s = carry[0].bad.shape[0]
        z = jnp.zeros(s, jnp.float32)
        return carry, (jnp.zeros((s, 3), jnp.float32), jnp.zeros((s, 3, 3), jnp.float32),
                       BatchInfo(z, z, jnp.zeros(s, jnp.int32), jnp.zeros(s, bool)))

    same_xy, same_yaw = cfg.reloc_same_xy, math.radians(cfg.reloc_same_yaw_deg)

    def real_step(carry, inp):
        states, hyp, shared = carry
        pts, valid, odom, over, hold, wide, offer, offered = inp
        inp = (pts, valid, odom)
        wpts, wv, wo, last_odom = shared
        new_shared = (jnp.concatenate([wpts[1:], pts[None]]),
                      jnp.concatenate([wv[1:], valid[None]]),
                      jnp.concatenate([wo[1:], odom[None]]), odom)
        ring = new_shared[:3]
        if over is not None:
            def widen(o):
                o = jax.vmap(lambda q: parts.wide_correlative(q, pts, valid))(o)
                if cfg.handoff_check <= 0:
                    return o
                # A hand-off pose is checked against the global search: a global filter can
                # be confident in a look-alike place; when the best pose over the whole map
                # explains the newest nodes (the scans that led here, placed by the
                # odometry) ``handoff_check`` times better, the start begins there.
                g, sg = parts.window_search(*ring)
                so = jax.vmap(lambda q: parts.window_score(q, *ring))(o)
                return jnp.where((sg > cfg.handoff_check * so)[:, None], g[None], o)

            o = jax.lax.cond(wide.any(), widen, lambda o: o, over)
            o = jnp.where(wide[:, None], o, over)
            states = select(hold, jax.vmap(lambda q: fresh(q, odom, last_odom))(o), states)
            hyp = hyp._replace(on=hyp.on & ~hold)
        states, (est, cov, sc, cost, its) = jax.vmap(
            lambda st: one_start(st, shared, new_shared, inp))(states)
        reloc = jnp.zeros(est.shape[0], bool)
        cand, on, age, csum, msum, mfail, need, is_reloc, is_offer = hyp
        if cfg.verify_nodes > 0:
            # The candidates tracked side by side: the same node, their own windows.
            def verify(args):
                cand, on, age, csum, msum, mfail = args
                cand2, (c_est, c_cov, c_sc, c_cost, c_its) = jax.vmap(
                    lambda st: one_start(st, shared, new_shared, inp))(cand)
                cand = select(on, cand2, cand)
                age = jnp.where(on, age + 1, age)
                csum = jnp.where(on, csum + c_sc, csum)
                msum = jnp.where(on, msum + sc, msum)
                # The tracked pose's own failures meanwhile: after a kidnapping it keeps
                # failing, after a false alarm it recovers once the clutter is behind.
                mfail = jnp.where(on & (states.bad > 0), mfail + 1, mfail)
                done = on & (age >= cfg.verify_nodes)
                still = ~is_reloc | (mfail >= cfg.verify_fail * cfg.verify_nodes)
                win = done & (csum > need * msum) & still
                return (cand, on & ~done, age, csum, msum, mfail), win, (c_est, c_cov, c_sc,
                                                                         c_cost, c_its)

            def idle(args):
                z = jnp.zeros_like(sc)
                return args, jnp.zeros_like(on), (est, cov, z, z, its)

            (cand, on, age, csum, msum, mfail), win, (c_est, c_cov, c_sc, c_cost, c_its) = \
                jax.lax.cond(on.any(), verify, idle, (cand, on, age, csum, msum, mfail))
            states = select(win, cand, states)
            est = jnp.where(win[:, None], c_est, est)
            cov = jnp.where(win[:, None, None], c_cov, cov)
            sc = jnp.where(win, c_sc, sc)
            cost = jnp.where(win, c_cost, cost)
            its = jnp.where(win, c_its, its)
            reloc = win & (is_reloc | is_offer)
            is_offer = is_offer & on
        if offer is not None and cfg.verify_nodes > 0 and cfg.offer_check > 0:
            # A pose offered from outside (GMCL after the hand-off) at another place starts a
            # candidate where none is under way (see ``GBLConfig.offer_check``).
            d = se2.between(est, offer)
            other = (jnp.hypot(d[:, 0], d[:, 1]) > same_xy) | (jnp.abs(d[:, 2]) > same_yaw)
            take = offered & ~on & other
            osc = jax.vmap(lambda q: parts.score(field, q, pts, valid))(offer)
            new_c = Track(jax.vmap(lambda q: jnp.tile(q, (K, 1)))(offer),
                          jnp.zeros_like(cand.slot_ok).at[:, -1].set(True), offer,
                          jnp.broadcast_to(prior_sigma, offer.shape), offer, osc,
                          jnp.zeros_like(cand.bad))
            cand = select(take, new_c, cand)
            z = jnp.zeros_like(csum)
            on, age, csum, msum, mfail = (on | take, jnp.where(take, 0, age),
                                          jnp.where(take, z, csum), jnp.where(take, z, msum),
                                          jnp.where(take, 0, mfail))
            need = jnp.where(take, jnp.float32(cfg.offer_check), need)
            is_reloc, is_offer = is_reloc & ~take, is_offer | take
        hyp = Candidate(cand, on, age, csum, msum, mfail, need, is_reloc, is_offer)
        if cfg.relocalize:
            # A lost start (with no candidate under way) searches the whole map.
            lost = (states.bad >= cfg.fail_nodes) & ~hyp.on

            def reset(args):
                states, est, sc, hyp, _ = args
                cand, on, age, csum, msum, mfail, need, is_reloc, is_offer = hyp
                pose, sg = parts.window_search(*ring)
                st_ = jax.vmap(lambda q: parts.window_score(q, *ring))(est)
                sc2 = parts.score(field, pose, pts, valid)
                # The global pose is a candidate only where it explains the newest nodes
                # clearly better than the tracked pose, and is another place: a drop of the
                # score by people or clutter in view is no reason to look elsewhere (the
                # tracked pose then stays, and the failure count starts over).
                d = se2.between(est, jnp.broadcast_to(pose, est.shape))
                other = (jnp.hypot(d[:, 0], d[:, 1]) > same_xy) | (jnp.abs(d[:, 2]) > same_yaw)
                accept = lost & other & (sg > cfg.reloc_check * st_)
                new_st = Track(jnp.tile(pose, (K, 1)), jnp.zeros(K, bool).at[-1].set(True), pose,
                               prior_sigma, pose, sc2, jnp.int32(0))
                pick = lambda m, a, b: jnp.where(m.reshape((-1,) + (1,) * (a.ndim - 1)),
                                                 b[None] if b.ndim < a.ndim else b, a)
                states = states._replace(bad=jnp.where(lost, 0, states.bad).astype(jnp.int32))
                if cfg.verify_nodes > 0:
                    # ... which is then tracked beside it (see ``verify``).
                    cand = Track(*(pick(accept, a, b) for a, b in zip(cand, new_st)))
                    z = jnp.zeros_like(csum)
                    hyp = Candidate(cand, on | accept, jnp.where(accept, 0, age), jnp.where(accept, z, csum),
                                    jnp.where(accept, z, msum), jnp.where(accept, 0, mfail),
                                    jnp.where(accept, jnp.float32(cfg.verify_check), need),
                                    is_reloc | accept, is_offer & ~accept)
                    return states, est, sc, hyp, jnp.zeros_like(accept)
                states = Track(*(pick(accept, a, b) for a, b in zip(states, new_st)))
                return states, pick(accept, est, pose), jnp.where(accept, sc2, sc), hyp, accept

            states, est, sc, hyp, jumped = jax.lax.cond(
                lost.any(), reset, lambda a: a, (states, est, sc, hyp, jnp.zeros_like(lost)))
            reloc = reloc | jumped
        return (states, hyp, new_shared), (est, cov, BatchInfo(sc, cost, its, reloc))

    @jax.jit
    def track(init_poses, points, valid, odom, override=None, hold=None, wide=None,
              active=None, offer=None, offered=None):
        """``override`` (S, N, 3), ``hold`` (S, N), ``wide`` (S, N) (all or none): where
        ``hold``, the start restarts at that node from ``override`` (after the wide search
        where ``wide``), as in the GMCL hand-off.  ``active`` (N,) bool: False marks padding
        nodes (at the end), which leave the state alone (their outputs are zeros).
        ``offer`` (S, N, 3) with ``offered`` (S, N) bool: poses offered as candidates at
        those nodes (``GBLConfig.offer_check``)."""
        s = init_poses.shape[0]
        p = points.shape[1]
        init_poses = jnp.asarray(init_poses, jnp.float32)
        start = lambda q: Track(jnp.repeat(q[:, None], K, 1), jnp.zeros((s, K), bool), q,
                                jnp.tile(init_sigma, (s, 1)), q,
                                jnp.full(s, jnp.nan, jnp.float32), jnp.zeros(s, jnp.int32))
        cand, on = start(init_poses), jnp.zeros(s, bool)
        if cfg.init_search_xy > 0 and cfg.init_search_yaw_deg > 0 and cfg.csm:
            searched = jax.vmap(lambda q: parts.wide_correlative(q, points[0], valid[0]))(
                init_poses)
            if cfg.verify_nodes > 0:
                # The wide search's pose competes with the given start (``init_check``): one
                # scan in clutter can favour a place beside the truth.
                d = se2.between(init_poses, searched)
                on = (jnp.hypot(d[:, 0], d[:, 1]) > 0.5 * cfg.csm_xy_step) | \
                    (jnp.abs(d[:, 2]) > 0.5 * math.radians(cfg.csm_yaw_step_deg))
                cand = start(searched)
            else:
                init_poses = searched
        states = start(init_poses)
        shared = (jnp.zeros((K, p, 2), jnp.float32), jnp.zeros((K, p), bool),
                  jnp.tile(odom[0], (K, 1)), odom[0])
        act = None if active is None else jnp.asarray(active, bool)
        sw0 = lambda a: jnp.swapaxes(jnp.asarray(a), 0, 1)
        if override is None:
            xs = (points, valid, odom, None, None, None)
        else:
            xs = (points, valid, odom, sw0(override).astype(jnp.float32), sw0(hold), sw0(wide))
        if offer is None:
            xs = xs + (None, None, act)
        else:
            xs = xs + (sw0(offer).astype(jnp.float32), sw0(offered), act)
        # The candidates (see ``verify``); at the start, the wide search's pose.
        z = jnp.zeros(s, jnp.float32)
        hyp = Candidate(cand, on, jnp.zeros(s, jnp.int32), z, z, jnp.zeros(s, jnp.int32),
                        jnp.full(s, cfg.init_check, jnp.float32), jnp.zeros(s, bool),
                        jnp.zeros(s, bool))
        _, (est, cov, info) = jax.lax.scan(step, (states, hyp, shared), xs)
        sw = lambda a: jnp.swapaxes(a, 0, 1)
        return sw(est), sw(cov), jax.tree_util.tree_map(sw, info)

    return track


def load_config(config: Any, **overrides: Any) -> GBLConfig:
    """A :class:`GBLConfig` from a config, a dict or a YAML file of its field names
    (``configs/gbl.yaml``) or a built-in config's name (``"gbl_clutter"``), then
    ``overrides``.  Unknown names and wrong types are one-line
    :class:`ParameterError`\\ s naming the file and the field."""
    import dataclasses

    where = "config"
    if config is None:
        values: dict[str, Any] = {}
    elif isinstance(config, GBLConfig):
        values = dataclasses.asdict(config)
    elif isinstance(config, dict):
        values = dict(config)
    else:
        path, values = read_config(config, "GBL config")
        where = str(path)
        values = {} if values is None else values
        if not isinstance(values, dict):
            raise ParameterError(f"{path}: expected a mapping of GBLConfig fields")
        values = values.get("gbl", values) if isinstance(values.get("gbl"), dict) else values
    values.update(overrides)
    fields = {f.name: f for f in dataclasses.fields(GBLConfig)}
    out: dict[str, Any] = {}
    for name, value in values.items():
        if name not in fields:
            import difflib

            close = difflib.get_close_matches(str(name), list(fields), 1)
            hint = f"; did you mean {close[0]!r}" if close else ""
            raise ParameterError(f"{where}: unknown GBL parameter {name!r}{hint}")
        default = getattr(GBLConfig(), name)
        try:
            if isinstance(default, bool):
                if not isinstance(value, bool):
                    raise TypeError
                out[name] = value
            elif isinstance(default, int):
                if isinstance(value, bool) or int(value) != value:
                    raise TypeError
                out[name] = int(value)
            elif isinstance(default, float):
                if isinstance(value, bool):
                    raise TypeError
                out[name] = float(value)
            elif isinstance(default, tuple):
                v = tuple(float(x) for x in value)
                if len(v) != len(default):
                    raise TypeError
                out[name] = v
            else:
                out[name] = str(value)
        except (TypeError, ValueError):
            raise ParameterError(f"{where}: GBL parameter {name} must be like {default!r}, got "
                                 f"{value!r}") from None
    try:
        return GBLConfig(**out)
    except ParameterError as e:
        raise ParameterError(f"{where}: {e}") from None
