"""ROS bags of a pose-graph map's simulated recording, for SLAM Toolbox or Cartographer.

:func:`write_bag` replays the nodes of a :class:`~ogm2pgbm_jax.pgbm.model.PoseGraphMap` as
the sensor data a robot would have recorded, one message of each kind per node:

* ``/scan`` ``sensor_msgs/LaserScan`` in frame ``laser``: the node's ranges (float32), with
  every no-return beam (``>= range_max``) written as ``+inf`` (REP 117); ``angle_min``,
  ``angle_increment``, ``angle_max``, ``range_min``, ``range_max`` and ``scan_time`` from the
  :class:`~ogm2pgbm_jax.sensors.lidar.LidarSpec`.  ``time_increment`` is 0: a simulated scan
  is taken at one pose, so there is no motion to de-skew (Cartographer and SLAM Toolbox
  would otherwise "unwarp" points that need none).  No intensities.
* ``/odom`` ``nav_msgs/Odometry``: the pose of ``base_link`` in ``odom``.  The simulated
  odometry is noise-free, so ``odom`` coincides with the map frame and the pose is the node
  pose; the robot base is the sensor (the laser sits at the robot centre).  The covariances
  are a small diagonal (:data:`POSE_VARIANCE`, :data:`TWIST_VARIANCE`); the twist, in
  ``base_link``, is the finite difference to the previous node of the same trajectory
  (zero at a trajectory's first node).
* ``/tf`` ``tf2_msgs/TFMessage``: ``odom -> base_link``, equal to the odometry.
* ``/tf_static`` ``tf2_msgs/TFMessage``: ``base_link -> laser`` (identity), once, at the
  first stamp; latched (ROS 1 connection header ``latching=1``; ROS 2 QoS
  ``transient_local``, depth 1), so a node started late still gets it.

Every header stamp and bag time of node ``i`` is ``start_time + node_stamps[i]``, to the
nanosecond (the integer seconds of ``start_time`` are kept apart so the float64 sum loses
nothing).  The stamps must increase strictly over the written nodes (a :class:`ParameterError`
otherwise): several trajectories are written one after the other in node order, so their
stamps must not restart, and the robot "jumps" from the end of one trajectory to the start of
the next.  SLAM front ends see that jump in the odometry; pass ``trajectory=`` to write one
trajectory per bag instead.

Formats (``format=None`` picks by the name of ``path``):

* ``"ros1"`` (``*.bag``): a ROS 1 bag v2.0, uncompressed, written with
  :class:`rosbags.rosbag1.Writer` and the ROS 1 Noetic type store (to which
  ``tf2_msgs/TFMessage``, missing there, is added from its message definition; its MD5 is
  ROS's own, ``94810edd...``).
* ``"mcap"`` (``*.mcap`` or a name without suffix): a ROS 2 bag directory with MCAP storage,
  written with :class:`rosbags.rosbag2.Writer` and the ROS 2 Humble type store, metadata
  version 8 (QoS profiles as a YAML string, which Humble reads; Iron, Jazzy and newer read it
  too).  ``path`` is the directory; it holds ``metadata.yaml`` and ``<stem>.mcap`` (``stem``:
  the directory name without ``.mcap``), which is also a self-contained MCAP file for
  Foxglove and other MCAP tools.

Output is atomic: the bag is written into a temporary directory beside ``path`` and renamed
onto it when complete, so a failure leaves nothing half-written and an existing bag at
``path`` stays as it was until the new one is complete (a ROS 2 bag directory is replaced by
two renames: the old one aside, the new one in).  Only an existing file (ROS 1) or a ROS 2 bag
directory / empty directory (MCAP) is replaced; anything else at ``path`` is refused.  Both
formats are byte-for-byte reproducible: rosbags writes no wall-clock time.

:func:`read_bag_scans` reads such a bag back (any ROS 1 bag or ROS 2 bag with these
message types), to check a file.  The formats, type stores, atomic writing and reading are
:mod:`ogm2pgbm_jax._bag`'s, shared with the sequences' bags (:mod:`ogm2pgbm_jax.sim.bagio`).
"""

from __future__ import annotations

