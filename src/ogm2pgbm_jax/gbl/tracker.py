"""Sliding-window graph-based localization on a pose-graph map, as one ``lax.scan``.

Per scan: the pose is predicted from odometry (the last node's estimate composed with the
odometry increment since that node).  When the motion filter fires, the scan becomes a
**node**: the prediction is refined by a correlative scan matcher (an exhaustive batched
search over a small x, y, yaw window on a max-filtered copy of the map, like Cartographer's
real-time matcher), the node enters the window of the last ``window`` nodes, and
Levenberg-Marquardt (:func:`~ogm2pgbm_jax.gbl.lm.levenberg_marquardt`) solves the window:

* **scan factors**: each node's points, moved by its pose, against the prior map; residual
  ``(1 - p) / sigma_p`` with ``p`` the bilinearly interpolated, lightly blurred probability of
  the PGBM's submaps (or ``d / sigma_d`` on the OGM's distance field);
* **odometry factors** between consecutive nodes, whitened by a motion-model standard
  deviation that grows with the distance and the turn;
* a **prior** on the oldest node, carried over from its estimate when the node before it left
  the window.

When the score of ``fail_nodes`` consecutive nodes stays below ``fail_ratio`` times the
typical score (an exponential average over good nodes), the tracker is lost: a **global
search** scores poses on a grid over the whole free space (coarse, on a strongly max-filtered
map), refines the best ones with the correlative matcher, and restarts the window there.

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
from ..align.field import Field, sample
from ..errors import ParameterError
from .lm import levenberg_marquardt


@dataclass(frozen=True)
class GBLConfig:
    """Parameters of the tracker (metres, radians unless named otherwise)."""

    window: int = 10
    points: int = 360                 # scan points per node (evenly subsampled beams)
    node_distance: float = 0.10       # motion filter for new nodes
    node_angle_deg: float = 3.0
    sigma_p: float = 0.2              # scan residual scale on the probability field
    sigma_d: float = 0.05             # ... or on the distance field (m)
    loss: str = "huber"
    loss_scale: float = 1.0           # on whitened residuals
    odom_sigma_xy: tuple[float, float] = (0.02, 0.10)    # a + b * distance
    odom_sigma_yaw: tuple[float, float] = (0.01, 0.10)   # a + b * |turn| (rad)
    prior_sigma: tuple[float, float, float] = (0.05, 0.05, 0.02)
    lm_iterations: int = 8
    csm: bool = True
    csm_xy: float = 0.15              # half-width of the correlative search window
    csm_xy_step: float = 0.05
    csm_yaw_deg: float = 4.0
    csm_yaw_step_deg: float = 1.0
    # failure detection and relocalization
    relocalize: bool = True
    fail_ratio: float = 0.7           # a node fails when its score < fail_ratio * typical score
    fail_nodes: int = 3               # consecutive failed nodes before a global search
    score_memory: float = 0.9         # exponential average of the scores of good nodes
    reloc_xy: float = 0.3             # global search grid over the free space (m)
    reloc_yaw_deg: float = 10.0
    reloc_points: int = 90
    reloc_top: int = 32               # coarse candidates refined by the correlative matcher

    def __post_init__(self) -> None:
        if not isinstance(self.window, int) or self.window < 1:
            raise ParameterError(f"window must be an integer >= 1 node, got {self.window!r}")
        if not isinstance(self.points, int) or self.points < 1:
            raise ParameterError(f"points must be an integer >= 1, got {self.points!r}")
        for name in ("node_distance", "node_angle_deg", "sigma_p", "sigma_d", "loss_scale",
                     "csm_xy_step", "csm_yaw_step_deg"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"{name} must be > 0, got {getattr(self, name)!r}")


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


def _odom_residual(a, b, meas, cfg: GBLConfig):
    ca, sa = jnp.cos(a[:, 2]), jnp.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    rel = jnp.stack([ca * dx + sa * dy, -sa * dx + ca * dy], -1)
    dist = jnp.hypot(meas[:, 0], meas[:, 1])
    s_xy = cfg.odom_sigma_xy[0] + cfg.odom_sigma_xy[1] * dist
    s_yaw = cfg.odom_sigma_yaw[0] + cfg.odom_sigma_yaw[1] * jnp.abs(meas[:, 2])
    r_xy = (rel - meas[:, :2]) / s_xy[:, None]
    r_yaw = jnp.sin(b[:, 2] - a[:, 2] - meas[:, 2]) / s_yaw
    return jnp.concatenate([r_xy, r_yaw[:, None]], -1)


def make_tracker(field: Field, cfg: GBLConfig = GBLConfig(), mode: str = "probability"):
    """A jitted ``track(init_pose (3,), points (T, P, 2), valid (T, P), odom (T, 3)) ->
    (poses (T, 3), TrackInfo)``; vmap it over starts or sequences."""
    if mode not in ("probability", "distance"):
        raise ParameterError(f"mode must be 'probability' or 'distance', got {mode!r}")
    K = cfg.window
    prior_sigma = jnp.asarray(cfg.prior_sigma, jnp.float32)
    # The correlative matcher scores candidates on a max-filtered field (a wider basin).
    k = 2 * int(round(cfg.csm_xy_step / float(field.resolution))) + 1
    vals = np.asarray(field.values)
    maxed = cv2.dilate(vals, np.ones((k, k), np.uint8)) if mode == "probability" else \
        cv2.erode(vals, np.ones((k, k), np.uint8))
    csm_field = field._replace(values=jnp.asarray(maxed))
    n_xy = int(round(cfg.csm_xy / cfg.csm_xy_step))
    xy = np.arange(-n_xy, n_xy + 1) * cfg.csm_xy_step
    n_yaw = int(round(cfg.csm_yaw_deg / cfg.csm_yaw_step_deg))
    yaw = np.radians(np.arange(-n_yaw, n_yaw + 1) * cfg.csm_yaw_step_deg)
    gx, gy, gyaw = np.meshgrid(xy, xy, yaw, indexing="ij")
    candidates = jnp.asarray(np.c_[gx.ravel(), gy.ravel(), gyaw.ravel()], jnp.float32)

    def score(f, pose, pts, valid):
        v = sample(f, _move(pose, pts))
        s = v if mode == "probability" else jnp.exp(-0.5 * (v / cfg.sigma_d) ** 2)
        return jnp.sum(jnp.where(valid, s, 0.0)) / jnp.maximum(jnp.sum(valid), 1)

    def correlative(pred, pts, valid):
        poses = se2.compose(pred[None], candidates)
        scores = jax.vmap(lambda p: score(csm_field, p, pts, valid))(poses)
        # Prefer the prediction among equal scores (the search is only a refinement).
        penalty = 1e-3 * jnp.hypot(candidates[:, 0], candidates[:, 1]) + 1e-3 * jnp.abs(candidates[:, 2])
        return poses[jnp.argmax(scores - penalty)]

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

    def global_search(pts, valid):
        b = pts.shape[0]
        sub = jnp.asarray(np.unique(np.linspace(0, b - 1, min(cfg.reloc_points, b)).round().astype(int)))
        ps, vs = pts[sub], valid[sub]
        coarse = jax.vmap(lambda q: score(coarse_field, q, ps, vs))(global_cands)
        _, best = jax.lax.top_k(coarse, top)

        def refine(q):
            poses = se2.compose(q[None], fine_cands)
            sc = jax.vmap(lambda r: score(csm_field, r, pts, valid))(poses)
            i = jnp.argmax(sc)
            return poses[i], score(field, poses[i], pts, valid)

        poses, scores = jax.vmap(refine)(global_cands[best])
        return poses[jnp.argmax(scores)]

    def solve(win_pose, win_pts, win_valid, win_odom, slot_ok, prior):
        use = win_valid & slot_ok[:, None]
        meas = se2.between(win_odom[:-1], win_odom[1:])
        pair_ok = slot_ok[:-1] & slot_ok[1:]
        first = jnp.argmax(slot_ok)     # the oldest valid slot

        def scan_part(poses):
            return _scan_residual(field, mode, poses, win_pts, use, cfg)      # (K, P)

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

        x, info = levenberg_marquardt(residuals, win_pose.reshape(-1), loss=cfg.loss,
                                      scale=cfg.loss_scale, max_iterations=cfg.lm_iterations,
                                      tol=1e-6, normal_equations=normal_equations)
        return x.reshape(K, 3), info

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
