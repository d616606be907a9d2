"""Run the graph-based localizer over a whole sequence, many starts in one jitted call.

::

    import jax, ogm2pgbm_jax as og
    from ogm2pgbm_jax import gbl, filters

    pgbm = og.ogm_to_pgbm(grid)                       # or og.load_pgbm("map.pgbm")
    res = gbl.run_gbl(jax.random.key(0), pgbm, sequence, num_starts=30)
    res.poses            # (30, T, 3) estimated T_map_base at every scan
    res.metrics()        # the particle filters' metrics.json layout

    res = gbl.run_gmcl_gbl(jax.random.key(0), pgbm, grid, sequence, num_seeds=30)

:func:`run_gbl` is pose tracking from perturbed starts; :func:`run_gmcl_gbl` is the paper's
recipe for an unknown start: GMCL localizes globally, and from the first scan where its x, y
and yaw variances are all below ``handoff_cov`` the GBL tracks from GMCL's pose.

Both return a :class:`~ogm2pgbm_jax.filters.RunResult` (numpy arrays, starts / seeds first),
whose ``info`` is a :class:`GBLRunInfo`.  The tracker only touches the scans that become
nodes (:func:`~.tracker.node_schedule`, the same for every start since it reads the
odometry only); between nodes the pose is the last node's estimate moved by the odometry,
and the covariance is the node's.  The node count is padded up to a multiple of
:data:`NODE_BUCKET` (inactive nodes), so sequences of similar length share one compiled
tracker.
"""

from __future__ import annotations

import math
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import se2
from ..errors import MapError, ParameterError
from ..localize.seeds import seed_indices
from .config import GBLConfig
from .residuals import probability_field, scan_points
from .tracker import make_batch_tracker, node_schedule

#: Map-frame tolerance (metres) when the sequence's map is compared with the PGBM's.
FRAME_TOLERANCE = 1e-6
_LIDAR_FIELDS = ("num_beams", "angle_min", "angle_increment", "range_min", "range_max")


class GBLRunInfo(NamedTuple):
    """What the tracker reports, per scan (numpy).

    Attributes:
        node: (T,) bool, the scan became a window node (same for every start).
        node_index: (T,) int, the node whose estimate the scan's pose comes from.
        score: (S, T) mean map probability at the node's points after the solve (NaN off
            nodes).
        cost: (S, T) final robust LM cost of the window (NaN off nodes).
        iterations: (S, T) LM iterations (0 off nodes).
        relocalized: (S, T) bool, a global search restarted the start at this scan.
        tracking: (S, T) bool, the GBL produced this pose (always True for ``gbl``; for
            ``gmcl+gbl`` False before the hand-off, where the pose is GMCL's).
        handoff_index: (S,) int, first scan tracked by the GBL (-1: never handed off).
    """

    node: np.ndarray
    node_index: np.ndarray
    score: np.ndarray
    cost: np.ndarray
    iterations: np.ndarray
    relocalized: np.ndarray
    tracking: np.ndarray
    handoff_index: np.ndarray


_CACHE: dict[Any, Any] = {}

#: Node counts are padded up to a multiple of this (inactive nodes at the end), so the
#: sequences of a suite share one compiled tracker instead of compiling one per length.
NODE_BUCKET = 256