import math
import os
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from .. import se2
from .._bag import (
    FORMATS,
    MAX_STAMP_NS,
    POSE_VARIANCE,
    TWIST_VARIANCE,
    BagSink,
    Messages,
    check_bag_target,
    open_bag,
    resolve_format,
    stamp_ns,
    write_bag_atomically,
    yaw_of,
)
from ..errors import ParameterError
from .model import PoseGraphMap


# --------------------------------------------------------------------------------------
# Stamps and selection
# --------------------------------------------------------------------------------------
def stamps_ns(pgbm: PoseGraphMap) -> np.ndarray:
    """(N,) int64 Unix nanoseconds of the nodes, ``start_time + node_stamps``.

    The integer seconds of ``start_time`` are added as integers, so the result is the exact
    sum rounded to the nanosecond (float64 alone has ~0.2 us steps near 1.6e9 s).
    """
    start = float(pgbm.start_time)
    stamps = pgbm.node_stamps
    if not math.isfinite(start):
        raise ParameterError(f"start_time must be a finite Unix time, got {pgbm.start_time!r}")
    if not np.isfinite(stamps).all():
        bad = int(np.flatnonzero(~np.isfinite(stamps))[0])
        raise ParameterError(f"node_stamps[{bad}] is not finite ({stamps[bad]!r})")
    sec = math.floor(start)
    start_ns = sec * 10**9 + round((Fraction(start) - sec) * 10**9)
    # |stamps| must stay well inside int64 nanoseconds before the rounding below.
    if len(stamps) and np.abs(stamps).max() > 2**62 / 1e9:
        raise ParameterError("node_stamps are out of range of a ROS time")
    total = start_ns + np.round(stamps * 1e9).astype(np.int64)
    if len(total) and (total.min() < 0 or total.max() > MAX_STAMP_NS):
        raise ParameterError(
            "node stamps (start_time + node_stamps) must lie between 1970 and 2038 "
            f"(Unix seconds 0 .. 2**31 - 1), got {total.min() / 1e9:.9f} .. {total.max() / 1e9:.9f}"
        )
    return total


def _select(pgbm: PoseGraphMap, trajectory: int | None) -> np.ndarray:
    """Indices of the nodes to write, checked for strictly increasing stamps."""
    if trajectory is None:
        idx = np.arange(pgbm.num_nodes)
    else:
        idx = np.flatnonzero(pgbm.node_trajectory == trajectory)
        if not len(idx):
            have = sorted(set(pgbm.node_trajectory.tolist()))
            raise ParameterError(f"no node belongs to trajectory {trajectory!r} (have {have})")
    if not len(idx):
        raise ParameterError("the pose-graph map has no nodes: nothing to record")
    return idx


def _twists(poses: np.ndarray, stamps: np.ndarray, traj: np.ndarray) -> np.ndarray:
    """(N, 3) body-frame (vx, vy, wz) from each node's predecessor in its trajectory."""
    twist = np.zeros_like(poses)
    if len(poses) > 1:
        delta = np.asarray(se2.between(poses[:-1], poses[1:]))
        dt = np.diff(stamps).astype(np.float64) / 1e9
        same = traj[1:] == traj[:-1]
        twist[1:][same] = delta[same] / dt[same, None]
    return twist


# --------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------
def _write_messages(
    writer: Any, fmt: str, pgbm: PoseGraphMap, idx: np.ndarray, stamps: np.ndarray,
    topics: dict[str, str], frames: dict[str, str],
) -> None:
    """All messages, in time order: the static TF, then per node /tf, /odom, /scan."""
    m = Messages(fmt)
    sink = BagSink(writer, fmt, m.store)
    c_static = sink.connection("/tf_static", "tf2_msgs/msg/TFMessage", latched=True, depth=1)
    c_tf = sink.connection("/tf", "tf2_msgs/msg/TFMessage", latched=False, depth=100)
    c_odom = sink.connection(topics["odom"], "nav_msgs/msg/Odometry", latched=False, depth=10)
    c_scan = sink.connection(topics["scan"], "sensor_msgs/msg/LaserScan", latched=False, depth=10)

    lidar = pgbm.lidar
    poses = pgbm.node_poses[idx]
    twists = _twists(poses, stamps, pgbm.node_trajectory[idx])
    ranges = pgbm.node_ranges[idx].astype(np.float32, copy=True)
    ranges[ranges >= np.float32(lidar.range_max)] = np.inf  # REP 117: no return

    laser_static = m.transform(m.header(int(stamps[0]), frames["base"]), frames["laser"],
                               np.zeros(3))
    writer.write(c_static, int(stamps[0]), m.serialize(m.tf(laser_static)))
    for k in range(len(idx)):
        t = int(stamps[k])
        tf = m.tf(m.transform(m.header(t, frames["odom"]), frames["base"], poses[k]))
        writer.write(c_tf, t, m.serialize(tf))
        odom = m.odometry(m.header(t, frames["odom"], k), frames["base"], poses[k], twists[k])
        writer.write(c_odom, t, m.serialize(odom))
        scan = m.scan(m.header(t, frames["laser"], k), lidar, ranges[k])
        writer.write(c_scan, t, m.serialize(scan))


