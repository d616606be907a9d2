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
max-filtered map) and refines the best ones with the correlative matcher.  Debris, clutter
and people lower the score as much as a wrong pose does, so the tracker checks an alarm
before it acts on it:

* the refined candidates are ranked by how well they explain the newest ``reloc_window``
  nodes (their scans placed by the odometry between them), not one scan, and the best
  becomes a *candidate* only when it is another place than the tracked pose and explains
  those nodes ``reloc_check`` times better;
* the candidate is then tracked **side by side** with the tracked pose (its own window over
  the same scans) for ``verify_nodes`` nodes, and replaces it only when its mean score over
  them is ``verify_check`` times higher -- a look-alike place that explains a cluttered
  stretch better loses once the robot has left it, while after a real kidnapping the tracked
  pose keeps failing and the candidate wins.  The output stays the tracked pose meanwhile.
  A tracked pose that failed at every one of those nodes is lost, and the candidate then
  needs only ``verify_lost`` times its score (``verify_early``: after a few nodes already).
  Whatever the rule, the candidate must still explain the newest nodes better when it would
  win (``verify_recent``: an exponential average of the score difference), or it is dropped.

Two more checks run without an alarm: every ``drift_every`` nodes the **drift check** scores
the window at poses around the tracked one (a slow slide in debris never trips the failure
test), and every ``global_every`` nodes the **global check** runs the global search; both
verify their candidates the same way.  The **free-space check** (``free_space``, needs the
occupancy grid) multiplies a competing pose's score by one minus a multiple of the share of
its beams that would cross a wall of the grid: on both poses when they lie near each other
(``free_space_near``), on the far candidate only otherwise, so a look-alike place whose beams
pass through walls loses to the truth.

**Local map** (``local_map``): the window's older scans, at their current
estimates, are rolled along as a small probability grid around the newest node (a Gaussian
bump per cell that at least ``local_map_min_nodes`` nodes hit, so people walking along do not
enter it); the newest node's points (in the correlative search and in LM) score on
whichever of the prior map and the local map explains them better, so furniture and clutter
that the BIM lacks help instead of hurt.

One node step (``_bind``) does all of it for many starts at once, shaped like the filters'
kernels: a static :class:`~.config.GBLKernel` (sizes, which parts run), the maps as a pytree
argument (:class:`~.matching.GBLMaps`) and every number traced (:class:`~.config.GBLParams`),
so a new map of the same size or a tuned number runs the same compiled program.
:func:`track_batch` scans it over the node scans only (the motion filter reads the odometry,
so the schedule is shared; :func:`node_schedule`) and keeps the global search out of ``vmap``
(see there); :func:`ogm2pgbm_jax.gbl.run_gbl` drives it.  :func:`track_online` scans the same
step over every scan of one start, the motion filter deciding online.
:func:`make_batch_tracker` / :func:`make_tracker` bind both to a field and a config.

Everything is fixed-shape (the window is a ring of ``window`` slots with a validity mask), so
one compiled function tracks any sequence of the same shape.
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import se2
from ..maps.field import Field
from .config import GBLConfig, GBLKernel, GBLParams, load_config, split_config
from .matching import GBLMaps, build_matching, prepare_maps
from .residuals import probability_field, scan_points
from .window import build_window


class TrackInfo(NamedTuple):
    """Per scan: node (a node was added), score (mean probability / closeness of the node's
    points after the solve), cost (LM), iterations (LM), relocalized (a global search reset
    the window at this scan)."""

    node: jax.Array
    score: jax.Array
    cost: jax.Array
    iterations: jax.Array
    relocalized: jax.Array


class _Parts(NamedTuple):
    """The tracker's building blocks (closures over the traced maps and numbers)."""

    score: Any
    correlative: Any
    wide_correlative: Any
    global_search: Any
    solve: Any
    local_map: Any
    window_score: Any
    window_search: Any
    window_search_top: Any
    drift_search: Any
    free_space_factor: Any    # None: no free-space check


def _build(maps: GBLMaps, k: GBLKernel, p: GBLParams) -> _Parts:
    m = build_matching(maps, k, p)
    w = build_window(maps, k, p)
    return _Parts(m.score, m.correlative, m.wide_correlative, m.global_search, w.solve,
                  w.local_map, m.window_score, m.window_search, m.window_search_top,
                  m.drift_search, m.free_space_factor)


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