def _bucket(n: int) -> int:
    return max(NODE_BUCKET, -(-int(n) // NODE_BUCKET) * NODE_BUCKET)


def _node_inputs(pts, valid, odom, sched):
    """The tracker's inputs at the node scans, padded to :func:`_bucket` nodes by repeating
    the last node, and the (M,) mask of the real ones."""
    n = len(sched)
    m = _bucket(n)
    idx = np.r_[sched, np.full(m - n, sched[-1], sched.dtype)]
    active = np.arange(m) < n
    return (jnp.asarray(pts[idx]), jnp.asarray(valid[idx]),
            jnp.asarray(np.asarray(odom)[idx], jnp.float32), jnp.asarray(active))


def _pad_nodes(a, m: int, fill=None):
    """(S, N, ...) -> (S, M, ...): repeat the last node (or ``fill``)."""
    a = np.asarray(a)
    n = a.shape[1]
    if m == n:
        return a
    tail = np.repeat(a[:, -1:], m - n, axis=1) if fill is None else \
        np.full((a.shape[0], m - n) + a.shape[2:], fill, a.dtype)
    return np.concatenate([a, tail], axis=1)


def _trim(out, n: int):
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[:, :n], out)


def _tracker(pgbm: Any, cfg: GBLConfig, mode: str, grid: Any):
    """:func:`~.tracker.track_batch` bound to ``pgbm``'s prepared maps and ``cfg``.  The
    prepared maps (numpy work) are kept for the last few maps; the compiled program is
    shared by every map of the same size and every config of the same kernel."""
    key = (id(pgbm), id(grid) if mode == "distance" or cfg.free_space > 0 else None, cfg, mode)
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is pgbm and (key[1] is None or hit[1] is grid):
        return hit[2]
    if mode == "distance":
        from ..maps.field import distance_target

        if grid is None:
            raise ParameterError("config mode 'distance' needs the occupancy grid (grid=...)")
        field = distance_target(grid, 1.0)
    else:
        field = probability_field(pgbm)
    track = make_batch_tracker(field, cfg, mode, grid)
    if len(_CACHE) >= 4:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = (pgbm, grid, track)
    return track


def check_lidar(pgbm: Any, lidar: Any, where: str = "sequence", *,
                convert: bool = False) -> float | None:
    """Compare the PGBM's LiDAR spec with the sequence's.

    The tracker scores scan *points* on the map, so a different beam layout is harmless,
    but a map built for a shorter range does not know what lies beyond it.  Raises
    :class:`ParameterError` on any difference unless ``convert``; with ``convert`` returns
    the range (metres) beyond which the sequence's returns are dropped (the PGBM's
    ``range_max`` when it is shorter), else None.
    """
    a, b = pgbm.lidar, lidar
    diff = [f for f in _LIDAR_FIELDS
            if not math.isclose(float(getattr(a, f)), float(getattr(b, f)), rel_tol=1e-9,
                                abs_tol=1e-12)]
    if not diff:
        return None
    if not convert:
        f = diff[0]
        raise ParameterError(
            f"{where}: lidar {f} is {getattr(b, f)!r} but the PGBM was built with "
            f"{getattr(a, f)!r} ({a.name}); rebuild the PGBM with the sequence's lidar spec or "
            "pass convert_lidar=True (--convert-lidar) to drop returns beyond the map's range")
    return float(a.range_max) if float(b.range_max) > float(a.range_max) else None


def check_map_frame(pgbm: Any, grid: Any, where: str = "map") -> None:
    """The occupancy grid the sequence's poses are expressed in (``map`` frame) must be the
    one the PGBM was built from: same resolution, origin and size (``pgbm.source['map']``).
    Raises :class:`MapError` naming the first difference."""
    meta = (getattr(pgbm, "source", None) or {}).get("map")
    if not meta or grid is None:
        return
    res = float(meta.get("resolution", grid.resolution))
    origin = np.asarray(meta.get("origin", grid.origin), np.float64).reshape(-1)
    shape = tuple(int(v) for v in meta.get("shape", grid.shape))
    g_origin = np.asarray(grid.origin, np.float64).reshape(-1)
    if not math.isclose(res, float(grid.resolution), rel_tol=1e-9):
        raise MapError(f"{where}: resolution {grid.resolution:g} m differs from the PGBM's map "
                       f"frame ({res:g} m); the sequence was recorded in another map")
    n = min(len(origin), len(g_origin))
    if np.abs(origin[:n] - g_origin[:n]).max(initial=0.0) > FRAME_TOLERANCE:
        raise MapError(f"{where}: origin {g_origin[:n].tolist()} differs from the PGBM's map "
                       f"frame {origin[:n].tolist()}; the sequence was recorded in another map")
    if shape != tuple(grid.shape):
        raise MapError(f"{where}: size {tuple(grid.shape)} cells differs from the PGBM's map "
                       f"{shape}; the sequence was recorded in another map")


def _config(config: Any) -> GBLConfig:
    if config is None:
        return GBLConfig()
    if isinstance(config, GBLConfig):
        return config
    from .config import load_config

    return load_config(config)


def _prepare(pgbm: Any, sequence: Any, cfg: GBLConfig, grid: Any, convert_lidar: bool):
    from ..localize.sequence import sequence_arrays

    if not hasattr(pgbm, "submaps") or not hasattr(pgbm, "lidar"):
        raise ParameterError(f"expected a PoseGraphMap (og.ogm_to_pgbm / og.load_pgbm), got "
                             f"{type(pgbm).__name__}")
    seq = sequence_arrays(sequence)
    cut = check_lidar(pgbm, seq.lidar, f"sequence {seq.name!r}", convert=convert_lidar)
    if grid is not None:
        check_map_frame(pgbm, grid, f"sequence {seq.name!r} map")
    ranges = seq.ranges
    rmax = seq.lidar.range_max if cut is None else min(cut, seq.lidar.range_max)
    sched = node_schedule(seq.odom, cfg)
    # The points of the node scans only (the tracker reads no other; the rest stay invalid).
    node_pts, node_valid = scan_points(ranges[sched], seq.lidar.angles, seq.lidar.range_min,
                                       rmax, cfg.points, cfg.surface_sampling)
    # Sensor frame -> base frame: the tracker estimates T_map_base.
    tbl = np.asarray(seq.T_base_laser, np.float64)
    if np.any(tbl != 0):
        node_pts = np.asarray(se2.transform_points(tbl, node_pts.astype(np.float64)),
                              np.float32)
    pts = np.zeros((len(ranges),) + node_pts.shape[1:], np.float32)
    valid = np.zeros((len(ranges), node_pts.shape[1]), bool)
    pts[sched], valid[sched] = node_pts, node_valid
    return seq, pts, valid, sched


def _expand(seq, sched, node_poses, node_cov):
    """Node estimates (S, N, ...) -> every scan (S, T, ...)."""
    t = len(seq.stamps)
    idx = np.searchsorted(sched, np.arange(t), side="right") - 1
    rel = se2.between(seq.odom[sched[idx]], seq.odom)                    # (T, 3)
    base = np.asarray(node_poses, np.float64)[:, idx]                     # (S, T, 3)
    poses = se2.compose(base, np.broadcast_to(rel, base.shape))
    cov = np.asarray(node_cov, np.float64)[:, idx]
    return idx, poses, cov


def _on_nodes(values, idx, sched, fill):
    v = np.asarray(values)[:, idx]
    on = np.zeros(len(idx), bool)
    on[sched] = True
    return np.where(on[None], v, np.asarray(fill, v.dtype)), on


def perturbed_starts(key: jax.Array, pose: Any, num_starts: Any,
                     perturbation: tuple[float, float]) -> np.ndarray:
    """(S, 3) starts around ``pose``, one per start index of ``num_starts`` (a count ``n``:
    starts ``0 .. n-1``, or the indices themselves, as seeds are): start 0 is ``pose``;
    start ``i > 0`` is moved exactly ``perturbation[0]`` metres in a uniformly random
    direction of the map frame and turned by exactly ``perturbation[1]`` radians to a random
    side (yaw wrapped).  Start ``i`` depends on ``key`` and ``i`` only (element ``i`` of
    JAX's partitionable threefry draws), so any subset of the starts is those rows of the
    whole set."""
    truth0 = np.asarray(pose, np.float64).reshape(3)
    idx = seed_indices(num_starts, "num_starts")
    try:
        dxy, dyaw = (float(v) for v in perturbation)
    except (TypeError, ValueError):
        raise ParameterError(f"perturbation must be (metres, radians), got {perturbation!r}") \
            from None
    if not (math.isfinite(dxy) and math.isfinite(dyaw)) or dxy < 0 or dyaw < 0:
        raise ParameterError(f"perturbation must be two finite numbers >= 0, got {perturbation!r}")
    n = int(idx.max()) + 1
    k1, k2 = jax.random.split(key)
    theta = np.asarray(jax.random.uniform(k1, (n,), minval=-np.pi, maxval=np.pi), np.float64)
    sign = np.asarray(jax.random.rademacher(k2, (n,)), np.float64)
    off = np.c_[dxy * np.cos(theta), dxy * np.sin(theta), dyaw * sign]
    off[0] = 0.0
    out = truth0[None] + off
    yaw = out[:, 2]
    out[:, 2] = np.where((yaw >= -np.pi) & (yaw < np.pi), yaw, se2.wrap_angle(yaw))
    out[0] = truth0
    return out[idx]


def run_gbl(key: jax.Array, pgbm: Any, sequence: Any, *, num_starts: Any = 30,
            perturbation: tuple[float, float] = (0.3, np.deg2rad(10.0)),
            config: Any = None, grid: Any = None, initial_pose: Any = None,
            mode: str = "probability", convert_lidar: bool = False, starts: Any = None):
    """Pose tracking with the sliding-window graph-based localizer, all starts in one call.

    Args:
        key: PRNG key of the start perturbations.
        pgbm: the :class:`~ogm2pgbm_jax.pgbm.model.PoseGraphMap` to localize on.
        sequence: a sim :class:`~ogm2pgbm_jax.sim.sequence.Sequence` (or anything
            :func:`~ogm2pgbm_jax.filters.sequence_arrays` reads).
        num_starts: S runs: a count (starts ``0 .. S-1``) or a list of start indices, like
            seeds (:func:`perturbed_starts`: start ``i`` is the same in any subset).  Start 0
            is ``initial_pose`` itself (unperturbed); start ``i > 0`` is moved by exactly
            ``perturbation[0]`` metres in a uniformly random direction and turned by
            ``+-perturbation[1]`` radians (random sign), drawn from ``key``.
        perturbation: (metres, radians).
        config: :class:`~.tracker.GBLConfig`, a dict, a YAML file or a built-in name (``"gbl"``).
        grid: the occupancy grid the sequence's map frame is: checked against the PGBM's map
            frame (:func:`check_map_frame`), and the target of ``mode="distance"``.
        initial_pose: (3,) the unperturbed start (default: the ground truth at the first scan).
        mode: ``probability`` (the PGBM's submaps) or ``distance`` (the grid's distance field).
        convert_lidar: accept a PGBM built with another lidar spec (:func:`check_lidar`).
        starts: (S, 3) explicit start poses instead of ``initial_pose`` and its perturbations
            (``num_starts``, ``perturbation`` and ``key`` are then not used).

    Returns:
        :class:`~ogm2pgbm_jax.filters.RunResult` with ``method="gbl"``, poses (S, T, 3),
        covariances (S, T, 3, 3) (the newest window node's Laplace covariance, held between
        nodes; zeros with ``config.covariance=False``), ``info`` a :class:`GBLRunInfo`,
        ``global_localization=False``.
    """
    from ..localize.result import RunResult

    t0 = time.perf_counter()
    cfg = _config(config)
    seq, pts, valid, sched = _prepare(pgbm, sequence, cfg, grid, convert_lidar)
    if starts is not None:
        starts = np.asarray(starts, np.float64)
        if starts.ndim != 2 or starts.shape[1] != 3 or len(starts) == 0 \
                or not np.isfinite(starts).all():
            raise ParameterError(f"starts must be a finite (S, 3) array of poses, got shape "
                                 f"{starts.shape}")
    else:
        if initial_pose is None:
            if seq.ground_truth is None:
                raise ParameterError(f"sequence {seq.name!r} has no ground truth: give "
                                     "initial_pose or starts")
            initial_pose = seq.ground_truth[0]
        p0 = np.asarray(initial_pose, np.float64).reshape(-1)
        if p0.shape != (3,) or not np.isfinite(p0).all():
            raise ParameterError(f"initial_pose must be three finite numbers, got "
                                 f"{initial_pose!r}")
        starts = perturbed_starts(key, p0, num_starts, perturbation)
    track = _tracker(pgbm, cfg, mode, grid)
    npts, nvalid, nodom, active = _node_inputs(pts, valid, seq.odom, sched)
    out = track(jnp.asarray(starts, jnp.float32), npts, nvalid, nodom, active=active)
    est, cov, binfo = _trim(jax.block_until_ready(out), len(sched))
    idx, poses, covs = _expand(seq, sched, est, cov)
    score, on = _on_nodes(binfo.score, idx, sched, np.nan)
    cost, _ = _on_nodes(binfo.cost, idx, sched, np.nan)
    its, _ = _on_nodes(binfo.iterations, idx, sched, 0)
    rel, _ = _on_nodes(binfo.relocalized, idx, sched, False)
    s = starts.shape[0]
    info = GBLRunInfo(on, idx, score, cost, its, rel, np.ones((s, len(idx)), bool),
                      np.zeros(s, np.int64))
    return RunResult(method="gbl", sequence=seq.name, stamps=seq.stamps, poses=poses,
                     covariances=covs, info=info, ground_truth=seq.ground_truth,
                     global_localization=False, wall_s=time.perf_counter() - t0)


def default_gmcl():
    """GMCL for the hand-off: the built-in ``gmcl_recovery`` config (the paper's GMCL plus
    recovery, the best-converging GMCL settings)."""
    from ..filters import gmcl

    return gmcl("gmcl_recovery")


def run_gmcl_gbl(key: jax.Array, pgbm: Any, grid: Any, sequence: Any, *, num_seeds: int = 30,
                 gmcl: Any = None, config: Any = None, handoff_cov: float = 0.05,
                 mode: str = "probability", convert_lidar: bool = False,
                 gmcl_result: Any = None):
    """Global localization by GMCL, then tracking by the GBL (the paper's recipe).

    GMCL runs from an unknown start for all seeds in one call
    (:func:`~ogm2pgbm_jax.filters.run_filter` with ``global_localization=True``).  Seed ``i``
    is handed off at the first scan ``h_i`` where GMCL's x, y and yaw variances are all below
    ``handoff_cov`` (m^2, m^2, rad^2): the GBL restarts at the first node at or after
    ``h_i`` from GMCL's pose at ``h_i`` moved there by the odometry (with the wide
    correlative search of the first node), and tracks from then on.  Before that node the
    output poses and covariances are GMCL's (``info.tracking`` False).  A seed whose GMCL
    never gets that certain keeps GMCL's output throughout (``handoff_index == -1``).
    With ``config.offer_check > 0`` (``gbl_logs``) GMCL's result is still used after the
    hand-off: at every node where it is that certain at another place than the GBL, its pose
    is offered to the GBL as a candidate, tracked side by side and taken when it explains
    the next ``verify_nodes`` nodes ``offer_check`` times better (so a look-alike hand-off
    is undone once GMCL finds the truth; counted in ``relocalizations``).

    Args:
        gmcl: a :class:`~ogm2pgbm_jax.filters.Filter` (default :func:`default_gmcl`).
        gmcl_result: a finished GMCL :class:`~ogm2pgbm_jax.filters.RunResult` of this
            sequence (global localization) to hand off from instead of running GMCL again.
        grid: the occupancy grid GMCL localizes in (also checked against the PGBM's frame).
        others: as :func:`run_gbl`.

    Returns:
        :class:`~ogm2pgbm_jax.filters.RunResult` with ``method="gmcl+gbl"``,
        ``global_localization=True``.
    """
    from ..filters import Filter, run_filter
    from ..localize.result import RunResult

    t0 = time.perf_counter()
    if not (isinstance(handoff_cov, (int, float)) and math.isfinite(handoff_cov)
            and handoff_cov > 0):
        raise ParameterError(f"handoff_cov must be a variance > 0, got {handoff_cov!r}")
    if grid is None:
        raise ParameterError("run_gmcl_gbl needs the occupancy grid GMCL localizes in")
    filt = default_gmcl() if gmcl is None else gmcl
    if not isinstance(filt, Filter):
        raise ParameterError(f"gmcl must be a filters.Filter (filters.gmcl(...)), got "
                             f"{type(filt).__name__}")
    cfg = _config(config)
    seq, pts, valid, sched = _prepare(pgbm, sequence, cfg, grid, convert_lidar)
    if gmcl_result is None:
        g = run_filter(key, filt, grid, seq, num_seeds=num_seeds, global_localization=True)
    else:
        g = gmcl_result
        if g.poses.shape[1] != len(seq.stamps) or g.covariances.shape[:2] != g.poses.shape[:2]:
            raise ParameterError(f"gmcl_result has {g.poses.shape[1]} scans, the sequence "
                                 f"{len(seq.stamps)}")
    var = np.diagonal(g.covariances, axis1=-2, axis2=-1)                   # (S, T, 3)
    ok = (var < handoff_cov).all(-1) & np.isfinite(var).all(-1)
    s, t = ok.shape
    h = np.where(ok.any(1), ok.argmax(1), -1)
    # The hand-off node of each seed, and the poses its window restarts from.
    n_nodes = len(sched)
    hn = np.where(h >= 0, np.searchsorted(sched, np.maximum(h, 0), side="left"), n_nodes)
    hn = np.where(hn >= n_nodes, n_nodes, hn)            # no node left: never handed off
    hold = np.arange(n_nodes)[None] <= hn[:, None]                        # (S, N)
    hold[hn >= n_nodes] = True
    wide = np.arange(n_nodes)[None] == hn[:, None]                         # (S, N)
    override = g.poses[:, sched].astype(np.float64)                      # (S, N, 3)
    for i in range(s):
        if hn[i] < n_nodes:
            j = sched[hn[i]]
            override[i, hn[i]] = se2.compose(g.poses[i, h[i]], se2.between(seq.odom[h[i]], seq.odom[j]))
    track = _tracker(pgbm, cfg, mode, grid)
    npts, nvalid, nodom, active = _node_inputs(pts, valid, seq.odom, sched)
    m = npts.shape[0]
    extra = {}
    if cfg.offer_check > 0 and cfg.verify_nodes > 0:
        # GMCL keeps running after the hand-off: where it is confident, its pose is offered
        # to the GBL as a candidate (verified side by side, GBLConfig.offer_check).
        offered = ok[:, sched] & (np.arange(n_nodes)[None] > hn[:, None])
        extra = dict(offer=jnp.asarray(_pad_nodes(g.poses[:, sched], m), jnp.float32),
                     offered=jnp.asarray(_pad_nodes(offered, m, False)))
    out = track(jnp.asarray(override[:, 0], jnp.float32), npts, nvalid, nodom,
                jnp.asarray(_pad_nodes(override, m), jnp.float32),
                jnp.asarray(_pad_nodes(hold, m, False)), jnp.asarray(_pad_nodes(wide, m, False)),
                active=active, **extra)
    est, cov, binfo = _trim(jax.block_until_ready(out), n_nodes)
    idx, poses, covs = _expand(seq, sched, est, cov)
    start_scan = np.where(hn < n_nodes, sched[np.minimum(hn, n_nodes - 1)], t)   # (S,)
    tracking = np.arange(t)[None] >= start_scan[:, None]
    poses = np.where(tracking[..., None], poses, g.poses)
    covs = np.where(tracking[..., None, None], covs, g.covariances)
    score, on = _on_nodes(binfo.score, idx, sched, np.nan)
    cost, _ = _on_nodes(binfo.cost, idx, sched, np.nan)
    its, _ = _on_nodes(binfo.iterations, idx, sched, 0)
    rel, _ = _on_nodes(binfo.relocalized, idx, sched, False)
    rel = rel & tracking
    info = GBLRunInfo(on, idx, np.where(tracking, score, np.nan), np.where(tracking, cost, np.nan),
                      np.where(tracking, its, 0), rel, tracking,
                      np.where(start_scan < t, start_scan, -1).astype(np.int64))
    if not (hn < n_nodes).any():
        info = info._replace(handoff_index=np.full(s, -1, np.int64))
    return RunResult(method="gmcl+gbl", sequence=seq.name, stamps=seq.stamps, poses=poses,
                     covariances=covs, info=info, ground_truth=seq.ground_truth,
                     global_localization=True, wall_s=time.perf_counter() - t0)


__all__ = ["GBLRunInfo", "check_lidar", "check_map_frame", "default_gmcl", "perturbed_starts",
           "run_gbl", "run_gmcl_gbl"]