def write_bag(
    pgbm: PoseGraphMap,
    path: str | os.PathLike,
    format: str | None = None,  # noqa: A002 - the name users expect
    *,
    scan_topic: str = "/scan",
    odom_topic: str = "/odom",
    laser_frame: str = "laser",
    base_frame: str = "base_link",
    odom_frame: str = "odom",
    trajectory: int | None = None,
) -> Path:
    """Write the simulated recording of ``pgbm`` as a ROS bag (see the module docstring).

    Args:
        pgbm: the pose-graph map; its ``node_*`` arrays and ``lidar`` are recorded.
        path: ``*.bag`` file (ROS 1) or ROS 2 bag directory (MCAP).
        format: ``"ros1"``, ``"mcap"`` or None (by the suffix of ``path``: ``.bag`` -> ros1,
            ``.mcap`` or none -> mcap).
        scan_topic, odom_topic: topic names of the LaserScan and Odometry messages.
        laser_frame, base_frame, odom_frame: TF frame ids.
        trajectory: write only the nodes of this trajectory id (default: all, in node order).

    Returns:
        ``path`` as a :class:`Path`.

    Raises:
        ParameterError: bad format / name, no nodes, stamps not strictly increasing or out
            of range of a ROS time, something else than a bag at ``path``, or ``path`` not
            writable (the message names the path).
    """
    if not isinstance(pgbm, PoseGraphMap):
        raise ParameterError(f"write_bag: expected a PoseGraphMap, got {type(pgbm).__name__}")
    path = Path(path)
    if not path.name or path.name in (".", ".."):
        raise ParameterError(f"{path}: not a bag name")
    fmt = resolve_format(path, format)
    for what, name in (("scan_topic", scan_topic), ("odom_topic", odom_topic)):
        if not isinstance(name, str) or not name.startswith("/") or name in ("/tf", "/tf_static"):
            raise ParameterError(f"{what} must be an absolute topic name other than /tf, "
                                 f"/tf_static, got {name!r}")
    if scan_topic == odom_topic:
        raise ParameterError(f"scan_topic and odom_topic must differ, both are {scan_topic!r}")
    frames = {"laser": laser_frame, "base": base_frame, "odom": odom_frame}
    for what, name in frames.items():
        if not isinstance(name, str) or not name or name.startswith("/"):
            raise ParameterError(f"{what}_frame must be a non-empty frame id without a leading "
                                 f"'/' (tf2), got {name!r}")
    if len(set(frames.values())) != 3:
        raise ParameterError(f"the laser, base and odom frames must differ, got {frames}")

    idx = _select(pgbm, trajectory)
    stamps = stamps_ns(pgbm)[idx]
    steps = np.diff(stamps)
    if (steps <= 0).any():
        k = int(np.flatnonzero(steps <= 0)[0])
        a, b = int(idx[k]), int(idx[k + 1])
        raise ParameterError(
            f"node stamps must increase strictly in node order: node {b} (trajectory "
            f"{pgbm.node_trajectory[b]}) at {float(pgbm.node_stamps[b])!r} s does not come after "
            f"node {a} (trajectory {pgbm.node_trajectory[a]}) at {float(pgbm.node_stamps[a])!r} s"
        )
    check_bag_target(path, fmt)

    return write_bag_atomically(
        path, fmt, lambda writer: _write_messages(writer, fmt, pgbm, idx, stamps,
                                                  {"scan": scan_topic, "odom": odom_topic}, frames))