class Ring(NamedTuple):
    """The newest ``window`` node scans, shared by every start (oldest first)."""

    points: Any       # (K, P, 2)
    valid: Any        # (K, P)
    odom: Any         # (K, 3) their odometry poses
    last_odom: Any    # (3,) the newest node's odometry pose
    nodes: Any        # () int, nodes added so far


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
    """Poses tracked beside a start's until one wins (relocalization, start, offer, drift):
    a leading start axis and a slot axis of ``GBLConfig.hypotheses`` when batched; the
    start's, offer's and drift check's candidates take slot 0, a global search's best
    separate places one slot each."""

    track: Track      # the candidate's own window
    on: Any           # () bool, under way
    age: Any          # () int, nodes verified
    score_sum: Any    # () the candidate's scores summed over them
    tracked_sum: Any  # () ... and the tracked pose's
    tracked_fails: Any  # () int, nodes where the tracked pose failed meanwhile
    need: Any         # () ratio of the sums to win
    length: Any       # () int, nodes to verify
    is_reloc: Any     # () bool, a relocalization (needs the tracked pose to fail too)
    is_offer: Any     # () bool, offered from outside (counted as a relocalization)
    is_drift: Any     # () bool, the drift check's (may end early, ``drift_early``)
    recent: Any       # () exponential average of its score minus the tracked pose's


class Carry(NamedTuple):
    """The tracker's state between nodes: every start's :class:`Track` and
    :class:`Candidate` (a leading start axis) and the shared :class:`Ring` of scans."""

    track: Track
    candidate: Candidate
    ring: Ring


