"""Occupancy grid maps from scans whose poses are known (the usual way to get a reference
map of a real log): :func:`map_from_scans`."""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import se2
from ..errors import ParameterError
from ..maps.grid import OccupancyGrid
from ..sim.sequence import Sequence, interp_poses, read_tum
from .defaults import DEFAULT_MAX_RANGE, P_HIT, P_MISS
from .kernel import beam_counts, occupancy_from_counts

POSE_SOURCES = ("log", "odometry")


@dataclass(frozen=True)
class ScanMap:
    """What :func:`map_from_scans` built.

    Attributes:
        grid: the occupancy grid (ROS values 100 / 0 / -1).
        hits, misses: (H, W) int32 counts of beams ending in / passing through each cell.
        scan_indices: (N,) the scans of the sequence that went into the map.
        laser_poses: (N, 3) their laser poses in the map frame.
        max_range: metres no-return beams were traced free.
        poses: where the poses came from ("log", "odometry", a TUM file, "array").
    """

    grid: OccupancyGrid
    hits: np.ndarray
    misses: np.ndarray
    scan_indices: np.ndarray
    laser_poses: np.ndarray
    max_range: float
    poses: str


def _base_poses(seq: Sequence, poses: Any) -> tuple[np.ndarray, str]:
    """(S, 3) base poses at the scan stamps and a label of their source."""
    if isinstance(poses, str) and poses in POSE_SOURCES:
        if poses == "log":
            if not seq.has_groundtruth:
                raise ParameterError(f"sequence {seq.name!r} has no reference poses (ground "
                                     "truth); use poses='odometry' or a TUM file")
            return seq.scan_groundtruth(), "log"
        return seq.scan_odometry(), "odometry"
    if isinstance(poses, (str, os.PathLike)):
        path = Path(poses)
        stamps, values = read_tum(path)
        if len(stamps) == 0:
            raise ParameterError(f"{path}: the trajectory holds no pose")
        rel = seq.scan_stamps
        # Relative stamps (this package's TUM files) or absolute (Unix time) ones.
        for offset in (0.0, seq.start_time):
            want = rel + offset
            if stamps[0] <= want[0] + 1e-6 and stamps[-1] >= want[-1] - 1e-6:
                return interp_poses(stamps, values, want), str(path)
        raise ParameterError(
            f"{path}: its stamps {stamps[0]:.3f}..{stamps[-1]:.3f} s do not cover the scans "
            f"({rel[0]:.3f}..{rel[-1]:.3f} s since the start, or "
            f"{rel[0] + seq.start_time:.3f}..{rel[-1] + seq.start_time:.3f} Unix s)")
    arr = np.asarray(poses, np.float64)
    if arr.shape != (seq.num_scans, 3) or not np.isfinite(arr).all():
        raise ParameterError(f"poses must be 'log', 'odometry', a TUM file or a finite "
                             f"({seq.num_scans}, 3) array, got {type(poses).__name__} "
                             f"{getattr(arr, 'shape', '')}")
    return arr, "array"


def _select(seq: Sequence, time_range: tuple[float, float] | None,
            max_scans: int | None) -> np.ndarray:
    idx = np.arange(seq.num_scans)
    if time_range is not None:
        lo, hi = (float(v) for v in time_range)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ParameterError(f"time_range must be two finite numbers START < END (seconds "
                                 f"since the sequence's start), got {time_range!r}")
        idx = idx[(seq.scan_stamps >= lo) & (seq.scan_stamps <= hi)]
        if len(idx) == 0:
            raise ParameterError(
                f"time_range {lo:g}..{hi:g} s holds no scan (the scans run "
                f"{seq.scan_stamps[0]:.2f}..{seq.scan_stamps[-1]:.2f} s)")
    if max_scans is not None:
        if isinstance(max_scans, bool) or int(max_scans) != max_scans or max_scans < 1:
            raise ParameterError(f"max_scans must be a whole number >= 1, got {max_scans!r}")
        idx = idx[: int(max_scans)]
    return idx


