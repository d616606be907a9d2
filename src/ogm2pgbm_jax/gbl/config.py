"""The graph-based localizer's parameters (:class:`GBLConfig`) and their config files."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from ..configfiles import from_mapping, read_config
from ..errors import ParameterError


@dataclass(frozen=True)
class GBLConfig:
    """Parameters of the tracker (metres, radians unless named otherwise)."""

    window: int = 10
    points: int = 360                 # scan points per node (evenly subsampled beams)
    # How the node's points are chosen from the beams (``scan_points``): 0 evenly spaced
    # beams, so near surfaces get most of them (a line of debris 1 m away gets ten times the
    # points of a wall as long 10 m away, and a pose that puts that line on a wall behind it
    # outscores the truth); 1 evenly along the length of surface the scan sees, so every
    # metre weighs the same; in between, a blend.
    surface_sampling: float = 0.0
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
    init_search_xy: float = 0.45      # wider correlative search at the start
    init_search_yaw_deg: float = 15.0 # (0 switches it off)
    covariance: bool = True           # Laplace covariance of the newest node
    # Local map (probability mode): the window's older scans, rolled along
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
    # The global search's candidates, the tracked pose and a hand-off pose
    # are compared on the newest ``reloc_window`` nodes of the window (their scans placed by
    # the odometry between them), not on one scan: a look-alike place that explains the
    # newest scan rarely explains the path that led there.  1: the newest scan only (at most
    # ``window`` nodes are used).
    reloc_window: int = 6
    # ... and a candidate closer than this to the tracked pose (m, deg) is the tracked pose:
    # the alarm was false, tracking goes on.
    reloc_same_xy: float = 0.5
    reloc_same_yaw_deg: float = 15.0
    # Hypotheses: an alarm (or the global check) starts a candidate at each of the global
    # search's ``hypotheses`` best separate places (each another place than the tracked
    # pose, explaining the newest nodes ``reloc_check`` times better); they are tracked side
    # by side, and only the one with the best mean score may win.  After a kidnapping in
    # debris the truth often explains the newest scans barely better than a look-alike, or
    # a little worse: one candidate is a coin toss, several are a contest.  1: one candidate.
    hypotheses: int = 1
    # A relocalization candidate is tracked side by side with the tracked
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
    # ... or, when the tracked pose failed at every verification node (a kidnapping: it
    # never recovers), a mean score only this many times the tracked pose's (0: no such
    # rule).  After a jump in debris the truth's own score is low, and a right candidate
    # found a second after the jump can stay below ``verify_check``.
    verify_lost: float = 1.3
    # ... or already after ``verify_early_nodes`` nodes with a mean score ``verify_early``
    # times higher, the tracked pose failing at every one of them (a global check's or an
    # offered candidate: whether or not it fails); a candidate from elsewhere no better than
    # ``verify_lost`` (1 when that is 0) by then is dropped, so that the next alarm can try
    # another place.  0: neither.
    verify_early: float = 2.0
    verify_early_nodes: int = 5
    # Whatever the rule, a candidate wins only while it still explains the newest nodes
    # better than the tracked pose: an exponential average (this memory per node) of its
    # score minus the tracked pose's must be positive when it would win, or it is dropped.
    # A look-alike place beside the truth that explained a stretch of debris better wins on
    # the mean over ``verify_nodes`` nodes although the truth explains the last few better
    # (world disaster of the built-in office: a drift candidate 0.6 m off).  0: off.
    verify_recent: float = 0.7
    # gmcl+gbl: after the hand-off, a node where GMCL (still running) is confident at another
    # place (``reloc_same_*``) offers its pose as a candidate, verified like a relocalization
    # but without the failure requirement: it replaces the tracked pose when its mean score
    # over ``verify_nodes`` nodes is this many times the tracked pose's (a look-alike
    # hand-off that the GBL cannot see is wrong is undone once GMCL has found the truth).
    # Only where GMCL's confidence can be trusted: in the simulated disaster worlds GMCL is
    # confidently wrong and its offers pull the GBL away (GMCL+GBL 30 % -> 12.5 % on world
    # seeds 2000-2003), so 0 (no offers) here and 1.3 in gbl_logs (maps from the same sensor).
    offer_check: float = 0.0
    # Drift check: the score memory follows a slow slide down (in heavy debris a pose 0.5 m
    # off scores little worse than the truth did a few metres before), so the failure test
    # never fires while the window slides off.  Every ``drift_every`` nodes the newest
    # ``reloc_window`` nodes (their scans placed by the odometry) are scored at poses around
    # the tracked one: x, y within ``drift_xy`` on a ``drift_xy_step`` grid, yaw within
    # ``drift_yaw_deg`` on a ``drift_yaw_step_deg`` grid, coarsely (``drift_points`` points
    # per node on the correlative search's max-filtered map).  The best, when it lies beyond
    # the correlative window (``csm_xy``, ``csm_yaw_deg``) and explains those nodes
    # ``drift_check`` times better than the tracked pose, is a candidate: the tracked window
    # moved onto it, verified beside the tracked one like the others, winning with a mean
    # score ``drift_verify`` times higher (no failure needed).  0: no drift check.
    drift_check: float = 1.25
    drift_every: int = 5
    drift_xy: float = 0.8
    drift_xy_step: float = 0.1
    drift_yaw_deg: float = 8.0
    drift_yaw_step_deg: float = 2.0
    drift_points: int = 60
    drift_verify: float = 1.2
    drift_verify_nodes: int = 15      # ... over this many nodes
    # ... or already after ``drift_early_nodes`` nodes with a mean score ``drift_early``
    # times higher; one that is no better by then is dropped (0: neither).
    drift_early: float = 0.0
    drift_early_nodes: int = 5
    # Global check: every ``global_every`` nodes the global search runs even without an
    # alarm (once for all starts); its pose, when it is another place (``reloc_same_*``) and
    # explains the newest ``reloc_window`` nodes ``global_check`` times better than a start's
    # tracked pose, is a candidate verified like a relocalization but without the failure
    # requirement (``verify_check``).  A wrong hand-off or a kidnapping that the score
    # memory has got used to is found this way.  0: no global check.
    global_check: float = 1.5
    global_every: int = 25
    # Free-space check: a beam cannot pass through a wall (clutter, debris and people only
    # shorten beams), so a pose from which many beams cross an obstacle of the occupancy grid
    # more than ``free_space_tol`` before their ends is wrong, however well its points land
    # on walls behind.  Where two poses compete, a score is multiplied by ``1 - free_space
    # x`` that share of beams (at least 0): both poses' scores where they lie near each other
    # (the drift check, which ranks the ``drift_peaks`` best separate peaks of its grid this
    # way, and the verification of its and the start's candidates), only the candidate's
    # where it comes from elsewhere (relocalization, the global and hand-off checks, their
    # verification): where walls have collapsed the truth's beams cross the map's walls
    # too, so the factor may hold a far candidate back but never push one forward.  Needs
    # the occupancy grid (``run_gbl(..., grid=)``); 0 or no grid: off.
    free_space: float = 2.0
    free_space_tol: float = 0.3
    drift_peaks: int = 8
    # False (the default): the near poses (the drift check, the start's candidate) are
    # compared without the factor, so only a candidate from elsewhere is held back by it.
    # With it on as well (and ``drift_early: 1.5``) disaster tracking went 90 -> 96.7 % on
    # the development world seeds 2000-2019, but on world seeds 4000-4019 disaster 91.7 ->
    # 95 % and reality 100 -> 95 % (one world where glass and removed partitions let the
    # truth's beams cross the map's walls, README "Robustness over world seeds").
    free_space_near: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.window, int) or self.window < 1:
            raise ParameterError(f"window must be an integer >= 1 node, got {self.window!r}")
        if not isinstance(self.verify_nodes, int) or self.verify_nodes < 0:
            raise ParameterError(f"verify_nodes must be an integer >= 0, got "
                                 f"{self.verify_nodes!r}")
        if not isinstance(self.reloc_window, int) or self.reloc_window < 1:
            raise ParameterError(f"reloc_window must be an integer >= 1 node (at most the "
                                 f"window is used), got {self.reloc_window!r}")
        for name in ("drift_every", "drift_points", "drift_verify_nodes", "global_every",
                     "drift_peaks", "drift_early_nodes", "verify_early_nodes", "hypotheses"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ParameterError(f"{name} must be an integer >= 1, got {v!r}")
        for name in ("robust_odometry", "covariance", "local_map", "csm", "csm_refine",
                     "relocalize", "free_space_near"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ParameterError(f"{name} must be true or false, got "
                                     f"{getattr(self, name)!r}")
        if not 0.0 <= self.surface_sampling <= 1.0:
            raise ParameterError(f"surface_sampling must be within [0, 1] (0: evenly spaced "
                                 f"beams, 1: evenly along the surface), got "
                                 f"{self.surface_sampling!r}")
        if not isinstance(self.points, int) or self.points < 1:
            raise ParameterError(f"points must be an integer >= 1, got {self.points!r}")
        for name in ("node_distance", "node_angle_deg", "sigma_p", "sigma_d", "loss_scale",
                     "csm_xy_step", "csm_yaw_step_deg", "drift_xy_step", "drift_yaw_step_deg"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("verify_check", "init_check", "verify_fail", "offer_check",
                     "handoff_check", "reloc_check", "drift_check", "drift_verify", "drift_xy",
                     "drift_yaw_deg", "global_check", "free_space", "free_space_tol",
                     "drift_early", "verify_lost", "verify_early"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v < 0:
                raise ParameterError(f"{name} must be a number >= 0, got {v!r}")
        v = self.verify_recent
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < 1:
            raise ParameterError(f"verify_recent must be a number in [0, 1) (the memory of the "
                                 f"exponential average per node; 0: off), got {v!r}")


@dataclass(frozen=True)
class GBLKernel:
    """The tracker's structure (static: a change compiles a new program): array sizes, loop
    counts and which parts run.  Everything else is a traced number in :class:`GBLParams`."""

    mode: str = "probability"        # "probability" (PGBM submaps) or "distance" (OGM)
    window: int = 10
    loss: str = "huber"
    robust_odometry: bool = False
    yaw_per_m: bool = False           # odom_sigma_yaw_per_m is not zero
    lm_iterations: int = 8
    covariance: bool = True
    local_map: bool = True            # (probability mode only)
    local_map_cells: int = 256
    csm: bool = True
    csm_points: int = 120
    csm_refine: bool = True
    init_search: bool = True
    relocalize: bool = True
    reloc_points: int = 90
    reloc_top: int = 32
    reloc_window: int = 6             # at most ``window``
    hypotheses: int = 1               # candidate slots per start
    verify: bool = True               # verify_nodes > 0
    handoff_check: bool = True        # handoff_check > 0
    offers: bool = False              # offer_check > 0 (and verify)
    drift: bool = True                # drift_check > 0 (and verify)
    drift_every: int = 5
    drift_points: int = 60
    global_check: bool = True         # global_check > 0 (and verify, relocalize)
    global_every: int = 25
    free_space: bool = True           # free_space > 0 (and an occupancy grid, prepare_maps)
    drift_peaks: int = 8
    free_space_near: bool = False     # ... also on the near poses (drift check, start)


class GBLParams(NamedTuple):
    """The tracker's numbers, traced (a new value runs the same compiled program).  Each is
    the float32 rounding of the :class:`GBLConfig` expression it stands for, as a Python
    constant in the traced code would be, so both give the same bits."""

    sigma_p: Any
    sigma_d: Any
    loss_scale: Any
    odom_sigma_xy: Any                # (2,)
    odom_sigma_yaw: Any               # (2,)
    odom_sigma_yaw_per_m: Any
    prior_sigma: Any                  # (3,)
    init_sigma: Any                   # (3,)
    lm_tol: Any
    node_distance: Any
    node_angle: Any                   # rad
    fail_ratio: Any
    fail_nodes: Any                   # int32
    score_memory: Any
    score_keep: Any                   # 1 - score_memory
    handoff_check: Any
    reloc_check: Any
    same_xy: Any
    same_yaw: Any                     # rad
    verify_nodes: Any                 # int32
    verify_check: Any
    verify_fail_nodes: Any            # verify_fail * verify_nodes
    verify_lost: Any                  # inf when 0 (never)
    verify_early: Any
    verify_early_nodes: Any           # int32; never (2**30) when verify_early is 0
    verify_drop: Any                  # verify_lost (or 1); -1 (never) when verify_early is 0
    recent_memory: Any                # verify_recent
    recent_floor: Any                 # 0; -inf (never holds back) when verify_recent is 0
    init_check: Any
    init_same_xy: Any                 # half a correlative step: the wide search moved
    init_same_yaw: Any
    offer_check: Any
    local_map_p: Any
    local_map_min_nodes: Any
    local_map_taps: Any               # (5,) the Gaussian bump of a local-map hit
    csm_offsets: Any                  # (C, 3) the correlative search window
    wide_offsets: Any                 # (W, 3) ... at the start
    half_offsets: Any                 # (H, 3) ... its half-step refinement
    fine_offsets: Any                 # (F, 3) the global search's refinement
    drift_check: Any
    drift_verify: Any
    drift_verify_nodes: Any           # int32
    drift_same_xy: Any                # the correlative window: a pose within it is the same
    drift_same_yaw: Any
    drift_offsets: Any                # (D, 3) the drift check's poses around the tracked one
    drift_early: Any
    drift_early_nodes: Any            # int32; never (2**30) when drift_early is 0
    global_check: Any
    free_space: Any
    free_space_tol: Any
    drift_peak_xy: Any                # a drift peak's neighbourhood: 2.5 grid steps
    drift_peak_yaw: Any


def offsets(xy_half: float, xy_step: float, yaw_half_deg: float, yaw_step_deg: float
            ) -> np.ndarray:
    """(n, 3) float32 grid of (dx, dy, dyaw) offsets within the half-widths, x slowest."""
    n_xy = int(round(xy_half / xy_step))
    xy = np.arange(-n_xy, n_xy + 1) * xy_step
    n_yaw = int(round(yaw_half_deg / yaw_step_deg))
    yaw = np.radians(np.arange(-n_yaw, n_yaw + 1) * yaw_step_deg)
    gx, gy, gyaw = np.meshgrid(xy, xy, yaw, indexing="ij")
    return np.c_[gx.ravel(), gy.ravel(), gyaw.ravel()].astype(np.float32)


def split_config(cfg: GBLConfig, mode: str = "probability") -> tuple[GBLKernel, GBLParams]:
    """``cfg`` as the static :class:`GBLKernel` and the traced :class:`GBLParams`."""
    if mode not in ("probability", "distance"):
        raise ParameterError(f"mode must be 'probability' or 'distance', got {mode!r}")
    init_search = cfg.init_search_xy > 0 and cfg.init_search_yaw_deg > 0
    kernel = GBLKernel(
        mode=mode, window=cfg.window, loss=cfg.loss, robust_odometry=bool(cfg.robust_odometry),
        yaw_per_m=bool(cfg.odom_sigma_yaw_per_m), lm_iterations=int(cfg.lm_iterations),
        covariance=bool(cfg.covariance), local_map=bool(cfg.local_map) and mode == "probability",
        local_map_cells=int(cfg.local_map_cells), csm=bool(cfg.csm),
        csm_points=int(cfg.csm_points), csm_refine=bool(cfg.csm_refine),
        init_search=init_search and bool(cfg.csm), relocalize=bool(cfg.relocalize),
        reloc_points=int(cfg.reloc_points), reloc_top=int(cfg.reloc_top),
        reloc_window=min(int(cfg.reloc_window), cfg.window), hypotheses=int(cfg.hypotheses),
        verify=cfg.verify_nodes > 0,
        handoff_check=cfg.handoff_check > 0,
        offers=cfg.offer_check > 0 and cfg.verify_nodes > 0,
        drift=cfg.drift_check > 0 and cfg.verify_nodes > 0, drift_every=int(cfg.drift_every),
        drift_points=int(cfg.drift_points),
        global_check=cfg.global_check > 0 and cfg.verify_nodes > 0 and bool(cfg.relocalize),
        global_every=int(cfg.global_every), free_space=cfg.free_space > 0,
        drift_peaks=int(cfg.drift_peaks), free_space_near=bool(cfg.free_space_near))
    f = np.float32
    taps = np.exp(-0.5 * (np.arange(-2, 3) / max(cfg.local_map_blur, 1e-3)) ** 2)
    n_ref = int(round(cfg.reloc_xy / cfg.csm_xy_step / 2))
    n_ryaw = int(round(cfg.reloc_yaw_deg / 2 / cfg.csm_yaw_step_deg))
    wide = offsets(cfg.init_search_xy, cfg.csm_xy_step, cfg.init_search_yaw_deg,
                   cfg.csm_yaw_step_deg) if init_search else None
    csm = offsets(cfg.csm_xy, cfg.csm_xy_step, cfg.csm_yaw_deg, cfg.csm_yaw_step_deg)
    params = GBLParams(
        sigma_p=f(cfg.sigma_p), sigma_d=f(cfg.sigma_d), loss_scale=f(cfg.loss_scale),
        odom_sigma_xy=np.asarray(cfg.odom_sigma_xy, f),
        odom_sigma_yaw=np.asarray(cfg.odom_sigma_yaw, f),
        odom_sigma_yaw_per_m=f(cfg.odom_sigma_yaw_per_m),
        prior_sigma=np.asarray(cfg.prior_sigma, f), init_sigma=np.asarray(cfg.init_sigma, f),
        lm_tol=f(cfg.lm_tol), node_distance=f(cfg.node_distance),
        node_angle=f(math.radians(cfg.node_angle_deg)), fail_ratio=f(cfg.fail_ratio),
        fail_nodes=np.int32(cfg.fail_nodes), score_memory=f(cfg.score_memory),
        score_keep=f(1 - cfg.score_memory), handoff_check=f(cfg.handoff_check),
        reloc_check=f(cfg.reloc_check), same_xy=f(cfg.reloc_same_xy),
        same_yaw=f(math.radians(cfg.reloc_same_yaw_deg)),
        verify_nodes=np.int32(cfg.verify_nodes), verify_check=f(cfg.verify_check),
        verify_fail_nodes=f(cfg.verify_fail * cfg.verify_nodes),
        verify_lost=f(cfg.verify_lost if cfg.verify_lost > 0 else np.inf),
        verify_early=f(cfg.verify_early),
        verify_early_nodes=np.int32(cfg.verify_early_nodes if cfg.verify_early > 0 else 1 << 30),
        verify_drop=f((cfg.verify_lost or 1.0) if cfg.verify_early > 0 else -1.0),
        recent_memory=f(cfg.verify_recent),
        recent_floor=f(0.0 if cfg.verify_recent > 0 else -np.inf),
        init_check=f(cfg.init_check),
        init_same_xy=f(0.5 * cfg.csm_xy_step),
        init_same_yaw=f(0.5 * math.radians(cfg.csm_yaw_step_deg)),
        offer_check=f(cfg.offer_check), local_map_p=f(cfg.local_map_p),
        local_map_min_nodes=f(cfg.local_map_min_nodes),
        local_map_taps=(taps / taps.max()).astype(f), csm_offsets=csm,
        wide_offsets=csm if wide is None else wide,
        half_offsets=offsets(cfg.csm_xy_step / 2, cfg.csm_xy_step / 2,
                             cfg.csm_yaw_step_deg / 2, cfg.csm_yaw_step_deg / 2),
        fine_offsets=offsets(n_ref * cfg.csm_xy_step, cfg.csm_xy_step,
                             n_ryaw * cfg.csm_yaw_step_deg, cfg.csm_yaw_step_deg),
        drift_check=f(cfg.drift_check), drift_verify=f(cfg.drift_verify),
        drift_verify_nodes=np.int32(cfg.drift_verify_nodes),
        drift_same_xy=f(cfg.csm_xy), drift_same_yaw=f(math.radians(cfg.csm_yaw_deg)),
        drift_offsets=offsets(cfg.drift_xy, cfg.drift_xy_step, cfg.drift_yaw_deg,
                              cfg.drift_yaw_step_deg),
        drift_early=f(cfg.drift_early),
        drift_early_nodes=np.int32(cfg.drift_early_nodes if cfg.drift_early > 0 else 1 << 30),
        global_check=f(cfg.global_check), free_space=f(cfg.free_space),
        free_space_tol=f(cfg.free_space_tol), drift_peak_xy=f(2.5 * cfg.drift_xy_step),
        drift_peak_yaw=f(math.radians(2.5 * cfg.drift_yaw_step_deg)))
    return kernel, params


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
    return from_mapping(GBLConfig, values, where, "GBL parameter")