def _bind(k: GBLKernel, maps: GBLMaps, p: GBLParams):
    """The node step of kernel ``k`` on ``maps`` with the numbers ``p`` (called while
    tracing): ``(init, step, real_step)``, where ``init(init_poses, points0, valid0,
    odom0)`` gives the :class:`Carry`, ``real_step(carry, (pts, valid, odom, override, hold,
    wide, offer, offered))`` adds one node for every start (the inputs after ``odom`` may be
    None) and ``step`` is ``real_step`` with an ``active`` flag last (padding nodes leave the
    carry alone).  :func:`track_batch` scans it over the node scans, :func:`track_online`
    over every scan of one start."""
    parts = _build(maps, k, p)
    field = maps.field
    K = k.window
    H = k.hypotheses
    slot0 = jnp.arange(H) == 0
    init_sigma = p.init_sigma
    prior_sigma = p.prior_sigma

    def one_start(st, shared, new_shared, inp):
        win_pose, slot_ok, prior, psig, last_pose, typical, bad = st
        last_odom = shared.last_odom
        wpts, wv, wo = new_shared[:3]
        pts, valid, odom = inp
        pred = se2.compose(last_pose, se2.between(last_odom, odom))
        local = None
        if k.local_map:
            # The older nodes: slots 1.. of the old window, slots 0..K-2 of the new one.
            old_ok = jnp.concatenate([slot_ok[1:], jnp.zeros(1, bool)])
            local = parts.local_map(jnp.concatenate([win_pose[1:], pred[None]]), wpts,
                                    wv & old_ok[:, None], pred)
        if k.csm and local is not None:
            guess = parts.correlative(pred, pts, valid, local)
        else:
            guess = parts.correlative(pred, pts, valid) if k.csm else pred
        leaving = slot_ok[0] & slot_ok.all()
        new_prior = jnp.where(leaving, win_pose[1], prior)
        new_psig = jnp.where(leaving, prior_sigma, psig)
        wp = jnp.concatenate([win_pose[1:], guess[None]])
        ok = jnp.concatenate([slot_ok[1:], jnp.ones(1, bool)])
        if k.covariance:
            sol, info, cov = parts.solve(wp, wpts, wv, wo, ok, new_prior, new_psig, True, local)
        else:
            sol, info = parts.solve(wp, wpts, wv, wo, ok, new_prior, new_psig, False, local)
            cov = jnp.zeros((3, 3), jnp.float32)
        est = sol[-1]
        sc = parts.score(field, est, pts, valid)
        failed = sc < p.fail_ratio * typical
        new_bad = jnp.where(failed, bad + 1, 0)
        new_typical = jnp.where(jnp.isnan(typical), sc,
                                jnp.where(failed, typical,
                                          p.score_memory * typical + p.score_keep * sc))
        st2 = Track(sol, ok, new_prior, new_psig, est, new_typical, new_bad)
        return st2, (est, cov.astype(jnp.float32), sc.astype(jnp.float32),
                     info.cost.astype(jnp.float32), info.iterations.astype(jnp.int32))

    def fresh(pose, odom, last_odom):
        # A restarted window whose prediction at this node is ``pose``.
        return Track(jnp.tile(pose, (K, 1)), jnp.zeros(K, bool), pose, init_sigma,
                     se2.compose(pose, se2.between(odom, last_odom)), jnp.float32(jnp.nan),
                     jnp.int32(0))

    def select(mask, new, old):
        # ``new`` where ``mask`` (its leading axes: starts, or starts x slots), else ``old``.
        return jax.tree_util.tree_map(
            lambda a, b: jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - mask.ndim)),
                                   b, a), old, new)

    def spread(tree):
        # (S, ...) -> (S, H, ...): the same for every slot.
        return jax.tree_util.tree_map(
            lambda a: jnp.broadcast_to(a[:, None], (a.shape[0], H) + a.shape[1:]), tree)

    def slots(tree, s):
        # (H, ...) -> (S, H, ...): every start gets the same slots.
        return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (s,) + a.shape), tree)

    def apart(a, b, xy, yaw):
        # Pose(s) ``b`` are another place than ``a``: farther than ``xy`` or turned by more
        # than ``yaw``.
        d = se2.between(a, b)
        return (jnp.hypot(d[..., 0], d[..., 1]) > xy) | (jnp.abs(d[..., 2]) > yaw)

    def begin(hyp, take, track, need, length, is_reloc, is_offer, is_drift=False):
        # ``hyp`` with the candidates ``track`` (S, H, ...) begun in the slots ``take`` (S, H):
        # verified over ``length`` nodes, winning at ``need`` times the tracked pose's mean
        # score.
        z = jnp.zeros_like(hyp.score_sum)
        return Candidate(select(take, track, hyp.track), hyp.on | take,
                         jnp.where(take, 0, hyp.age), jnp.where(take, z, hyp.score_sum),
                         jnp.where(take, z, hyp.tracked_sum), jnp.where(take, 0, hyp.tracked_fails),
                         jnp.where(take, need, hyp.need), jnp.where(take, length, hyp.length),
                         jnp.where(take, is_reloc, hyp.is_reloc),
                         jnp.where(take, is_offer, hyp.is_offer),
                         jnp.where(take, is_drift, hyp.is_drift), jnp.where(take, z, hyp.recent))

    def begin_one(hyp, take, track, *args):
        # One candidate (``take`` (S,), ``track`` (S, ...)) in slot 0.
        return begin(hyp, take[:, None] & slot0, spread(track), *args)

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

    same_xy, same_yaw = p.same_xy, p.same_yaw

    def real_step(carry, inp):
        states, hyp, shared = carry
        pts, valid, odom, over, hold, wide, offer, offered = inp
        inp = (pts, valid, odom)
        wpts, wv, wo, last_odom, nodes = shared
        new_shared = Ring(jnp.concatenate([wpts[1:], pts[None]]),
                          jnp.concatenate([wv[1:], valid[None]]),
                          jnp.concatenate([wo[1:], odom[None]]), odom, nodes + 1)
        ring = new_shared[:3]
        if over is not None:
            def widen(o):
                o = jax.vmap(lambda q: parts.wide_correlative(q, pts, valid))(o)
                if not k.handoff_check:
                    return o
                # A hand-off pose is checked against the global search: a global filter can
                # be confident in a look-alike place; when the best pose over the whole map
                # explains the newest nodes (the scans that led here, placed by the
                # odometry) ``handoff_check`` times better, the start begins there.
                g, sg = parts.window_search(*ring)
                so = jax.vmap(lambda q: parts.window_score(q, *ring))(o)
                return jnp.where((sg > p.handoff_check * so)[:, None], g[None], o)

            o = jax.lax.cond(wide.any(), widen, lambda o: o, over)
            o = jnp.where(wide[:, None], o, over)
            states = select(hold, jax.vmap(lambda q: fresh(q, odom, last_odom))(o), states)
            hyp = hyp._replace(on=hyp.on & ~hold[:, None])
        states, (est, cov, sc, cost, its) = jax.vmap(
            lambda st: one_start(st, shared, new_shared, inp))(states)
        reloc = jnp.zeros(est.shape[0], bool)
        cand, on, age, csum, msum, mfail, need, length, is_reloc, is_offer, is_drift, recent = hyp
        if k.verify:
            # The candidates tracked side by side: the same node, their own windows.
            n = est.shape[0]
            flat = lambda t: jax.tree_util.tree_map(
                lambda a: a.reshape((n * H,) + a.shape[2:]), t)
            unflat = lambda t: jax.tree_util.tree_map(
                lambda a: a.reshape((n, H) + a.shape[1:]), t)

            step_all = jax.vmap(lambda st: one_start(st, shared, new_shared, inp))

            def every_slot(cand):
                cand2, outs = step_all(flat(cand))
                return unflat(cand2), unflat(outs)

            def first_slot(cand):
                # Only slot 0 under way anywhere (the start's, drift and offered candidates):
                # the other slots are left as they are (their outputs are not read).
                cand2, outs = step_all(jax.tree_util.tree_map(lambda a: a[:, 0], cand))
                put = lambda a, b: a.at[:, 0].set(b)
                return (jax.tree_util.tree_map(put, cand, cand2),
                        jax.tree_util.tree_map(lambda b: jnp.repeat(b[:, None], H, 1), outs))

            def verify(args):
                cand, on, age, csum, msum, mfail, recent = args
                if H == 1:
                    cand2, outs = every_slot(cand)
                else:
                    cand2, outs = jax.lax.cond(on[:, 1:].any(), every_slot, first_slot, cand)
                c_est, c_cov, c_sc, c_cost, c_its = outs
                cand = select(on, cand2, cand)
                age = jnp.where(on, age + 1, age)
                c_v, m_v = c_sc, sc[:, None]
                if parts.free_space_factor is not None:
                    # The free-space check's factor of the node's beams: on the candidate,
                    # and on the tracked pose too where the candidate lies near it (the
                    # drift check's and the start's: both see much the same walls).  A
                    # candidate from elsewhere is only held back by it: where walls have
                    # collapsed the truth's beams cross the map's walls as well.
                    fs = jax.vmap(lambda q: parts.free_space_factor(q, pts, valid))
                    c_fs = fs(c_est.reshape(-1, 3)).reshape(c_sc.shape)
                    near = ~(is_reloc | is_offer)
                    if k.free_space_near:
                        c_v, m_v = c_sc * c_fs, sc[:, None] * jnp.where(near, fs(est)[:, None],
                                                                          1.0)
                    else:
                        c_v = c_sc * jnp.where(near, 1.0, c_fs)
                csum = jnp.where(on, csum + c_v, csum)
                msum = jnp.where(on, msum + m_v, msum)
                recent = jnp.where(on, p.recent_memory * recent + (1 - p.recent_memory) *
                                   (c_v - m_v), recent)
                # The tracked pose's own failures meanwhile: after a kidnapping it keeps
                # failing, after a false alarm it recovers once the clutter is behind.
                mfail = jnp.where(on & (states.bad > 0)[:, None], mfail + 1, mfail)
                done = on & (age >= length)
                still = ~is_reloc | (mfail >= p.verify_fail_nodes)
                win = done & (csum > need * msum) & still
                # A tracked pose that failed at every node is lost (``verify_lost``).  A
                # candidate from elsewhere clearly better than a lost tracked pose (or than
                # any, for the global check's) wins early, one no better than that is
                # dropped (``verify_early``).
                lost = is_reloc & (mfail >= age)
                win = win | (done & lost & (csum > p.verify_lost * msum))
                ready = on & (is_reloc | is_offer) & (age >= p.verify_early_nodes)
                fast = ready & (lost | is_offer) & (csum > p.verify_early * msum)
                win = win | fast
                done = done | fast | (ready & (csum <= p.verify_drop * msum))
                # The drift check's candidate, when already clearly better, wins early
                # (``drift_early``): the slide it undoes counts as lost time; one that is no
                # better by then is dropped, so the next drift check can start another.
                soon = on & is_drift & (age >= p.drift_early_nodes)
                early = soon & (csum > p.drift_early * msum)
                win = win | early
                done = done | early | (soon & (csum <= msum))
                # Whatever the rule, only while it still explains the newest nodes better
                # (``verify_recent``); one that would win otherwise is dropped.
                behind = win & (recent <= p.recent_floor)
                win = win & ~behind
                done = done | behind
                # Of a start's slots only the one with the best mean score (relative to the
                # tracked pose's over the same nodes) may win; then all of them end.
                ratio = csum / jnp.maximum(msum, 1e-30)
                lead = ratio >= jnp.max(jnp.where(on, ratio, -jnp.inf), axis=1, keepdims=True)
                win = win & lead
                best = jnp.argmax(jnp.where(win, ratio, -jnp.inf), axis=1)
                won = win.any(axis=1)
                take = lambda a: jnp.take_along_axis(
                    a, best.reshape((-1, 1) + (1,) * (a.ndim - 2)), axis=1)[:, 0]
                kind = take(is_reloc | is_offer)
                return (cand, on & ~done & ~won[:, None], age, csum, msum, mfail, recent), \
                    won, take, kind, (c_est, c_cov, c_sc, c_cost, c_its)

            def idle(args):
                z = jnp.zeros_like(sc)
                won = jnp.zeros_like(on[:, 0])
                outs = spread((est, cov, z, z, its))
                return args, won, lambda a: a[:, 0], won, outs

            def chosen_slot(branch):
                # The branch's state and, per start, the outputs and window of the slot that
                # won (slot 0 where none did).
                def run(args):
                    args, won, take, kind, outs = branch(args)
                    pick = lambda t: jax.tree_util.tree_map(take, t)
                    return args, won, kind, pick(args[0]), pick(outs)
                return run

            verified, unverified = chosen_slot(verify), chosen_slot(idle)
            (cand, on, age, csum, msum, mfail, recent), win, kind, chosen, (
                c_est, c_cov, c_sc, c_cost, c_its) = jax.lax.cond(
                    on.any(), verified, unverified, (cand, on, age, csum, msum, mfail, recent))
            states = select(win, chosen, states)
            est = jnp.where(win[:, None], c_est, est)
            cov = jnp.where(win[:, None, None], c_cov, cov)
            sc = jnp.where(win, c_sc, sc)
            cost = jnp.where(win, c_cost, cost)
            its = jnp.where(win, c_its, its)
            reloc = win & kind
            is_offer = is_offer & on
        if offer is not None and k.offers:
            # A pose offered from outside (GMCL after the hand-off) at another place starts a
            # candidate where none is under way (see ``GBLConfig.offer_check``).
            take = offered & ~on.any(axis=1) & apart(est, offer, same_xy, same_yaw)
            osc = jax.vmap(lambda q: parts.score(field, q, pts, valid))(offer)
            n_off = offer.shape[0]
            new_c = Track(jax.vmap(lambda q: jnp.tile(q, (K, 1)))(offer),
                          jnp.zeros((n_off, K), bool).at[:, -1].set(True), offer,
                          jnp.broadcast_to(prior_sigma, offer.shape), offer, osc,
                          jnp.zeros(n_off, jnp.int32))
        hyp = Candidate(cand, on, age, csum, msum, mfail, need, length, is_reloc, is_offer,
                        is_drift, recent)
        if offer is not None and k.offers:
            hyp = begin_one(hyp, take, new_c, p.offer_check, p.verify_nodes, False, True)
        if k.relocalize:
            # A lost start (with no candidate under way) searches the whole map.
            lost = (states.bad >= p.fail_nodes) & ~hyp.on.any(axis=1)

            def places(check):
                # The global search's best ``H`` separate places as fresh windows (H, ...),
                # and where each is a candidate for a start (S, H): another place than its
                # tracked pose that explains the newest nodes ``check`` times better.
                poses, sg = parts.window_search_top(*ring, H)
                st_ = jax.vmap(lambda q: parts.window_score(q, *ring))(est)
                sc2 = jax.vmap(lambda q: parts.score(field, q, pts, valid))(poses)
                other = apart(est[:, None], poses[None], same_xy, same_yaw)
                ok = other & (sg[None] > check * st_[:, None])
                new = jax.vmap(lambda q, c: Track(
                    jnp.tile(q, (K, 1)), jnp.zeros(K, bool).at[-1].set(True), q, prior_sigma, q,
                    c, jnp.int32(0)))(poses, sc2)
                return new, ok

            def reset(args):
                states, est, sc, hyp, _ = args
                # A global place is a candidate only where it explains the newest nodes
                # clearly better than the tracked pose, and is another place: a drop of the
                # score by people or clutter in view is no reason to look elsewhere (the
                # tracked pose then stays, and the failure count starts over).
                new_st, ok = places(p.reloc_check)
                accept = lost[:, None] & ok
                states = states._replace(bad=jnp.where(lost, 0, states.bad).astype(jnp.int32))
                if k.verify:
                    # ... which are then tracked beside it (see ``verify``).
                    hyp = begin(hyp, accept, slots(new_st, est.shape[0]), p.verify_check,
                                p.verify_nodes, True, False)
                    return states, est, sc, hyp, jnp.zeros_like(lost)
                # Without verification the best place is taken at once.
                jump = accept[:, 0]
                best = jax.tree_util.tree_map(lambda a: a[0], new_st)
                pick = lambda a, b: jnp.where(jump.reshape((-1,) + (1,) * (a.ndim - 1)),
                                              b[None] if b.ndim < a.ndim else b, a)
                states = Track(*(pick(a, b) for a, b in zip(states, best)))
                return states, pick(est, best.last_pose), pick(sc, best.typical), hyp, jump

            states, est, sc, hyp, jumped = jax.lax.cond(
                lost.any(), reset, lambda a: a, (states, est, sc, hyp, jnp.zeros_like(lost)))
            reloc = reloc | jumped
        if k.drift:
            # The drift check (``GBLConfig.drift_check``): every ``drift_every`` nodes, a
            # start with no candidate under way looks around its pose for one that explains
            # the newest nodes clearly better; the tracked window moved onto it is verified
            # beside the tracked one.
            def drift(hyp):
                best, ratio = jax.vmap(lambda q: parts.drift_search(q, *ring))(est)
                other = apart(est, best, p.drift_same_xy, p.drift_same_yaw)
                # Not while the tracked pose fails: that is the global search's case (a
                # kidnapping), and a candidate under way would hold it off.
                take = ~hyp.on.any(axis=1) & (states.bad == 0) & other & (ratio > p.drift_check)
                # The correction carries the whole window (and its prior) along.
                corr = se2.compose(best, se2.inverse(est))                       # (S, 3)
                moved = states._replace(
                    win_pose=se2.compose(corr[:, None], states.win_pose),
                    prior=se2.compose(corr, states.prior), last_pose=best,
                    typical=jax.vmap(lambda q: parts.score(field, q, pts, valid))(best),
                    bad=jnp.zeros_like(states.bad))
                return begin_one(hyp, take, moved, p.drift_verify, p.drift_verify_nodes, False,
                                 False, True)

            due = (nodes % k.drift_every == k.drift_every - 1) & (~hyp.on.any(axis=1)).any()
            hyp = jax.lax.cond(due, drift, lambda h: h, hyp)
        if k.global_check:
            # The global check (``GBLConfig.global_check``): every ``global_every`` nodes the
            # global search's pose competes with every start that has no candidate.
            def global_check(hyp):
                new, ok = places(p.global_check)
                take = ~hyp.on.any(axis=1)[:, None] & ok
                return begin(hyp, take, slots(new, est.shape[0]), p.verify_check,
                             p.verify_nodes, False, True)

            due = (nodes % k.global_every == k.global_every - 1) & (~hyp.on.any(axis=1)).any()
            hyp = jax.lax.cond(due, global_check, lambda h: h, hyp)
        return Carry(states, hyp, new_shared), (est, cov, BatchInfo(sc, cost, its, reloc))

    def init(init_poses, points0, valid0, odom0):
        """The scan carry of ``init_poses`` (S, 3) before the first node (its scan
        ``points0``, ``valid0``, odometry ``odom0``): the starts, their candidates (the
        wide start search's poses, see ``init_check``) and the empty ring of scans."""
        s = init_poses.shape[0]
        n = points0.shape[0]
        init_poses = jnp.asarray(init_poses, jnp.float32)
        start = lambda q: Track(jnp.repeat(q[:, None], K, 1), jnp.zeros((s, K), bool), q,
                                jnp.tile(init_sigma, (s, 1)), q,
                                jnp.full(s, jnp.nan, jnp.float32), jnp.zeros(s, jnp.int32))
        cand, on = start(init_poses), jnp.zeros(s, bool)
        if k.init_search:
            searched = jax.vmap(lambda q: parts.wide_correlative(q, points0, valid0))(
                init_poses)
            if k.verify:
                # The wide search's pose competes with the given start (``init_check``): one
                # scan in clutter can favour a place beside the truth.
                on = apart(init_poses, searched, p.init_same_xy, p.init_same_yaw)
                cand = start(searched)
            else:
                init_poses = searched
        states = start(init_poses)
        shared = Ring(jnp.zeros((K, n, 2), jnp.float32), jnp.zeros((K, n), bool),
                      jnp.tile(odom0, (K, 1)), odom0, jnp.int32(0))
        # The candidates (see ``verify``); at the start, the wide search's pose in slot 0.
        z = jnp.zeros((s, H), jnp.float32)
        no = jnp.zeros((s, H), bool)
        hyp = Candidate(spread(cand), on[:, None] & slot0, jnp.zeros((s, H), jnp.int32), z, z,
                        jnp.zeros((s, H), jnp.int32), jnp.full((s, H), p.init_check, jnp.float32),
                        jnp.full((s, H), p.verify_nodes, jnp.int32), no, no, no, z)
        return Carry(states, hyp, shared)

    return init, step, real_step


