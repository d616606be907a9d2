"""Sequences as ROS bags: export to ROS 1 ``.bag`` / ROS 2 MCAP, import from either.

Export (:func:`write_sequence_bag`), every message stamped ``start_time + stamp`` to the
nanosecond, in time order:

* ``/scan`` ``sensor_msgs/LaserScan`` (frame ``laser``): ranges as float32, ``inf`` = no
  return (REP 117); ``time_increment`` 0 (each simulated scan is taken at one instant);
* ``/odom`` ``nav_msgs/Odometry`` (``odom`` -> ``base_link``) and the same transform on
  ``/tf``; the twist is the base-frame velocity from the previous sample;
* ``/ground_truth`` ``nav_msgs/Odometry`` (``map`` -> ``base_link``), when the sequence has
  ground truth;
* ``/imu`` ``sensor_msgs/Imu``: the yaw rate as ``angular_velocity.z``; orientation and linear
  acceleration marked unknown (covariance[0] = -1, REP 145);
* ``/tf_static``: ``base_link`` -> ``laser`` (``T_base_laser``), latched.

Formats, atomic output, the type stores (tf2_msgs/TFMessage registered for ROS 1) and the
reader are :mod:`ogm2pgbm_jax._bag`'s, shared with the PGBM's bags
(:mod:`ogm2pgbm_jax.pgbm.rosbag`).

Import (:func:`read_sequence_bag`): any ROS 1 bag or ROS 2 bag directory with a LaserScan
topic and an Odometry topic (or, without one, the ``odom`` -> ``base_link`` transforms on
``/tf``); ground truth (an Odometry topic) and IMU (an Imu topic) are used when present.
Each topic keeps the bag's (recording) order; its header stamps are repaired like a log's
(:mod:`.repair`: exact duplicate messages dropped, stamps out of order, implausible or
repeated interpolated or spread), every repair counted in ``metadata["source"]["repairs"]``
and reported in one warning line.  ``start_time`` becomes the whole second of the earliest
stamp.  The LiDAR geometry comes from the first scan (float32 fields of the message),
``T_base_laser`` from ``/tf_static``.  Readings outside ``[range_min, range_max]``, zero,
NaN and -inf become ``inf`` (counted).
"""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from .. import se2
from ..errors import ParameterError
from .._bag import (
    MAX_STAMP_NS,
    BagSink,
    Messages,
    check_bag_target,
    open_bag,
    resolve_format,
    stamp_ns,
    write_bag_atomically,
    yaw_of,
)
from ..sensors.lidar import LidarSpec
from .repair import PLAUSIBLE_SPAN, clean_ranges, repair_stamps, warn_repairs
from .sequence import Sequence

TOPICS = {"scan": "/scan", "odom": "/odom", "groundtruth": "/ground_truth", "imu": "/imu"}
FRAMES = {"laser": "laser", "base": "base_link", "odom": "odom", "map": "map"}


def _start_ns(start_time: float) -> int:
    return round(Fraction(start_time) * 10**9)


def stamps_to_ns(seq: Sequence, stamps: np.ndarray) -> np.ndarray:
    """(N,) int64 Unix nanoseconds of sequence stamps."""
    total = _start_ns(seq.start_time) + np.round(np.asarray(stamps) * 1e9).astype(np.int64)
    if len(total) and (total.min() < 0 or total.max() > MAX_STAMP_NS):
        raise ParameterError(
            f"sequence {seq.name!r}: stamps (start_time + stamp) must lie between 1970 and 2038 "
            f"for a ROS bag, got {total.min() / 1e9:.3f} .. {total.max() / 1e9:.3f} s")
    return total


def _twists(stamps: np.ndarray, poses: np.ndarray) -> np.ndarray:
    twist = np.zeros_like(poses)
    if len(poses) > 1:
        delta = np.asarray(se2.between(poses[:-1], poses[1:]))
        twist[1:] = delta / np.diff(stamps)[:, None]
    return twist


