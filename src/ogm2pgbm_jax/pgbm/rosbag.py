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
message types) with :class:`rosbags.highlevel.AnyReader`, to check a file.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import shutil
import tempfile
from fractions import Fraction
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import se2
from ..errors import ParameterError
from .model import PoseGraphMap

FORMATS = ("ros1", "mcap")
# Variance of every diagonal entry of the odometry covariances: the poses are exact, but
# an all-zero covariance reads as "unknown" to some consumers (robot_localization).
POSE_VARIANCE = 1e-6
TWIST_VARIANCE = 1e-6
# builtin_interfaces/Time (and rosbags' ROS 1 time) keeps the seconds in an int32.
_MAX_STAMP_NS = (2**31 - 1) * 10**9
_TFMESSAGE_MSG = "geometry_msgs/TransformStamped[] transforms\n"
_ROS2_BAG_VERSION = 8


# --------------------------------------------------------------------------------------
# Type stores and messages
# --------------------------------------------------------------------------------------
@functools.cache
def _typestore(fmt: str) -> Any:
    """The rosbags type store of ``fmt`` (cached): Noetic + tf2_msgs, or ROS 2 Humble."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if fmt == "ros1":
        store = get_typestore(Stores.ROS1_NOETIC)
        if "tf2_msgs/msg/TFMessage" not in store.fielddefs:
            store.register(get_types_from_msg(_TFMESSAGE_MSG, "tf2_msgs/msg/TFMessage"))
        return store
    return get_typestore(Stores.ROS2_HUMBLE)


class Messages:
    """Builds the messages of one format from plain numbers."""

    def __init__(self, fmt: str) -> None:
        self.fmt = fmt
        self.store = store = _typestore(fmt)
        t = store.types
        self.Time = t["builtin_interfaces/msg/Time"]
        self.Header = t["std_msgs/msg/Header"]
        self.LaserScan = t["sensor_msgs/msg/LaserScan"]
        self.Odometry = t["nav_msgs/msg/Odometry"]
        self.Pose = t["geometry_msgs/msg/Pose"]
        self.PoseCov = t["geometry_msgs/msg/PoseWithCovariance"]
        self.Twist = t["geometry_msgs/msg/Twist"]
        self.TwistCov = t["geometry_msgs/msg/TwistWithCovariance"]
        self.Point = t["geometry_msgs/msg/Point"]
        self.Quaternion = t["geometry_msgs/msg/Quaternion"]
        self.Vector3 = t["geometry_msgs/msg/Vector3"]
        self.Transform = t["geometry_msgs/msg/Transform"]
        self.TransformStamped = t["geometry_msgs/msg/TransformStamped"]
        self.TFMessage = t["tf2_msgs/msg/TFMessage"]
        self._serialize = store.serialize_ros1 if fmt == "ros1" else store.serialize_cdr
        self._no_intensities = np.zeros(0, np.float32)
        self._pose_cov = np.diag(np.full(6, POSE_VARIANCE)).reshape(36)
        self._twist_cov = np.diag(np.full(6, TWIST_VARIANCE)).reshape(36)

    def serialize(self, msg: Any) -> memoryview:
        return self._serialize(msg, msg.__msgtype__)

    def header(self, stamp_ns: int, frame_id: str, seq: int = 0) -> Any:
        stamp = self.Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
        if self.fmt == "ros1":
            return self.Header(seq=seq, stamp=stamp, frame_id=frame_id)
        return self.Header(stamp=stamp, frame_id=frame_id)

    def quaternion(self, yaw: float) -> Any:
        return self.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))

    def scan(self, header: Any, lidar: Any, ranges: np.ndarray) -> Any:
        return self.LaserScan(
            header=header,
            angle_min=float(lidar.angle_min),
            angle_max=float(lidar.angle_max),
            angle_increment=float(lidar.angle_increment),
            time_increment=0.0,
            scan_time=float(lidar.scan_time),
            range_min=float(lidar.range_min),
            range_max=float(lidar.range_max),
            ranges=ranges,
            intensities=self._no_intensities,
        )

    def odometry(self, header: Any, child: str, pose: np.ndarray, twist: np.ndarray) -> Any:
        x, y, yaw = (float(v) for v in pose)
        vx, vy, wz = (float(v) for v in twist)
        return self.Odometry(
            header=header,
            child_frame_id=child,
            pose=self.PoseCov(
                pose=self.Pose(position=self.Point(x=x, y=y, z=0.0),
                               orientation=self.quaternion(yaw)),
                covariance=self._pose_cov,
            ),
            twist=self.TwistCov(
                twist=self.Twist(linear=self.Vector3(x=vx, y=vy, z=0.0),
                                 angular=self.Vector3(x=0.0, y=0.0, z=wz)),
                covariance=self._twist_cov,
            ),
        )

    def transform(self, header: Any, child: str, pose: np.ndarray) -> Any:
        x, y, yaw = (float(v) for v in pose)
        return self.TransformStamped(
            header=header,
            child_frame_id=child,
            transform=self.Transform(translation=self.Vector3(x=x, y=y, z=0.0),
                                     rotation=self.quaternion(yaw)),
        )

    def tf(self, *transforms: Any) -> Any:
        return self.TFMessage(transforms=list(transforms))


# --------------------------------------------------------------------------------------
# Stamps, selection and formats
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
    if len(total) and (total.min() < 0 or total.max() > _MAX_STAMP_NS):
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


def resolve_format(path: Path, fmt: str | None) -> str:
    suffix = path.suffix.lower()
    if fmt is None:
        if suffix == ".bag":
            return "ros1"
        if suffix in ("", ".mcap"):
            return "mcap"
        raise ParameterError(
            f"{path}: cannot tell the bag format from the suffix {path.suffix!r}; "
            "use a name ending in .bag (ROS 1) or .mcap / no suffix (ROS 2 MCAP), or pass format="
        )
    if fmt not in FORMATS:
        raise ParameterError(f"bag format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if fmt == "ros1" and suffix != ".bag":
        raise ParameterError(f"{path}: a ROS 1 bag must end in .bag (readers go by the suffix)")
    if fmt == "mcap" and suffix == ".bag":
        raise ParameterError(f"{path}: a ROS 2 bag directory must not end in .bag "
                             "(readers would take it for ROS 1)")
    return fmt


def check_bag_target(path: Path, fmt: str) -> None:
    """Refuse to replace anything but a previous bag of the same kind."""
    if not os.path.lexists(path):
        return
    if fmt == "ros1":
        if path.is_dir() or not path.is_file():
            raise ParameterError(f"{path}: exists and is not a file; not replacing it with a bag")
        return
    if not path.is_dir() or path.is_symlink():
        raise ParameterError(
            f"{path}: exists and is not a directory; a ROS 2 bag is a directory, not replacing it"
        )
    if any(path.iterdir()) and not (path / "metadata.yaml").is_file():
        raise ParameterError(
            f"{path}: exists and is not a ROS 2 bag (no metadata.yaml); not replacing it"
        )


# --------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------
def _qos(transient_local: bool, depth: int) -> Any:
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    zero = QosTime(0, 0)
    return Qos(
        QosHistory.KEEP_LAST, depth, QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
        zero, zero, QosLiveliness.AUTOMATIC, zero, False,
    )


class BagSink:
    """Connections and ``write`` of one open rosbags writer, for either format."""

    def __init__(self, writer: Any, fmt: str, store: Any) -> None:
        self.writer, self.fmt, self.store = writer, fmt, store

    def connection(self, topic: str, msgtype: str, *, latched: bool, depth: int) -> Any:
        if self.fmt == "ros1":
            return self.writer.add_connection(topic, msgtype, typestore=self.store,
                                              latching=1 if latched else None)
        return self.writer.add_connection(topic, msgtype, typestore=self.store,
                                          offered_qos_profiles=[_qos(latched, depth)])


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


def _fsync_tree(root: Path) -> None:
    files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
    for f in files:
        fd = os.open(f, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _move_into_place(new: Path, path: Path, scratch: Path) -> None:
    """Rename ``new`` onto ``path``; a directory at ``path`` is first moved into ``scratch``
    and put back if the second rename fails."""
    if new.is_dir() and os.path.lexists(path):
        old = scratch / "previous"
        os.rename(path, old)
        try:
            os.rename(new, path)
        except BaseException:
            os.rename(old, path)
            raise
    else:
        os.replace(new, path)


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


def write_bag_atomically(path: Path, fmt: str, fill: Callable[[Any], None]) -> Path:
    """Write a ROS 1 bag or a ROS 2 MCAP bag at ``path`` with ``fill(writer)``: the bag is built
    in a scratch directory beside ``path`` (same file system: the final rename is atomic) under
    ``path``'s own name, as rosbag2 names its storage file after its directory, then moved into
    place; a failure leaves nothing behind (``ParameterError`` naming the path)."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    inner = path.stem if (fmt == "mcap" and path.suffix.lower() == ".mcap") else path.name
    blocker = next((p for p in path.parents if os.path.lexists(p) and not p.is_dir()), None)
    if blocker is not None:
        raise ParameterError(f"{path}: cannot write a bag there ({blocker} is not a directory)")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        scratch = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    except OSError as exc:
        raise ParameterError(f"{path}: cannot write a bag there ({exc.strerror or exc})") from None
    try:
        new = scratch / inner
        if fmt == "ros1":
            writer: Any = Writer1(new)
        else:
            writer = Writer2(new, version=_ROS2_BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        with writer:
            fill(writer)
        _fsync_tree(new)
        _move_into_place(new, path, scratch)
    except OSError as exc:
        raise ParameterError(f"{path}: cannot write the bag ({exc.strerror or exc})") from None
    finally:
        with contextlib.suppress(OSError):
            shutil.rmtree(scratch)
    return path


# --------------------------------------------------------------------------------------
# Reading back
# --------------------------------------------------------------------------------------
def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * 10**9 + int(header.stamp.nanosec)


def _pose_of(position: Any, orientation: Any) -> tuple[float, float, float]:
    return (float(position.x), float(position.y), _yaw(orientation))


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
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.exists():
        raise ParameterError(f"{path}: bag not found")
    scans: list[Any] = []
    scan_times: list[int] = []
    odoms: list[Any] = []
    tf: list[tuple] = []
    tf_static: list[tuple] = []
    try:
        with AnyReader([path]) as reader:
            topics = {name: (info.msgtype, info.msgcount) for name, info in reader.topics.items()}
            wanted = [c for c in reader.connections
                      if c.topic in (scan_topic, odom_topic, "/tf", "/tf_static")]
            for conn, t, raw in reader.messages(connections=wanted):
                msg = reader.deserialize(raw, conn.msgtype)
                if conn.topic == scan_topic:
                    scans.append(msg)
                    scan_times.append(t)
                elif conn.topic == odom_topic:
                    odoms.append(msg)
                else:
                    for tr in msg.transforms:
                        r, q = tr.transform.translation, tr.transform.rotation
                        if conn.topic == "/tf":
                            tf.append((_stamp(tr.header), tr.header.frame_id, tr.child_frame_id,
                                       _pose_of(r, q)))
                        else:
                            tf_static.append((_stamp(tr.header), tr.header.frame_id,
                                              tr.child_frame_id, (r.x, r.y, r.z),
                                              (q.x, q.y, q.z, q.w)))
    except ParameterError:
        raise
    except Exception as exc:  # rosbags raises its own reader / type errors and OSErrors
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ParameterError(f"{path}: cannot read the bag ({first})") from None

    info_fields = ("angle_min", "angle_max", "angle_increment", "time_increment", "scan_time",
                   "range_min", "range_max")
    beams = {len(s.ranges) for s in scans}
    return {
        "topics": topics,
        "scan_stamps": np.array([_stamp(s.header) for s in scans], np.int64),
        "scan_times": np.array(scan_times, np.int64),
        "scan_frames": [s.header.frame_id for s in scans],
        "ranges": (np.stack([np.asarray(s.ranges, np.float32) for s in scans])
                   if len(beams) == 1 else [np.asarray(s.ranges, np.float32) for s in scans]),
        "scan_info": {f: float(getattr(scans[0], f)) for f in info_fields} if scans else {},
        "odom_stamps": np.array([_stamp(o.header) for o in odoms], np.int64),
        "odom_poses": np.array([_pose_of(o.pose.pose.position, o.pose.pose.orientation)
                                for o in odoms], np.float64).reshape(-1, 3),
        "odom_twists": np.array([(o.twist.twist.linear.x, o.twist.twist.linear.y,
                                  o.twist.twist.angular.z) for o in odoms],
                                np.float64).reshape(-1, 3),
        "odom_frames": [(o.header.frame_id, o.child_frame_id) for o in odoms],
        "tf": tf,
        "tf_static": tf_static,
    }