@partial(jax.jit, static_argnames=("kernel",))
def track_batch(kernel: GBLKernel, maps: GBLMaps, params: GBLParams, init_poses, points, valid,
                odom, override=None, hold=None, wide=None, active=None, offer=None,
                offered=None):
    """Many starts along one sequence in one compiled call, over the **node scans only**
    (:func:`node_schedule`; the poses in between are the last node's estimate moved by the
    odometry, see :func:`ogm2pgbm_jax.gbl.run.run_gbl`): ``(poses (S, N, 3), covariances
    (S, N, 3, 3), BatchInfo)``.

    ``kernel`` is static (:func:`~.config.split_config`); ``maps`` (:func:`prepare_maps`)
    and ``params`` are traced, so another map of the same size or other numbers run the
    same program.  ``init_poses`` (S, 3); ``points`` (N, P, 2), ``valid`` (N, P), ``odom``
    (N, 3) of the node scans.  The scans' ring is shared by the starts, the first node gets
    the wider correlative search (``init_search_*``) and a prior of ``init_sigma``, and the
    global search runs unbatched behind a ``lax.cond`` on "some start is lost" (its result
    depends on the scans only), so batched tracking keeps relocalization at no cost while
    every start tracks.  Covariances (``covariance``) are the Laplace approximation of the
    newest node's marginal in the window; zeros otherwise.

    ``override`` (S, N, 3), ``hold`` (S, N), ``wide`` (S, N) (all or none): where ``hold``,
    the start restarts at that node from ``override`` (after the wide search where ``wide``,
    checked against the global search, ``handoff_check``), as in the GMCL hand-off.
    ``active`` (N,) bool: False marks padding nodes (at the end), which leave the state
    alone (their outputs are zeros).  ``offer`` (S, N, 3) with ``offered`` (S, N) bool:
    poses offered as candidates at those nodes (``offer_check``).
    """
    init, step, _ = _bind(kernel, maps, params)
    carry = init(init_poses, points[0], valid[0], odom[0])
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
    _, (est, cov, info) = jax.lax.scan(step, carry, xs)
    sw = lambda a: jnp.swapaxes(a, 0, 1)
    return sw(est), sw(cov), jax.tree_util.tree_map(sw, info)