def write_sequence_bag(
    seq: Sequence,
    path: str | os.PathLike,
    format: str | None = None,  # noqa: A002 - the name users expect
    *,
    topics: dict[str, str] | None = None,
    frames: dict[str, str] | None = None,
) -> Path:
    """Write ``seq`` as a ROS bag (module docstring).

    Args:
        seq: the sequence.
        path: ``*.bag`` (ROS 1) or a ROS 2 bag directory (``*.mcap`` or no suffix).
        format: ``"ros1"``, ``"mcap"`` or None (by the suffix).
        topics: overrides of :data:`TOPICS` (keys ``scan``, ``odom``, ``groundtruth``, ``imu``).
        frames: overrides of :data:`FRAMES` (keys ``laser``, ``base``, ``odom``, ``map``).

    Returns:
        ``path``.
    """
    if not isinstance(seq, Sequence):
        raise ParameterError(f"write_sequence_bag: expected a Sequence, got {type(seq).__name__}")
    path = Path(path)
    fmt = resolve_format(path, format)
    topics = {**TOPICS, **(topics or {})}
    frames = {**FRAMES, **(frames or {})}
    names = list(topics.values())
    for key, name in topics.items():
        if not isinstance(name, str) or not name.startswith("/") or name in ("/tf", "/tf_static"):
            raise ParameterError(f"{key} topic must be an absolute name other than /tf and "
                                 f"/tf_static, got {name!r}")
    if len(set(names)) != len(names):
        raise ParameterError(f"topic names must differ, got {topics}")
    for key, name in frames.items():
        if not isinstance(name, str) or not name or name.startswith("/"):
            raise ParameterError(f"{key} frame must be a non-empty id without a leading '/', "
                                 f"got {name!r}")
    if len(set(frames.values())) != len(frames):
        raise ParameterError(f"frame ids must differ, got {frames}")
    if seq.num_scans == 0:
        raise ParameterError(f"sequence {seq.name!r} has no scans: nothing to record")
    check_bag_target(path, fmt)

    return write_bag_atomically(path, fmt, lambda w: _write(w, fmt, seq, topics, frames))


def _write(writer: Any, fmt: str, seq: Sequence, topics: dict[str, str],
           frames: dict[str, str]) -> None:
    m = Messages(fmt)
    sink = BagSink(writer, fmt, m.store)
    Imu = m.store.types["sensor_msgs/msg/Imu"]
    c_static = sink.connection("/tf_static", "tf2_msgs/msg/TFMessage", latched=True, depth=1)
    c_tf = sink.connection("/tf", "tf2_msgs/msg/TFMessage", latched=False, depth=100)
    c_odom = sink.connection(topics["odom"], "nav_msgs/msg/Odometry", latched=False, depth=10)
    c_gt = (sink.connection(topics["groundtruth"], "nav_msgs/msg/Odometry", latched=False,
                            depth=10) if seq.has_groundtruth else None)
    c_imu = (sink.connection(topics["imu"], "sensor_msgs/msg/Imu", latched=False, depth=10)
             if len(seq.imu_stamps) else None)
    c_scan = sink.connection(topics["scan"], "sensor_msgs/msg/LaserScan", latched=False,
                             depth=10)

    scan_ns = stamps_to_ns(seq, seq.scan_stamps)
    odom_ns = stamps_to_ns(seq, seq.odom_stamps)
    gt_ns = stamps_to_ns(seq, seq.gt_stamps)
    imu_ns = stamps_to_ns(seq, seq.imu_stamps)
    odom_tw = _twists(seq.odom_stamps, seq.odom_poses)
    gt_tw = _twists(seq.gt_stamps, seq.gt_poses)
    unknown = np.zeros(9)
    unknown[0] = -1.0
    imu_cov = np.diag([1e-6, 1e-6, 1e-4]).reshape(9)
    # (stamp, kind order, index): ties are written static, tf+odom, ground truth, IMU, scan.
    events = [(int(t), 1, i) for i, t in enumerate(odom_ns)]
    events += [(int(t), 2, i) for i, t in enumerate(gt_ns)]
    events += [(int(t), 3, i) for i, t in enumerate(imu_ns)]
    events += [(int(t), 4, i) for i, t in enumerate(scan_ns)]
    events.sort()
    first = events[0][0]
    static = m.transform(m.header(first, frames["base"]), frames["laser"], seq.T_base_laser)
    writer.write(c_static, first, m.serialize(m.tf(static)))
    ranges = seq.ranges
    for t, kind, i in events:
        if kind == 1:
            pose = seq.odom_poses[i]
            writer.write(c_tf, t, m.serialize(m.tf(m.transform(m.header(t, frames["odom"]),
                                                                frames["base"], pose))))
            msg = m.odometry(m.header(t, frames["odom"], i), frames["base"], pose, odom_tw[i])
            writer.write(c_odom, t, m.serialize(msg))
        elif kind == 2:
            msg = m.odometry(m.header(t, frames["map"], i), frames["base"], seq.gt_poses[i],
                             gt_tw[i])
            writer.write(c_gt, t, m.serialize(msg))
        elif kind == 3:
            imu = Imu(
                header=m.header(t, frames["base"], i),
                orientation=m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=unknown,
                angular_velocity=m.Vector3(x=0.0, y=0.0, z=float(seq.imu_yaw_rate[i])),
                angular_velocity_covariance=imu_cov,
                linear_acceleration=m.Vector3(x=0.0, y=0.0, z=0.0),
                linear_acceleration_covariance=unknown,
            )
            writer.write(c_imu, t, m.serialize(imu))
        else:
            msg = m.scan(m.header(t, frames["laser"], i), seq.lidar, ranges[i])
            writer.write(c_scan, t, m.serialize(msg))