def map_from_scans(
    sequence: Sequence,
    poses: Any = "log",
    resolution: float = 0.05,
    *,
    max_range: float | None = None,
    time_range: tuple[float, float] | None = None,
    max_scans: int | None = None,
    p_hit: float = P_HIT,
    p_miss: float = P_MISS,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.196,
    min_observations: int = 1,
    margin: float = 1.0,
    progress: Callable[[int, int], None] | None = None,
) -> ScanMap:
    """An occupancy grid map from the scans of ``sequence`` at known poses.

    Every beam is traced through the grid (:mod:`.kernel`): the cells it passes are seen
    free, the cell of its end point occupied; a beam without a return (or longer than
    ``max_range``) is free up to ``max_range`` and occupies nothing.  The counts become
    log-odds (:func:`~.kernel.occupancy_from_counts`) and ROS occupancy values.

    Args:
        sequence: the scans (a :class:`~ogm2pgbm_jax.sim.Sequence`, e.g. a loaded log).
        poses: the base poses: ``"log"`` (the log's reference poses, its ground truth),
            ``"odometry"``, the path of a TUM trajectory (relative or Unix stamps; it must
            cover the scans) or an (S, 3) array, one pose per scan.
        resolution: metres per cell (> 0).
        max_range: metres a no-return beam is traced free; default: the scanner's maximum
            range, at most :data:`DEFAULT_MAX_RANGE`.
        time_range: ``(start, end)`` seconds since the sequence's start: map from those
            scans only (so one part of a log builds the map and another is localized).
        max_scans: stop after this many scans (of the time range).
        p_hit, p_miss, occupied_thresh, free_thresh, min_observations: the occupancy model.
        margin: metres of unknown border around everything seen.
        progress: ``callable(done_beams, total_beams)``.

    Returns:
        A :class:`ScanMap` (``.grid`` is the :class:`~ogm2pgbm_jax.maps.OccupancyGrid`).
    """
    if not isinstance(sequence, Sequence):
        raise ParameterError(f"map_from_scans needs a Sequence, got {type(sequence).__name__}")
    if isinstance(resolution, bool) or not isinstance(resolution, (int, float, np.number)) \
            or not (resolution > 0 and math.isfinite(resolution)):
        raise ParameterError(f"resolution must be a number > 0 m, got {resolution!r}")
    if max_range is None:
        max_range = min(float(sequence.lidar.range_max), DEFAULT_MAX_RANGE)
    if not (max_range > 0 and math.isfinite(max_range)):
        raise ParameterError(f"max_range must be a finite number > 0 m, got {max_range!r}")
    if not (margin >= 0 and math.isfinite(margin)):
        raise ParameterError(f"margin must be >= 0 m, got {margin!r}")
    base, source = _base_poses(sequence, poses)
    idx = _select(sequence, time_range, max_scans)
    laser = np.asarray(se2.compose(base[idx], sequence.T_base_laser), np.float64)
    ranges = sequence.ranges[idx].astype(np.float64)
    angles = sequence.lidar.angles
    # Extent: every laser position and every traced beam's end (clipped to max_range).
    reach = np.where(np.isfinite(ranges) & (ranges <= max_range), ranges, max_range)
    heading = laser[:, 2:3] + angles[None, :]
    ex = laser[:, 0:1] + reach * np.cos(heading)
    ey = laser[:, 1:2] + reach * np.sin(heading)
    lo = np.minimum([ex.min(), ey.min()], laser[:, :2].min(axis=0)) - margin
    hi = np.maximum([ex.max(), ey.max()], laser[:, :2].max(axis=0)) + margin
    origin = np.floor(lo / resolution) * resolution
    w = int(math.ceil((hi[0] - origin[0]) / resolution))
    h = int(math.ceil((hi[1] - origin[1]) / resolution))
    if h * w > 200_000_000:
        raise ParameterError(f"the map would be {w} x {h} cells; use a coarser resolution or a "
                             "smaller max_range")
    hits, misses = beam_counts(laser, angles, ranges, origin=(origin[0], origin[1]),
                               resolution=float(resolution), shape=(h, w),
                               max_range=float(max_range), progress=progress)
    data = occupancy_from_counts(hits, misses, p_hit=p_hit, p_miss=p_miss,
                                 occupied_thresh=occupied_thresh, free_thresh=free_thresh,
                                 min_observations=min_observations)
    # Crop to what was seen (free or occupied), plus the margin.
    known = np.flatnonzero((data >= 0).any(axis=1)), np.flatnonzero((data >= 0).any(axis=0))
    if len(known[0]):
        pad = int(math.ceil(margin / resolution))
        r0, r1 = max(known[0][0] - pad, 0), min(known[0][-1] + pad + 1, h)
        c0, c1 = max(known[1][0] - pad, 0), min(known[1][-1] + pad + 1, w)
        data, hits, misses = (a[r0:r1, c0:c1] for a in (data, hits, misses))
        origin = origin + np.array([c0, r0]) * resolution
    grid = OccupancyGrid(data, float(resolution), (float(origin[0]), float(origin[1]), 0.0))
    return ScanMap(grid, hits, misses, idx, laser, float(max_range), source)


def endpoint_alignment(grid: OccupancyGrid, sequence: Sequence, laser_poses: np.ndarray,
                       scan_indices: np.ndarray, tolerance: float | None = None) -> float:
    """Share of the scans' end points (beams with a return) within ``tolerance`` metres
    (default: 2 cells) of an occupied cell of ``grid``: 1.0 when the walls line up with
    the scans, lower where the map or the poses are off."""
    import cv2

    tol = 2.0 * grid.resolution if tolerance is None else float(tolerance)
    occ = grid.occupied
    if not occ.any():
        return 0.0
    dist = cv2.distanceTransform((~occ).astype(np.uint8), cv2.DIST_L2, 5) * grid.resolution
    r = sequence.ranges[scan_indices].astype(np.float64)
    ok = np.isfinite(r)
    heading = laser_poses[:, 2:3] + sequence.lidar.angles[None, :]
    x = (laser_poses[:, 0:1] + r * np.cos(heading))[ok]
    y = (laser_poses[:, 1:2] + r * np.sin(heading))[ok]
    col = np.floor((x - grid.origin[0]) / grid.resolution).astype(np.int64)
    row = np.floor((y - grid.origin[1]) / grid.resolution).astype(np.int64)
    inside = (row >= 0) & (row < grid.height) & (col >= 0) & (col < grid.width)
    near = np.zeros(len(x), bool)
    near[inside] = dist[row[inside], col[inside]] <= tol
    return float(near.mean()) if len(near) else 0.0
