"""OGM -> pose-graph-based map: coverage path, simulated scans, submaps and constraints.

The pipeline of :func:`ogm_to_pgbm`:

1. :func:`~ogm2pgbm_jax.pgbm.coverage.find_regions` and a wavefront coverage walk per region;
2. poses along the walk (yaw along the direction of travel, smoothed over
   ``heading_window``), time stamps from the robot's speed limits;
3. a motion filter (Cartographer's: a node after 0.2 m, 1 deg or 5 s by default);
4. one batched JAX ray-casting call simulates every node's scan (noise-free by default);
5. submaps as Cartographer's 2D trajectory builder makes them: two overlapping active submaps,
   each scan inserted into both, a new submap every ``num_range_data`` scans, a submap
   finished after ``2 * num_range_data``; cell values follow Cartographer's odds updates
   (:mod:`~ogm2pgbm_jax.pgbm.probability`);
6. constraints with the exact relative poses: INTRA_SUBMAP for every (node, submap it was
   inserted into), INTER_SUBMAP for every other submap within ``constraint_max_distance``
   whose cells explain the node's scan (mean hit probability at its endpoints of at least
   ``constraint_min_score``, the score Cartographer's constraint builder thresholds).

Scan insertion rasterises, per scan, the polygon spanned by the sensor origin and the beam
ends (missing returns shortened to ``missing_data_ray_length``, as Cartographer does) with
OpenCV at 1/16-cell precision: its cells are the misses; the cells holding an endpoint are the
hits.  With 0.25 deg beams the polygon and the union of the rays' cells differ only in slivers
thinner than a cell; doing it per polygon is ~50x faster than walking every ray.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .. import se2
from ..configfiles import from_mapping, read_config
from ..errors import ParameterError
from ..maps.grid import OccupancyGrid
from ..sensors.lidar import HOKUYO_UST10LX, LidarSpec
from . import coverage
from .model import DEFAULT_START_TIME, INTER_SUBMAP, INTRA_SUBMAP, PoseGraphMap, Submap
from .probability import update_table, value_to_probability

# fillPoly's sub-pixel precision: coordinates carry this many fractional bits.
_SHIFT = 4


@dataclass(frozen=True)
class PgbmConfig:
    """Every parameter of :func:`ogm_to_pgbm` (units in the names or the comments)."""

    lidar: LidarSpec = HOKUYO_UST10LX
    unknown: str = "pass"              # unknown cells do not stop rays ("stop" to change)
    # where to drive
    robot_radius: float = 0.2          # m, clearance kept from walls and unknown space
    max_gap: float = 2.0               # m, widest facade gap closed when the outside is free
    leak: str = "auto"                 # "auto": cover only the building; "keep": all free space
    regions: str = "all"               # "all": one trajectory per region; "largest"
    min_region_area: float = 1.0       # m^2, smaller traversable regions are skipped
    prune: float = 0.5                 # m, skeleton spurs up to this long are removed
    heading_window: float = 0.3        # m, the yaw follows the path tangent over this length
    speed: float = 0.5                 # m/s, for time stamps
    angular_speed: float = 1.0         # rad/s, for time stamps
    # Cartographer's motion filter
    motion_max_distance: float = 0.2   # m
    motion_max_angle_deg: float = 1.0  # deg
    motion_max_time: float = 5.0       # s
    # submaps
    submap_resolution: float = 0.05    # m
    num_range_data: int = 90
    hit_probability: float = 0.55
    miss_probability: float = 0.49
    missing_data_ray_length: float = 5.0  # m, misses inserted along beams without a return
    # constraints
    constraint_max_distance: float = 15.0  # m, node to submap origin
    constraint_min_score: float = 0.55
    constraint_points: int = 200       # beams sampled per node for the overlap score
    intra_weights: tuple[float, float] = (5e2, 1.6e3)   # translation, rotation
    inter_weights: tuple[float, float] = (1.1e4, 1e5)
    start_time: float = DEFAULT_START_TIME

    def __post_init__(self) -> None:
        positive = ("max_gap", "prune", "heading_window", "speed", "angular_speed",
                    "motion_max_distance", "motion_max_angle_deg", "motion_max_time",
                    "submap_resolution", "missing_data_ray_length", "constraint_max_distance")
        for name in positive:
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ParameterError(f"config {name} must be a number > 0, got {v!r}")
        for name in ("robot_radius", "min_region_area"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ParameterError(f"config {name} must be a number >= 0, got {v!r}")
        for name in ("hit_probability", "miss_probability", "constraint_min_score"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not 0 < v < 1:
                raise ParameterError(f"config {name} must be in (0, 1), got {v!r}")
        if not isinstance(self.num_range_data, int) or self.num_range_data < 1:
            raise ParameterError(f"config num_range_data must be an integer >= 1, "
                                 f"got {self.num_range_data!r}")
        if not isinstance(self.constraint_points, int) or self.constraint_points < 1:
            raise ParameterError(f"config constraint_points must be an integer >= 1, "
                                 f"got {self.constraint_points!r}")
        if self.unknown not in ("pass", "stop"):
            raise ParameterError(f"config unknown must be 'pass' or 'stop', got {self.unknown!r}")
        if not isinstance(self.lidar, LidarSpec):
            raise ParameterError("config lidar must be a LidarSpec")
        object.__setattr__(self, "intra_weights", tuple(float(w) for w in self.intra_weights))
        object.__setattr__(self, "inter_weights", tuple(float(w) for w in self.inter_weights))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["lidar"] = self.lidar.to_dict()
        d["intra_weights"] = list(self.intra_weights)
        d["inter_weights"] = list(self.inter_weights)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "config") -> PgbmConfig:
        return from_mapping(cls, d, where, "PGBM option")

    @classmethod
    def from_yaml(cls, path: str | Path) -> PgbmConfig:
        """Read a YAML file of these fields, or a built-in config by name
        (``"reference_laser"``, :mod:`ogm2pgbm_jax.configfiles`)."""
        path, d = read_config(path, "PGBM config")
        return cls.from_dict(d or {}, str(path))


# --------------------------------------------------------------------------------------
# 1-3: path, poses, stamps, nodes
# --------------------------------------------------------------------------------------
def path_poses(cells: np.ndarray, grid: OccupancyGrid, heading_window: float) -> np.ndarray:
    """(K, 2) walk cells -> (K, 3) map-frame poses, yaw along the smoothed tangent."""
    xy = grid.cell_centers(cells[:, 0], cells[:, 1])
    k = len(xy)
    if k == 1:
        return np.c_[xy, np.zeros(1)]
    w = max(1, int(round(heading_window / grid.resolution / 2)))
    i = np.arange(k)
    tangent = xy[np.minimum(i + w, k - 1)] - xy[np.maximum(i - w, 0)]
    # Where the walk doubles back on itself the tangent vanishes: fall back to the step.
    step = xy[np.minimum(i + 1, k - 1)] - xy[np.maximum(i - 1, 0)]
    small = np.hypot(*tangent.T) < 0.5 * grid.resolution
    tangent[small] = step[small]
    yaw = np.arctan2(tangent[:, 1], tangent[:, 0])
    # Remaining zero tangents (never with 8-connected steps) keep the previous yaw.
    return np.c_[xy, se2.wrap_angle(yaw)]


def path_stamps(poses: np.ndarray, speed: float, angular_speed: float) -> np.ndarray:
    """Seconds from the first pose, driving at ``speed`` and turning at ``angular_speed``."""
    if len(poses) < 2:
        return np.zeros(len(poses))
    ds = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    dyaw = np.abs(se2.wrap_angle(np.diff(poses[:, 2])))
    return np.r_[0.0, np.cumsum(np.maximum(ds / speed, dyaw / angular_speed))]


def motion_filter(poses: np.ndarray, stamps: np.ndarray, max_distance: float,
                  max_angle: float, max_time: float) -> np.ndarray:
    """Indices of the poses Cartographer's motion filter passes (the first always, then each
    pose that moved more than ``max_distance`` m, turned more than ``max_angle`` rad or came
    more than ``max_time`` s after the last node); the last pose is kept too."""
    keep = [0]
    lx, ly, lyaw = poses[0]
    lt = stamps[0]
    for i in range(1, len(poses)):
        x, y, yaw = poses[i]
        if (math.hypot(x - lx, y - ly) > max_distance
                or abs(math.remainder(yaw - lyaw, 2 * math.pi)) > max_angle
                or stamps[i] - lt > max_time):
            keep.append(i)
            lx, ly, lyaw, lt = x, y, yaw, stamps[i]
    if keep[-1] != len(poses) - 1:
        keep.append(len(poses) - 1)
    return np.asarray(keep)


# Scans are cast in chunks of this many poses: one compiled shape for every map (the JIT
# cost is paid once, and hits the persistent cache across maps).  The caster's default step
# schedule serves full scans as well as any (measured on OGM_empty, 256 x 1081 rays).
SCAN_CHUNK = 256


@functools.lru_cache(maxsize=1)
def _jitted_cast():
    """One jitted ray caster for all calls (so a second map of the same shape does not
    compile again)."""
    import jax

    from ..sensors.raycast import cast_rays

    return jax.jit(cast_rays, static_argnames=("max_range",))


def simulate_scans(grid: OccupancyGrid, poses: np.ndarray, lidar: LidarSpec,
                   unknown: str = "pass") -> np.ndarray:
    """(N, B) float32 noise-free ranges of ``lidar`` at every pose (JAX, in fixed chunks)."""
    import jax

    from ..sensors.raycast import ray_cast_map

    poses = np.asarray(poses, np.float32).reshape(-1, 3)
    n = len(poses)
    if n == 0:
        return np.zeros((0, lidar.num_beams), np.float32)
    rcm = ray_cast_map(grid, unknown)
    angles = jax.numpy.asarray(lidar.angles, jax.numpy.float32)
    cast = functools.partial(_jitted_cast(), max_range=float(lidar.range_max))
    chunk = min(SCAN_CHUNK, n)
    pad = -n % chunk
    padded = np.concatenate([poses, np.repeat(poses[-1:], pad, axis=0)])
    out = [cast(rcm, padded[i:i + chunk], angles) for i in range(0, len(padded), chunk)]
    return np.concatenate([np.asarray(o) for o in out])[:n]


# --------------------------------------------------------------------------------------
# 5: submaps
# --------------------------------------------------------------------------------------
@dataclass
class _ScanRaster:
    """One scan in lattice coordinates (cells of ``resolution``, lattice origin at 0, 0)."""

    x0: int
    y0: int
    x1: int
    y1: int
    miss: np.ndarray     # (y1 - y0, x1 - x0) bool, cells of the polygon that are not hits
    hits: np.ndarray     # (n, 2) int (ix, iy) lattice cells holding an endpoint


def _raster_scan(pose: np.ndarray, ranges: np.ndarray, angles: np.ndarray, lidar: LidarSpec,
                 resolution: float, missing_ray: float) -> _ScanRaster:
    hit = (ranges < lidar.range_max) & (ranges >= lidar.range_min) & np.isfinite(ranges)
    r = np.where(hit, ranges, min(missing_ray, lidar.range_max))
    # Misses stop half a cell short of the endpoint so the polygon edge stays off the wall.
    r_miss = np.where(hit, np.maximum(r - 0.5 * resolution, 0.0), r)
    a = pose[2] + angles
    c, s = np.cos(a), np.sin(a)
    ox, oy = pose[0] / resolution, pose[1] / resolution
    mx = ox + r_miss * c / resolution
    my = oy + r_miss * s / resolution
    hx = np.floor(ox + ranges[hit] * c[hit] / resolution).astype(np.int64)
    hy = np.floor(oy + ranges[hit] * s[hit] / resolution).astype(np.int64)
    xs = np.r_[ox, mx]
    ys = np.r_[oy, my]
    x0 = int(math.floor(min(xs.min(), hx.min(initial=10**9)))) - 1
    y0 = int(math.floor(min(ys.min(), hy.min(initial=10**9)))) - 1
    x1 = int(math.ceil(max(xs.max(), hx.max(initial=-10**9)))) + 2
    y1 = int(math.ceil(max(ys.max(), hy.max(initial=-10**9)))) + 2
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    # Pixel (i, j) of the mask is lattice cell (x0 + i, y0 + j), centre at +0.5.
    pts = np.rint(np.stack([xs - x0 - 0.5, ys - y0 - 0.5], -1) * (1 << _SHIFT)).astype(np.int32)
    cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=_SHIFT)
    w = x1 - x0
    flat = np.unique((hy - y0) * w + (hx - x0))
    hits = np.stack([flat % w + x0, flat // w + y0], -1)
    miss = mask.view(bool)
    miss.reshape(-1)[flat] = False
    return _ScanRaster(x0, y0, x1, y1, miss, hits)


@dataclass
class _SubmapBuilder:
    pose: np.ndarray
    x0: int
    y0: int
    values: np.ndarray  # (H, W) uint16
    nodes: list[int] = field(default_factory=list)


def _lattice_bounds(raster: _ScanRaster) -> tuple[int, int, int, int]:
    return raster.x0, raster.y0, raster.x1, raster.y1


def build_submaps(node_poses: np.ndarray, node_ranges: np.ndarray, node_trajectory: np.ndarray,
                  cfg: PgbmConfig, progress: Callable[[int], None] | None = None
                  ) -> tuple[list[Submap], list[list[int]]]:
    """Cartographer-style submaps of every trajectory; returns them and, per submap, the nodes
    inserted into it."""
    res = cfg.submap_resolution
    angles = cfg.lidar.angles
    hit_table = update_table(cfg.hit_probability)
    miss_table = update_table(cfg.miss_probability)
    rasters = [_raster_scan(p, r, angles, cfg.lidar, res, cfg.missing_data_ray_length)
               for p, r in zip(node_poses, node_ranges)]
    n = cfg.num_range_data
    submaps: list[Submap] = []
    members: list[list[int]] = []
    for traj in np.unique(node_trajectory):
        ids = np.flatnonzero(node_trajectory == traj)
        # Submap k of the trajectory holds its nodes [k n, k n + 2 n): the layout of
        # Cartographer's two active submaps.
        num = max(1, math.ceil((len(ids) - n) / n)) if len(ids) > n else 1
        for k in range(num):
            part = ids[k * n: k * n + 2 * n]
            bounds = np.array([_lattice_bounds(rasters[i]) for i in part])
            x0, y0 = bounds[:, 0].min(), bounds[:, 1].min()
            x1, y1 = bounds[:, 2].max(), bounds[:, 3].max()
            values = np.zeros((y1 - y0, x1 - x0), np.uint16)
            flat_values = values.reshape(-1)
            width = x1 - x0
            for i in part:
                ras = rasters[i]
                # Hits first; misses skip the cells a hit updated (they are not in `miss`).
                # Each cell appears once per scan, so fancy-index updates are exact.
                f = (ras.hits[:, 1] - y0) * width + (ras.hits[:, 0] - x0)
                flat_values[f] = hit_table[flat_values[f]]
                win = values[ras.y0 - y0: ras.y1 - y0, ras.x0 - x0: ras.x1 - x0]
                win[ras.miss] = miss_table[win[ras.miss]]
            probability = value_to_probability(values)
            submaps.append(Submap(
                pose=np.r_[node_poses[part[0], :2], 0.0],
                resolution=res,
                grid_origin=np.array([x0 * res, y0 * res]),
                probability=probability,
                num_range_data=len(part),
                # The trajectory is complete: no submap will receive more scans.
                finished=True,
                trajectory=int(traj),
            ))
            members.append([int(i) for i in part])
            if progress:
                progress(len(part))
    return submaps, members


# --------------------------------------------------------------------------------------
# 6: constraints
# --------------------------------------------------------------------------------------
def overlap_scores(submap: Submap, node_poses: np.ndarray, node_ranges: np.ndarray,
                   lidar: LidarSpec, num_points: int) -> np.ndarray:
    """(N,) mean hit probability of each node's scan endpoints in ``submap`` (unknown cells and
    cells outside count as the minimum probability 0.1, as in Cartographer's scoring)."""
    b = lidar.num_beams
    sel = np.unique(np.linspace(0, b - 1, min(num_points, b)).round().astype(int))
    r = node_ranges[:, sel].astype(np.float64)
    valid = (r < lidar.range_max) & (r >= lidar.range_min) & np.isfinite(r)
    a = node_poses[:, 2:3] + lidar.angles[sel][None]
    x = node_poses[:, 0:1] + np.where(valid, r, 0) * np.cos(a)
    y = node_poses[:, 1:2] + np.where(valid, r, 0) * np.sin(a)
    col = np.floor((x - submap.grid_origin[0]) / submap.resolution).astype(np.int64)
    row = np.floor((y - submap.grid_origin[1]) / submap.resolution).astype(np.int64)
    h, w = submap.shape
    inside = valid & (row >= 0) & (row < h) & (col >= 0) & (col < w)
    p = np.full(r.shape, 0.1)
    prob = np.nan_to_num(submap.probability, nan=0.1)
    p[inside] = prob[row[inside], col[inside]]
    count = valid.sum(1)
    return np.where(count > 0, (p * valid).sum(1) / np.maximum(count, 1), 0.0)


