"""Small synthetic sequences for tests, examples and benchmarks of the filters.

A robot follows a polyline of waypoints at constant speed, turning on the spot at each
waypoint (holonomic, heading along the path); scans are ray cast in the map at the true
laser pose with Gaussian range noise (``inf`` where nothing is within range); odometry
integrates the true base-frame increments with multiplicative noise, so it drifts.  A
*kidnapping* carries the robot, at ``kidnap_time``, to where the route would have taken it at
``kidnap_to_time`` (a later time); it continues from there and its odometry notices
nothing (the increment across the jump is zero).  No humans, no furniture, no dropouts:
the simulator (:mod:`ogm2pgbm_jax.sim`) does the real thing.  The result has the
attributes :func:`~.runner.sequence_arrays` reads.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import numpy as np

from .. import se2
from ..errors import ParameterError
from ..maps.grid import OccupancyGrid
from ..sensors.lidar import LidarSpec
from ..sensors.raycast import cast_rays, ray_cast_map

# Through the corridor and two rooms of the built-in office map (clear of its columns).
BUILTIN_ROUTE = np.array([
    [2.0, 9.4], [14.45, 9.4], [14.45, 13.5], [14.45, 9.4], [20.95, 9.4], [20.95, 6.4],
    [20.95, 9.4], [27.0, 9.4], [27.0, 8.2], [11.95, 8.2], [11.95, 4.5], [11.95, 8.2],
    [3.45, 8.2], [3.45, 5.0],
])


_CAST = jax.jit(cast_rays, static_argnames=("max_range",))


@dataclasses.dataclass(frozen=True)
class SyntheticSequence:
    """Scans, odometry and ground truth on the scan stamps (numpy)."""

    lidar: LidarSpec
    scan_stamps: np.ndarray
    ranges: np.ndarray
    odom_stamps: np.ndarray
    odom_poses: np.ndarray
    gt_stamps: np.ndarray
    gt_poses: np.ndarray
    T_base_laser: np.ndarray
    name: str = "synthetic"

    @property
    def has_groundtruth(self) -> bool:
        return len(self.gt_stamps) > 0

    @property
    def num_scans(self) -> int:
        return int(self.ranges.shape[0])


def route_poses(waypoints: Any, speed: float = 1.0, turn_rate: float = 1.5,
                rate: float = 10.0, duration: float | None = None) -> np.ndarray:
    """(T, 3) poses along ``waypoints`` (K, 2) at ``rate`` Hz: translate at ``speed`` m/s
    along each segment, turn on the spot at ``turn_rate`` rad/s between them; the route is
    repeated back and forth until ``duration`` seconds (default: once)."""
    wp = np.asarray(waypoints, np.float64)
    if wp.ndim != 2 or wp.shape[1] != 2 or len(wp) < 2:
        raise ParameterError(f"waypoints must be (K >= 2, 2), got {wp.shape}")
    if not (speed > 0 and turn_rate > 0 and rate > 0):
        raise ParameterError("speed, turn_rate and rate must be > 0")
    # Key poses with their times, then linear interpolation (yaw unwrapped).
    times, poses = [0.0], []
    yaw = math.atan2(wp[1, 1] - wp[0, 1], wp[1, 0] - wp[0, 0])
    poses.append([wp[0, 0], wp[0, 1], yaw])
    legs = [wp] if duration is None else [wp, wp[::-1]]
    t_total, k = 0.0, 0
    while True:
        path = legs[k % len(legs)]
        for a, b in zip(path[:-1], path[1:]):
            new_yaw = math.atan2(b[1] - a[1], b[0] - a[0])
            turn = (new_yaw - yaw + math.pi) % (2 * math.pi) - math.pi
            if abs(turn) > 1e-9:
                t_total += abs(turn) / turn_rate
                yaw += turn
                times.append(t_total)
                poses.append([a[0], a[1], yaw])
            t_total += float(np.hypot(*(b - a))) / speed
            times.append(t_total)
            poses.append([b[0], b[1], yaw])
        k += 1
        if duration is None or t_total >= duration:
            break
    times, poses = np.asarray(times), np.asarray(poses)
    end = t_total if duration is None else duration
    t = np.arange(0.0, end + 1e-9, 1.0 / rate)
    out = np.stack([np.interp(t, times, poses[:, i]) for i in range(3)], -1)
    out[:, 2] = se2.wrap_angle(out[:, 2])
    return out


def synthetic_sequence(
    grid: OccupancyGrid, lidar: LidarSpec, waypoints: Any = BUILTIN_ROUTE, *, seed: int = 0,
    rate: float = 10.0, speed: float = 1.0, duration: float | None = None,
    range_noise: float = 0.01, odom_noise: tuple[float, float] = (0.02, 0.02),
    T_base_laser: Any = (0.0, 0.0, 0.0), kidnap_time: float | None = None,
    kidnap_to_time: float | None = None, name: str = "synthetic",
) -> SyntheticSequence:
    """A sequence along ``waypoints`` in ``grid`` (see the module docstring).

    Args:
        grid, lidar: map and scanner.
        seed: numpy seed of the noise.
        rate: scan (= odometry, ground-truth) rate in Hz.
        speed: m/s; duration: seconds (default: the route once).
        range_noise: standard deviation of the ranges (m).
        odom_noise: (translation, rotation) relative standard deviation of each odometry
            increment.
        T_base_laser: laser pose on the base.
        kidnap_time, kidnap_to_time: seconds of the route (see the module docstring); the
            sequence is then shorter by their difference.
    """
    rng = np.random.default_rng(seed)
    truth = route_poses(waypoints, speed=speed, rate=rate, duration=duration)
    jump = None
    if kidnap_time is not None:
        if kidnap_to_time is None or not 0 < kidnap_time < kidnap_to_time:
            raise ParameterError("kidnapping needs 0 < kidnap_time < kidnap_to_time")
        k, j = int(round(kidnap_time * rate)), int(round(kidnap_to_time * rate))
        if j >= len(truth):
            raise ParameterError(f"kidnap_to_time {kidnap_to_time} s is past the route's end")
        truth = np.concatenate([truth[:k], truth[j:]])
        jump = k
    stamps = np.arange(len(truth)) / rate
    inc = np.asarray(se2.between(truth[:-1], truth[1:]))
    if jump is not None:
        inc[jump - 1] = 0.0  # carried: the wheels do not turn
    noisy = inc * (1 + rng.normal(0, 1, inc.shape) * np.array([odom_noise[0], odom_noise[0],
                                                                 odom_noise[1]]))
    odom = np.zeros_like(truth)
    for i, d in enumerate(noisy):  # plain float math: se2 on scalars is slower
        c, s = math.cos(odom[i, 2]), math.sin(odom[i, 2])
        odom[i + 1] = (odom[i, 0] + c * d[0] - s * d[1], odom[i, 1] + s * d[0] + c * d[1],
                       math.remainder(odom[i, 2] + d[2], 2 * math.pi))
    gt = truth
    tbl = np.asarray(T_base_laser, np.float64)
    laser = np.asarray(se2.compose(gt, tbl))
    rcm = ray_cast_map(grid)
    ranges = np.asarray(_CAST(rcm, laser.astype(np.float32), lidar.angles.astype(np.float32),
                             float(lidar.range_max)), np.float32)
    ranges = ranges + rng.normal(0, range_noise, ranges.shape).astype(np.float32)
    ranges = np.where(ranges >= lidar.range_max, np.inf, np.maximum(ranges, 0.0)).astype(np.float32)
    return SyntheticSequence(lidar, stamps, ranges, stamps.copy(), odom, stamps.copy(), gt,
                             tbl, name)


def kidnapped_sequence(sequence: Any, t_kidnap: float, distance: float = 5.0):
    """``sequence`` (any :func:`~.runner.sequence_arrays` input) with the robot carried
    ``distance`` metres at ``t_kidnap`` seconds: from the first scan at or after
    ``t_kidnap`` on, the scans and the ground truth are those of the first later moment of
    the run at least ``distance`` from there; the odometry continues smoothly (it does not
    notice).  Stamps stay evenly spaced.

    Returns:
        ``(sequence_arrays, k, jump_m)``: the new sequence, the index of the first scan
        after the kidnapping and the distance jumped.
    """
    from ..localize.sequence import SequenceArrays, sequence_arrays

    arr = sequence_arrays(sequence)
    if arr.ground_truth is None:
        raise ParameterError(f"sequence {arr.name!r} has no ground truth to kidnap along")
    k = int(np.searchsorted(arr.stamps, t_kidnap))
    if not 0 < k < len(arr.stamps):
        raise ParameterError(f"kidnap time {t_kidnap} s is outside the sequence")
    # Measured from the last pose before the jump.
    d = np.linalg.norm(arr.ground_truth[:, :2] - arr.ground_truth[k - 1, :2], axis=1)
    later = np.flatnonzero((d >= distance) & (np.arange(len(d)) > k))
    if not len(later):
        raise ParameterError(f"the run never gets {distance} m away from where it is at "
                             f"{t_kidnap} s")
    j = int(later[0])
    rel = np.asarray(se2.between(arr.odom[j], arr.odom[j:]))
    odom = np.concatenate([arr.odom[:k], np.asarray(se2.compose(arr.odom[k - 1], rel))])
    gt = np.concatenate([arr.ground_truth[:k], arr.ground_truth[j:]])
    ranges = np.concatenate([arr.ranges[:k], arr.ranges[j:]])
    dt = float(np.median(np.diff(arr.stamps)))
    stamps = arr.stamps[0] + dt * np.arange(len(gt))
    out = SequenceArrays(stamps, ranges, odom, gt, arr.lidar, arr.T_base_laser,
                         f"{arr.name}-kidnapped")
    return out, k, float(np.linalg.norm(gt[k, :2] - gt[k - 1, :2]))
