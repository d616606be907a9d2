"""The graph-based localizer's parameters (:class:`GBLConfig`) and their config files."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..configfiles import from_mapping, read_config
from ..errors import ParameterError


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
    # gmcl+gbl: after the hand-off, a node where GMCL (still running) is confident at another
    # place (``reloc_same_*``) offers its pose as a candidate, verified like a relocalization
    # but without the failure requirement: it replaces the tracked pose when its mean score
    # over ``verify_nodes`` nodes is this many times the tracked pose's (a look-alike
    # hand-off that the GBL cannot see is wrong is undone once GMCL has found the truth).
    # Only where GMCL's confidence can be trusted: in the simulated disaster worlds GMCL is
    # confidently wrong and its offers pull the GBL away (GMCL+GBL 30 % -> 12.5 % on world
    # seeds 2000-2003), so 0 (no offers) here and 1.3 in gbl_logs (maps from the same sensor).
    offer_check: float = 0.0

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