def build_constraints(submaps: list[Submap], members: list[list[int]], node_poses: np.ndarray,
                      node_ranges: np.ndarray, node_trajectory: np.ndarray, cfg: PgbmConfig
                      ) -> dict[str, np.ndarray]:
    sub_idx, node_idx, kind = [], [], []
    for j, (sm, nodes) in enumerate(zip(submaps, members)):
        sub_idx += [j] * len(nodes)
        node_idx += nodes
        kind += [INTRA_SUBMAP] * len(nodes)
        if not sm.finished:
            continue
        near = np.hypot(*(node_poses[:, :2] - sm.pose[:2]).T) <= cfg.constraint_max_distance
        near[nodes] = False
        cand = np.flatnonzero(near)
        if len(cand) == 0:
            continue
        score = overlap_scores(sm, node_poses[cand], node_ranges[cand], cfg.lidar,
                               cfg.constraint_points)
        good = cand[score >= cfg.constraint_min_score]
        sub_idx += [j] * len(good)
        node_idx += good.tolist()
        kind += [INTER_SUBMAP] * len(good)
    sub_idx = np.asarray(sub_idx, np.int32)
    node_idx = np.asarray(node_idx, np.int32)
    kind = np.asarray(kind, np.int8)
    order = np.lexsort((node_idx, sub_idx, kind))
    sub_idx, node_idx, kind = sub_idx[order], node_idx[order], kind[order]
    sub_pose = np.array([s.pose for s in submaps]).reshape(-1, 3)
    rel = se2.between(sub_pose[sub_idx], node_poses[node_idx]) if len(sub_idx) else np.zeros((0, 3))
    weights = np.where((kind == INTRA_SUBMAP)[:, None], np.array(cfg.intra_weights)[None],
                       np.array(cfg.inter_weights)[None])
    return dict(constraint_submap=sub_idx, constraint_node=node_idx, constraint_pose=rel,
                constraint_kind=kind, constraint_weight=weights.reshape(-1, 2))