@partial(jax.jit, static_argnames=("kernel",))
def track_online(kernel: GBLKernel, maps: GBLMaps, params: GBLParams, init_pose, points, valid,
                 odom):
    """One start over every scan, as it would run online: ``(poses (T, 3), TrackInfo)``.

    The same node step as :func:`track_batch` (every feature: the wide start search, the
    local map, verified relocalization), with the motion filter of :func:`node_schedule`
    deciding scan by scan (in float32) which scans become nodes; between nodes the pose is
    the last node's estimate moved by the odometry.
    """
    init, _, real_step = _bind(kernel, maps, params)
    nan = jnp.float32(jnp.nan)

    def scan_step(c, inp):
        carry, ref, est, first = c
        pts, valid, odom = inp
        d = se2.between(ref, odom)
        is_node = first | (jnp.hypot(d[0], d[1]) > params.node_distance) | \
            (jnp.abs(d[2]) > params.node_angle)

        def node(_):
            carry2, (e, _, bi) = real_step(carry, (pts, valid, odom, None, None, None, None,
                                                    None))
            return (carry2, odom, e[0]), (e[0], bi.score[0], bi.cost[0], bi.iterations[0],
                                          bi.relocalized[0])

        def between_nodes(_):
            pred = se2.compose(est, se2.between(ref, odom))
            return (carry, ref, est), (pred, nan, jnp.float32(0.0), jnp.int32(0),
                                       jnp.asarray(False))

        (carry, ref, est), (pose, sc, cost, its, rel) = jax.lax.cond(
            is_node, node, between_nodes, None)
        return (carry, ref, est, jnp.asarray(False)), (pose, TrackInfo(is_node, sc, cost, its,
                                                                       rel))

    q = jnp.asarray(init_pose, jnp.float32).reshape(1, 3)
    odom = jnp.asarray(odom, jnp.float32)
    carry = init(q, points[0], valid[0], odom[0])
    c0 = (carry, odom[0], q[0], jnp.asarray(True))
    _, (poses, info) = jax.lax.scan(scan_step, c0, (points, valid, odom))
    return poses, info