# --------------------------------------------------------------------------------------
# Import
# --------------------------------------------------------------------------------------
def _repair(ns: np.ndarray, values: np.ndarray, start_ns: int, what: str,
            repairs: dict[str, dict[str, int]], stream: str) -> tuple[np.ndarray, np.ndarray]:
    """Seconds since ``start_ns`` of one topic's messages, kept in the bag's (recording) order
    with their header stamps repaired (:func:`.repair.repair_stamps`): exact duplicates
    dropped, stamps out of order or repeated interpolated / spread."""
    if len(ns) == 0:
        return np.zeros(0), values[:0]
    rel = (ns - start_ns) / 1e9
    flat = values.reshape(len(values), -1)
    same = np.zeros(len(ns), bool)
    same[1:] = (flat[1:] == flat[:-1]).all(axis=1) | (
        np.isnan(flat[1:]) & np.isnan(flat[:-1])).all(axis=1)
    stamps, keep, counts = repair_stamps(rel, same, what=what)
    repairs[stream] = counts
    return stamps, values[keep]


def read_sequence_bag(
    path: str | os.PathLike,
    *,
    scan_topic: str = TOPICS["scan"],
    odom_topic: str = TOPICS["odom"],
    groundtruth_topic: str | None = TOPICS["groundtruth"],
    imu_topic: str | None = TOPICS["imu"],
    odom_frame: str = FRAMES["odom"],
    base_frame: str = FRAMES["base"],
    name: str | None = None,
) -> Sequence:
    """Read a ROS bag into a :class:`Sequence` (module docstring).

    Raises:
        ParameterError: the bag is missing or unreadable, has no LaserScan on
            ``scan_topic``, or no odometry (neither ``odom_topic`` nor ``odom_frame`` ->
            ``base_frame`` on ``/tf``); the message names the bag and lists its topics.
    """
    path = Path(path)
    scans: list[tuple[int, np.ndarray, str]] = []
    info: dict[str, float] = {}
    odom: list[tuple[int, float, float, float]] = []
    gt: list[tuple[int, float, float, float]] = []
    imu: list[tuple[int, float]] = []
    tf_odom: list[tuple[int, float, float, float]] = []
    static: dict[tuple[str, str], tuple[float, float, float]] = {}
    with open_bag(path) as bag:
        topics = bag.topics

        def have(topic: str | None, msgtype: str) -> bool:
            return topic is not None and topics.get(topic, ("", 0))[0] == msgtype

        if not have(scan_topic, "sensor_msgs/msg/LaserScan"):
            raise ParameterError(f"{path}: no sensor_msgs/LaserScan topic {scan_topic!r} "
                                 f"(the bag has: {bag.listing()})")
        use_odom = have(odom_topic, "nav_msgs/msg/Odometry")
        if not use_odom and "/tf" not in topics:
            raise ParameterError(f"{path}: no nav_msgs/Odometry topic {odom_topic!r} and no "
                                 f"/tf for {odom_frame} -> {base_frame} "
                                 f"(the bag has: {bag.listing()})")
        use_gt = have(groundtruth_topic, "nav_msgs/msg/Odometry")
        use_imu = have(imu_topic, "sensor_msgs/msg/Imu")
        wanted = {scan_topic, "/tf_static", odom_topic if use_odom else "/tf"}
        if use_gt:
            wanted.add(groundtruth_topic)
        if use_imu:
            wanted.add(imu_topic)
        for topic, _, msg in bag.messages(wanted):
            if topic == scan_topic:
                if not info:
                    info = {f: float(getattr(msg, f)) for f in
                            ("angle_min", "angle_increment", "range_min", "range_max",
                             "scan_time")}
                scans.append((stamp_ns(msg.header), np.asarray(msg.ranges, np.float32),
                              msg.header.frame_id))
            elif topic in ("/tf", "/tf_static"):
                for tr in msg.transforms:
                    r, q = tr.transform.translation, tr.transform.rotation
                    pose = (float(r.x), float(r.y), yaw_of(q))
                    key = (tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/"))
                    if topic == "/tf_static":
                        static[key] = pose
                    elif key == (odom_frame, base_frame):
                        tf_odom.append((stamp_ns(tr.header), *pose))
            elif topic == imu_topic:
                imu.append((stamp_ns(msg.header), float(msg.angular_velocity.z)))
            else:
                p = msg.pose.pose
                row = (stamp_ns(msg.header), float(p.position.x), float(p.position.y),
                       yaw_of(p.orientation))
                (odom if topic == odom_topic else gt).append(row)
    if not scans:
        raise ParameterError(f"{path}: topic {scan_topic!r} holds no scan")
    odom = odom if odom else tf_odom
    if not odom:
        raise ParameterError(f"{path}: no odometry ({odom_topic!r} absent and no "
                             f"{odom_frame} -> {base_frame} on /tf)")
    for k, s in enumerate(scans):
        if len(s[1]) != len(scans[0][1]):
            raise ParameterError(
                f"{path}: scan {k} on {scan_topic!r} (stamp {s[0] / 1e9:.9f} s) has {len(s[1])} "
                f"beams, the first scan {len(scans[0][1])}: a bag must keep one beam count")
    scan_ns = np.array([s[0] for s in scans], np.int64)
    ranges = np.stack([s[1] for s in scans])
    period = float(np.median(np.diff(np.sort(scan_ns)))) / 1e9 if len(scans) > 1 else 0.025
    lidar = LidarSpec(
        num_beams=int(ranges.shape[1]), angle_min=info["angle_min"],
        angle_increment=info["angle_increment"], range_min=max(info["range_min"], 0.0),
        range_max=info["range_max"],
        scan_time=info["scan_time"] if info["scan_time"] > 0 else max(period, 1e-6),
        name=f"bag:{scan_topic}",
    )
    ranges, range_counts = clean_ranges(ranges, lidar.range_min, lidar.range_max)
    laser_frame = scans[0][2].lstrip("/")
    tbl = static.get((base_frame, laser_frame), (0.0, 0.0, 0.0))

    def arr(rows):
        a = np.array(rows, dtype=np.float64).reshape(len(rows), -1)
        return np.array([r[0] for r in rows], np.int64), a[:, 1:]

    o_ns, o_val = arr(odom)
    g_ns, g_val = arr(gt) if gt else (np.zeros(0, np.int64), np.zeros((0, 3)))
    i_ns, i_val = arr(imu) if imu else (np.zeros(0, np.int64), np.zeros((0, 1)))
    every = np.concatenate([scan_ns, o_ns, g_ns, i_ns])
    med = np.median(every.astype(np.float64))
    plausible = (every >= 0) & (np.abs(every.astype(np.float64) - med) <= PLAUSIBLE_SPAN * 1e9)
    first = int(every[plausible].min())
    start_ns = (first // 10**9) * 10**9
    repairs: dict[str, dict[str, int]] = {"ranges": range_counts}
    scan_t, ranges = _repair(scan_ns, ranges, start_ns, f"{path}: {scan_topic} stamps", repairs,
                             "scan")
    o_t, o_val = _repair(o_ns, o_val, start_ns, f"{path}: odometry stamps", repairs, "odometry")
    g_t, g_val = _repair(g_ns, g_val, start_ns, f"{path}: ground-truth stamps", repairs,
                         "ground-truth")
    i_t, i_val = _repair(i_ns, i_val, start_ns, f"{path}: IMU stamps", repairs, "IMU")
    warn_repairs(str(path), repairs)

    try:
        return Sequence(
            lidar=lidar, scan_stamps=scan_t, ranges=ranges, odom_stamps=o_t,
            odom_poses=o_val, gt_stamps=g_t, gt_poses=g_val, imu_stamps=i_t,
            imu_yaw_rate=i_val.reshape(-1), T_base_laser=np.asarray(tbl),
            start_time=start_ns // 10**9, name=name or path.stem,
            metadata={"source": {"format": "rosbag", "file": str(path), "repairs": repairs,
                                 "topics": {"scan": scan_topic,
                                            "odom": odom_topic if use_odom else "/tf",
                                            "groundtruth": groundtruth_topic if use_gt else None,
                                            "imu": imu_topic if use_imu else None}}},
        )
    except ParameterError as exc:
        raise ParameterError(f"{path}: {exc}") from None