# --------------------------------------------------------------------------------------
# coverage check
# --------------------------------------------------------------------------------------
def seen_cells(grid: OccupancyGrid, node_poses: np.ndarray, node_ranges: np.ndarray,
               lidar: LidarSpec) -> np.ndarray:
    """(H, W) bool: cells of ``grid`` within range and line of sight of at least one node
    (inside the polygon of some scan, each beam cut at its range)."""
    seen = np.zeros(grid.shape, np.uint8)
    angles = lidar.angles
    for pose, r in zip(node_poses, node_ranges):
        rr = np.where(np.isfinite(r), np.minimum(r, lidar.range_max), lidar.range_max)
        a = pose[2] + angles
        xy = np.concatenate([pose[None, :2],
                             np.stack([pose[0] + rr * np.cos(a), pose[1] + rr * np.sin(a)], -1)])
        u, v = grid.world_to_grid(xy)
        poly = np.rint(np.stack([u - 0.5, v - 0.5], -1) * (1 << _SHIFT)).astype(np.int32)
        cv2.fillPoly(seen, [poly], 1, lineType=cv2.LINE_8, shift=_SHIFT)
    return seen.astype(bool)


# --------------------------------------------------------------------------------------
# the whole pipeline
# --------------------------------------------------------------------------------------
def _free_to_cover(grid: OccupancyGrid, regions: coverage.Regions) -> np.ndarray:
    """Free cells of the components (8-connected, through free cells) that hold a covered
    region: what the scans must see."""
    n, labels = cv2.connectedComponents(grid.free.astype(np.uint8), connectivity=8)
    ids = set()
    for m in regions.masks:
        ids |= set(np.unique(labels[m]).tolist())
    ids.discard(0)
    mask = np.isin(labels, sorted(ids))
    if regions.interior is not None:
        mask &= regions.interior
    return mask