def _kernel_and_maps(field: Field, cfg: GBLConfig, mode: str, grid: Any):
    kernel, params = split_config(cfg, mode)
    maps = prepare_maps(field, cfg, mode, grid)
    if maps.occupancy is None and kernel.free_space:
        kernel = dataclasses.replace(kernel, free_space=False)
    return kernel, maps, params


def make_batch_tracker(field: Field, cfg: GBLConfig = GBLConfig(), mode: str = "probability",
                       grid: Any = None):
    """:func:`track_batch` on ``field`` with ``cfg``: ``track(init_poses, points, valid,
    odom, override=None, hold=None, wide=None, active=None, offer=None, offered=None)``.
    ``grid``: the occupancy grid in the field's frame, for the free-space check
    (``GBLConfig.free_space``; without it the check is off).  Every tracker of one kernel
    and map size shares one compiled program."""
    return partial(track_batch, *_kernel_and_maps(field, cfg, mode, grid))


def make_tracker(field: Field, cfg: GBLConfig = GBLConfig(), mode: str = "probability",
                 grid: Any = None):
    """:func:`track_online` on ``field`` with ``cfg`` (``grid`` as in
    :func:`make_batch_tracker`): ``track(init_pose (3,), points (T, P, 2), valid (T, P), odom
    (T, 3)) -> (poses (T, 3), TrackInfo)``."""
    return partial(track_online, *_kernel_and_maps(field, cfg, mode, grid))


__all__ = ["BatchInfo", "Candidate", "Carry", "GBLConfig", "GBLKernel", "GBLMaps", "GBLParams",
           "Ring", "Track", "TrackInfo", "load_config", "make_batch_tracker", "make_tracker",
           "node_schedule", "prepare_maps", "probability_field", "scan_points",
           "split_config", "track_batch", "track_online"]
