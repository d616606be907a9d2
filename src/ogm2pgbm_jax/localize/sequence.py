"""What every localizer reads from a sequence: scans, odometry and ground truth at the scans.

Sequences are duck-typed.  :func:`sequence_arrays` reads, in this order of preference:

* ``scan_stamps`` (T,) seconds and ``ranges`` (T, B) metres (``inf`` / NaN = no reading),
  ``lidar`` (a :class:`~ogm2pgbm_jax.LidarSpec` with ``num_beams == B``);
* odometry ``T_odom_base`` at the scans: ``scan_odometry()``, or an attribute
  ``scan_odom`` / ``odom_at_scans`` (T, 3), or ``odom_stamps`` (M,) + ``odom_poses`` (M, 3)
  interpolated at the scan stamps;
* ground truth ``T_map_base`` at the scans (optional): ``scan_groundtruth()`` (when
  ``has_groundtruth``), or ``gt_at_scans`` / ``ground_truth`` (T, 3), or ``gt_stamps`` +
  ``gt_poses``;
* ``T_base_laser`` (3,) (default identity) and ``name``.

That is the simulator's :class:`~ogm2pgbm_jax.sim.sequence.Sequence`.  Plain arrays go to
:func:`~ogm2pgbm_jax.filters.run_filter_arrays`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from .. import se2
from ..errors import ParameterError
from ..sensors.lidar import LidarSpec


@dataclasses.dataclass(frozen=True)
class SequenceArrays:
    """What the runner needs from a sequence (numpy; see the module docstring)."""

    stamps: np.ndarray        # (T,) seconds
    ranges: np.ndarray        # (T, B) float32 metres
    odom: np.ndarray          # (T, 3) T_odom_base at the scans
    ground_truth: np.ndarray | None  # (T, 3) T_map_base at the scans
    lidar: LidarSpec
    T_base_laser: np.ndarray  # (3,)
    name: str = "sequence"


def _interp(stamps, poses, query):
    stamps = np.asarray(stamps, np.float64)
    poses = np.asarray(poses, np.float64).reshape(-1, 3)
    yaw = np.unwrap(poses[:, 2])
    out = np.stack([np.interp(query, stamps, poses[:, 0]), np.interp(query, stamps, poses[:, 1]),
                    np.interp(query, stamps, yaw)], -1)
    out[:, 2] = se2.wrap_angle(out[:, 2])
    return out


def _poses(value, n, what, name):
    arr = np.asarray(value, np.float64)
    if arr.shape != (n, 3) or not np.isfinite(arr).all():
        raise ParameterError(f"sequence {name!r}: {what} must be finite with shape ({n}, 3), "
                             f"got {arr.shape}")
    return arr


def sequence_arrays(sequence: Any) -> SequenceArrays:
    """Extract scans, odometry and ground truth at the scan stamps (see the module docstring).

    Raises:
        ParameterError: missing scans or odometry, a scan whose beam count differs from the
            LiDAR spec, or malformed arrays.
    """
    if isinstance(sequence, SequenceArrays):
        return sequence
    name = str(getattr(sequence, "name", "sequence"))
    lidar = getattr(sequence, "lidar", None)
    if not isinstance(lidar, LidarSpec):
        raise ParameterError(f"sequence {name!r} has no lidar spec (a LidarSpec attribute 'lidar')")
    if not hasattr(sequence, "ranges") or not hasattr(sequence, "scan_stamps"):
        raise ParameterError(f"sequence {name!r} has no scans ('scan_stamps' and 'ranges')")
    ranges = np.asarray(sequence.ranges, np.float32)
    stamps = np.asarray(sequence.scan_stamps, np.float64).reshape(-1)
    if ranges.ndim != 2 or ranges.shape[0] != stamps.shape[0] or ranges.shape[0] == 0:
        raise ParameterError(f"sequence {name!r}: ranges must be (T, B) with one row per scan "
                             f"stamp, got {ranges.shape} for {stamps.shape[0]} stamps")
    if ranges.shape[1] != lidar.num_beams:
        raise ParameterError(f"sequence {name!r}: scans have {ranges.shape[1]} beams but the "
                             f"lidar spec has {lidar.num_beams}")
    t = ranges.shape[0]
    # Odometry at the scans.
    odom = None
    if callable(getattr(sequence, "scan_odometry", None)) and \
            len(np.asarray(getattr(sequence, "odom_stamps", [0]))) > 0:
        odom = sequence.scan_odometry()
    for attr in ("scan_odom", "odom_at_scans"):
        if odom is None and getattr(sequence, attr, None) is not None:
            odom = getattr(sequence, attr)
    if odom is None and getattr(sequence, "odom_stamps", None) is not None \
            and len(np.asarray(sequence.odom_stamps)) > 0:
        odom = _interp(sequence.odom_stamps, sequence.odom_poses, stamps)
    if odom is None:
        raise ParameterError(f"sequence {name!r} has no odometry: the filters need T_odom_base "
                             "at the scans")
    odom = _poses(odom, t, "odometry", name)
    # Ground truth (optional).
    gt = None
    if callable(getattr(sequence, "scan_groundtruth", None)) and \
            bool(getattr(sequence, "has_groundtruth", True)):
        gt = sequence.scan_groundtruth()
    for attr in ("gt_at_scans", "ground_truth"):
        if gt is None and getattr(sequence, attr, None) is not None:
            gt = getattr(sequence, attr)
    if gt is None and getattr(sequence, "gt_stamps", None) is not None \
            and len(np.asarray(sequence.gt_stamps)) > 0:
        gt = _interp(sequence.gt_stamps, sequence.gt_poses, stamps)
    if gt is not None:
        gt = _poses(gt, t, "ground truth", name)
    tbl = np.asarray(getattr(sequence, "T_base_laser", np.zeros(3)), np.float64).reshape(-1)
    if tbl.shape != (3,) or not np.isfinite(tbl).all():
        raise ParameterError(f"sequence {name!r}: T_base_laser must be three finite numbers")
    return SequenceArrays(stamps, ranges, odom, gt, lidar, tbl, name)
