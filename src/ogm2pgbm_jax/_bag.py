"""ROS bag files, the one place that reads and writes them (with ``rosbags``).

* formats: ``"ros1"`` (``*.bag``, ROS 1 bag v2.0 with the Noetic type store, to which
  ``tf2_msgs/TFMessage`` is added from its message definition) and ``"mcap"`` (a ROS 2 bag
  directory with MCAP storage, the Humble type store, metadata version 8);
  :func:`resolve_format` picks one by the name;
* writing: :class:`Messages` builds the messages of one format from plain numbers,
  :class:`BagSink` opens connections (latched / QoS) on a writer, and
  :func:`write_bag_atomically` builds the bag beside its target and renames it into place
  (:func:`check_bag_target` refuses to replace anything but a bag);
* reading: :func:`open_bag` opens any ROS 1 or ROS 2 bag (:class:`BagReader`: its topics and
  its deserialized messages in bag order), every failure a one-line
  :class:`~ogm2pgbm_jax.errors.ParameterError` naming the file; :func:`stamp_ns` and
  :func:`yaw_of` read headers and quaternions.

What is recorded is the callers' business: :mod:`ogm2pgbm_jax.pgbm.rosbag` (a pose-graph
map's simulated recording) and :mod:`ogm2pgbm_jax.sim.bagio` (sequences, both ways).
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from .errors import ParameterError

FORMATS = ("ros1", "mcap")
# Variance of every diagonal entry of the odometry covariances: the poses are exact, but
# an all-zero covariance reads as "unknown" to some consumers (robot_localization).
POSE_VARIANCE = 1e-6
TWIST_VARIANCE = 1e-6
#: builtin_interfaces/Time (and rosbags' ROS 1 time) keeps the seconds in an int32.
MAX_STAMP_NS = (2**31 - 1) * 10**9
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
# Formats and writing
# --------------------------------------------------------------------------------------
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
# Reading
# --------------------------------------------------------------------------------------
def yaw_of(q: Any) -> float:
    """The yaw (rad) of a ``geometry_msgs/Quaternion``."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def stamp_ns(header: Any) -> int:
    """A ``std_msgs/Header``'s stamp in integer nanoseconds."""
    return int(header.stamp.sec) * 10**9 + int(header.stamp.nanosec)


class BagReader:
    """An open bag: ``topics`` (``{name: (msgtype, message count)}``) and
    :meth:`messages`."""

    def __init__(self, reader: Any) -> None:
        self._reader = reader
        self.topics = {n: (i.msgtype, i.msgcount) for n, i in reader.topics.items()}

    def listing(self) -> str:
        """The topics as one line (for error messages)."""
        return ", ".join(f"{n} ({t}, {c})" for n, (t, c) in sorted(self.topics.items())) \
            or "no topics"

    def messages(self, topics: Any) -> Iterator[tuple[str, int, Any]]:
        """``(topic, bag time ns, message)`` of the ``topics``, deserialized, in bag order."""
        wanted = set(topics)
        conns = [c for c in self._reader.connections if c.topic in wanted]
        for conn, t, raw in self._reader.messages(connections=conns):
            yield conn.topic, t, self._reader.deserialize(raw, conn.msgtype)


@contextlib.contextmanager
def open_bag(path: str | os.PathLike) -> Iterator[BagReader]:
    """Open a ROS 1 bag or a ROS 2 bag directory for reading.  A missing path, a file that
    is no bag or a message rosbags cannot read is a :class:`ParameterError` naming the
    path (a ``ParameterError`` raised by the caller inside the block passes unchanged)."""
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.exists():
        raise ParameterError(f"{path}: bag not found")
    try:
        with AnyReader([path]) as reader:
            yield BagReader(reader)
    except ParameterError:
        raise
    except Exception as exc:  # rosbags' reader / type errors and OSErrors
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ParameterError(f"{path}: cannot read the bag ({first})") from None


__all__ = ["FORMATS", "MAX_STAMP_NS", "BagReader", "BagSink", "Messages", "check_bag_target",
           "open_bag", "resolve_format", "stamp_ns", "write_bag_atomically", "yaw_of"]