def ogm_to_pgbm(grid: OccupancyGrid, lidar: LidarSpec | None = None,
                config: PgbmConfig | None = None, *, source: dict[str, Any] | None = None,
                where: str = "map", progress: Callable[[str], None] | None = None,
                show_bars: bool = False) -> PoseGraphMap:
    """Build the pose-graph-based map of ``grid`` (see the module docstring).

    Args:
        grid: the occupancy grid map.
        lidar: overrides ``config.lidar``.
        config: all parameters (:class:`PgbmConfig` defaults otherwise).
        source: extra metadata stored in the result (e.g. the map's path).
        where: the map's name for messages.
        progress: called with one line per stage.
        show_bars: draw a progress bar (tqdm) for submap insertion.
    """
    cfg = config or PgbmConfig()
    if lidar is not None:
        cfg = replace(cfg, lidar=lidar)
    say = progress or (lambda msg: None)
    timings: dict[str, float] = {}
    t = time.perf_counter()

    regions = coverage.find_regions(grid, cfg.robot_radius, cfg.max_gap, cfg.leak, cfg.regions,
                                    cfg.min_region_area, where)
    say(regions.message)
    paths, path_traj = [], []
    for k, mask in enumerate(regions.masks):
        band = coverage.skeleton(mask, grid.resolution, cfg.prune)
        cells = coverage.coverage_path(band)
        paths.append(path_poses(cells, grid, cfg.heading_window))
        path_traj.append(np.full(len(cells), k, np.int32))
    timings["path_s"] = time.perf_counter() - t

    # Stamps run on across trajectories (one recording, one trajectory after another).
    node_poses, node_stamps, node_traj = [], [], []
    offset = 0.0
    for k, poses in enumerate(paths):
        stamps = path_stamps(poses, cfg.speed, cfg.angular_speed) + offset
        keep = motion_filter(poses, stamps, cfg.motion_max_distance,
                             math.radians(cfg.motion_max_angle_deg), cfg.motion_max_time)
        node_poses.append(poses[keep])
        node_stamps.append(stamps[keep])
        node_traj.append(np.full(len(keep), k, np.int32))
        offset = stamps[-1] + 1.0
    node_poses = np.concatenate(node_poses)
    node_stamps = np.concatenate(node_stamps)
    node_traj = np.concatenate(node_traj)
    path = np.concatenate(paths)
    say(f"coverage path: {len(path)} waypoints, {len(node_poses)} nodes "
        f"({time.perf_counter() - t:.2f} s)")

    t1 = time.perf_counter()
    ranges = simulate_scans(grid, node_poses, cfg.lidar, cfg.unknown)
    timings["raycast_s"] = time.perf_counter() - t1
    say(f"simulated {len(node_poses)} scans x {cfg.lidar.num_beams} beams "
        f"({timings['raycast_s']:.2f} s, JIT included)")

    t1 = time.perf_counter()
    bar = None
    if show_bars:
        from tqdm import tqdm

        bar = tqdm(total=int(sum(min(2 * cfg.num_range_data, len(node_poses)) for _ in [0])),
                   desc="submaps", unit="scan", leave=False)
    submaps, members = build_submaps(node_poses, ranges, node_traj, cfg,
                                     progress=bar.update if bar else None)
    if bar:
        bar.close()
    timings["submaps_s"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    cons = build_constraints(submaps, members, node_poses, ranges, node_traj, cfg)
    timings["constraints_s"] = time.perf_counter() - t1

    t1 = time.perf_counter()
    target = _free_to_cover(grid, regions)
    seen = seen_cells(grid, node_poses, ranges, cfg.lidar)
    covered = float((seen & target).sum() / max(1, target.sum()))
    timings["coverage_s"] = time.perf_counter() - t1
    timings["total_s"] = time.perf_counter() - t

    meta = {
        "map": {"resolution": grid.resolution, "origin": list(map(float, grid.origin)),
                "shape": list(grid.shape)},
        "regions": regions.message,
        "leaked": bool(regions.leaked),
        "coverage": covered,
        "free_cells_to_cover": int(target.sum()),
        "config": cfg.to_dict(),
        "timings": timings,
    }
    meta.update(source or {})
    return PoseGraphMap(
        lidar=cfg.lidar, node_poses=node_poses, node_ranges=ranges, node_stamps=node_stamps,
        node_trajectory=node_traj, submaps=tuple(submaps), path=path,
        path_trajectory=np.concatenate(path_traj), source=meta, start_time=cfg.start_time,
        **cons,
    )