# --------------------------------------------------------------------------------------
# Reading back
# --------------------------------------------------------------------------------------
def _pose_of(position: Any, orientation: Any) -> tuple[float, float, float]:
    return (float(position.x), float(position.y), yaw_of(orientation))


def read_bag_scans(
    path: str | os.PathLike, *, scan_topic: str = "/scan", odom_topic: str = "/odom"
) -> dict[str, Any]:
    """Read the scans, odometry and TF of a bag (ROS 1 ``*.bag`` or ROS 2 directory).

    Returns a dict of numpy arrays, in bag order:

    * ``topics``: ``{topic: (msgtype, message count)}`` of every topic;
    * ``scan_stamps`` (int64 ns, header stamps), ``scan_times`` (int64 ns, bag times),
      ``scan_frames`` (list of str), ``ranges`` (S, B) float32, and ``scan_info``: the
      first scan's ``angle_min``, ``angle_max``, ``angle_increment``, ``time_increment``,
      ``scan_time``, ``range_min``, ``range_max`` (floats);
    * ``odom_stamps`` (int64 ns), ``odom_poses`` (M, 3) x, y, yaw, ``odom_twists`` (M, 3)
      vx, vy, wz, ``odom_frames`` (list of (frame_id, child_frame_id));
    * ``tf``: list of (stamp ns, parent, child, (x, y, yaw)) from ``/tf``;
      ``tf_static``: the same from ``/tf_static`` with the full ``(x, y, z)`` translation
      and ``(qx, qy, qz, qw)`` rotation instead of the planar pose.

    Raises:
        ParameterError: ``path`` missing or not a readable bag (the message names it).
    """
    scans: list[Any] = []
    scan_times: list[int] = []
    odoms: list[Any] = []
    tf: list[tuple] = []
    tf_static: list[tuple] = []
    with open_bag(path) as bag:
        topics = bag.topics
        for topic, t, msg in bag.messages((scan_topic, odom_topic, "/tf", "/tf_static")):
            if topic == scan_topic:
                scans.append(msg)
                scan_times.append(t)
            elif topic == odom_topic:
                odoms.append(msg)
            else:
                for tr in msg.transforms:
                    r, q = tr.transform.translation, tr.transform.rotation
                    if topic == "/tf":
                        tf.append((stamp_ns(tr.header), tr.header.frame_id, tr.child_frame_id,
                                   _pose_of(r, q)))
                    else:
                        tf_static.append((stamp_ns(tr.header), tr.header.frame_id,
                                          tr.child_frame_id, (r.x, r.y, r.z),
                                          (q.x, q.y, q.z, q.w)))

    info_fields = ("angle_min", "angle_max", "angle_increment", "time_increment", "scan_time",
                   "range_min", "range_max")
    beams = {len(s.ranges) for s in scans}
    return {
        "topics": topics,
        "scan_stamps": np.array([stamp_ns(s.header) for s in scans], np.int64),
        "scan_times": np.array(scan_times, np.int64),
        "scan_frames": [s.header.frame_id for s in scans],
        "ranges": (np.stack([np.asarray(s.ranges, np.float32) for s in scans])
                   if len(beams) == 1 else [np.asarray(s.ranges, np.float32) for s in scans]),
        "scan_info": {f: float(getattr(scans[0], f)) for f in info_fields} if scans else {},
        "odom_stamps": np.array([stamp_ns(o.header) for o in odoms], np.int64),
        "odom_poses": np.array([_pose_of(o.pose.pose.position, o.pose.pose.orientation)
                                for o in odoms], np.float64).reshape(-1, 3),
        "odom_twists": np.array([(o.twist.twist.linear.x, o.twist.twist.linear.y,
                                  o.twist.twist.angular.z) for o in odoms],
                                np.float64).reshape(-1, 3),
        "odom_frames": [(o.header.frame_id, o.child_frame_id) for o in odoms],
        "tf": tf,
        "tf_static": tf_static,
    }


__all__ = ["FORMATS", "POSE_VARIANCE", "TWIST_VARIANCE", "BagSink", "Messages",
           "check_bag_target", "read_bag_scans", "resolve_format", "stamps_ns", "write_bag",
           "write_bag_atomically"]
