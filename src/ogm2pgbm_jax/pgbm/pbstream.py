"""Cartographer ``.pbstream`` files (mapping state, serialization format version 2).

Written and read straight on the protobuf wire format: no ``protobuf`` package, no generated
code.  The field numbers and types below are those of Cartographer's ``.proto`` files
(``mapping/proto/serialization.proto``, ``pose_graph.proto``, ``trajectory.proto``,
``submap.proto``, ``2d/grid_2d.proto``, ``2d/map_limits.proto``, ``trajectory_node_data.proto``,
``trajectory_builder_options.proto``, ``sensor/proto/sensor.proto``,
``transform/proto/transform.proto``).

File layout (``cartographer/io/proto_stream.cc``)::

    uint64 LE magic 0x7b1d1f7b5bf501db
    repeated { uint64 LE n; n bytes: one gzip-compressed protobuf message }

The first message is a ``SerializationHeader {uint32 format_version = 1}`` (2 here; 1 is the
legacy layout that ``cartographer_migrate_serialization_format`` converts).  Every following
message is a ``SerializedData`` holding one of: ``pose_graph = 1``,
``all_trajectory_builder_options = 2``, ``submap = 3``, ``node = 4``, ``trajectory_data = 5``,
``imu_data = 6``, ``odometry_data = 7``, ``fixed_frame_pose_data = 8``, ``landmark_data = 9``.
:func:`write_pbstream` writes them in Cartographer's order: header, pose graph, builder
options, submaps, nodes, trajectory data.

The messages used (``field = number``)::

    PoseGraph          {repeated Constraint constraint = 2; repeated Trajectory trajectory = 4}
    Constraint         {SubmapId submap_id = 1; NodeId node_id = 2; Rigid3d relative_pose = 3;
                        Tag tag = 5 (INTRA_SUBMAP 0, INTER_SUBMAP 1);
                        double translation_weight = 6; double rotation_weight = 7}
    Trajectory         {repeated Node node = 1; repeated Submap submap = 2; int32 trajectory_id = 3}
    Trajectory.Node    {int64 timestamp = 1; Rigid3d pose = 5; int32 node_index = 7}
    Trajectory.Submap  {Rigid3d pose = 1; int32 submap_index = 2}
    SubmapId / NodeId  {int32 trajectory_id = 1; int32 submap_index / node_index = 2}
    Submap             {SubmapId submap_id = 1; Submap2D submap_2d = 2; Submap3D submap_3d = 3}
    Submap2D           {Rigid3d local_pose = 1; int32 num_range_data = 2; bool finished = 3;
                        Grid2D grid = 4}
    Grid2D             {MapLimits limits = 1; repeated int32 cells = 2 (packed);
                        CellBox known_cells_box = 3 {max_x 1, max_y 2, min_x 3, min_y 4};
                        ProbabilityGrid probability_grid_2d = 4 (empty); TSDF2D tsdf_2d = 5;
                        float min_correspondence_cost = 6; float max_correspondence_cost = 7}
    MapLimits          {double resolution = 1; Vector2d max = 2;
                        CellLimits cell_limits = 3 {int32 num_x_cells = 1; int32 num_y_cells = 2}}
    Node               {NodeId node_id = 1; TrajectoryNodeData node_data = 5}
    TrajectoryNodeData {int64 timestamp = 1; Quaterniond gravity_alignment = 2;
                        CompressedPointCloud filtered_gravity_aligned_point_cloud = 3;
                        Rigid3d local_pose = 7}
    CompressedPointCloud {int32 num_points = 1; repeated int32 point_data = 3 (packed)}
    TrajectoryData     {int32 trajectory_id = 1; double gravity_constant = 2;
                        Quaterniond imu_calibration = 3}
    Rigid3d {Vector3d translation = 1; Quaterniond rotation = 2}, Vector3d {x 1, y 2, z 3},
    Quaterniond {x 1, y 2, z 3, w 4}, Vector2d {x 1, y 2}, all doubles

Conventions:

* **Time**: int64 ticks of 100 ns since 0001-01-01 (``common::ToUniversal``); the Unix epoch
  is :data:`UNIX_EPOCH_TICKS`.  Node ``i`` of a :class:`PoseGraphMap` is stamped
  ``start_time + node_stamps[i]``, the integer part of ``start_time`` added as an integer.
* **Poses**: 2D ``(x, y, yaw)`` become ``Rigid3d`` with ``z = 0`` and the rotation about z;
  reading takes the yaw of the quaternion (``atan2`` of its rotation about z).
  ``Constraint.relative_pose`` is the node pose in the submap frame,
  ``submap_global^-1 * node_global`` (our ``constraint_pose``).
* **Cells**: uint16 values, 0 = unknown, 1 .. 32767 = correspondence cost ``1 - p`` linear
  over [0.1, 0.9] (:func:`value_to_probability` / :func:`probability_to_value`).
  ``MapLimits::GetCellIndex(p) = (round((max.y - p.y) / r - 0.5), round((max.x - p.x) / r - 0.5))``:
  Cartographer's cell index *x* counts rows down from ``max.y``, index *y* columns leftwards
  from ``max.x``, and the flat index is ``num_x_cells * y + x``.  A submap grid of ours (H, W),
  row 0 the lowest y, therefore has ``max = grid_origin + (W, H) * resolution``,
  ``num_x_cells = H``, ``num_y_cells = W`` and ``cells = values[::-1, ::-1].T.ravel()``.
  ``known_cells_box`` (the bounding box of the known cells, in Cartographer's indices) must be
  set: Cartographer crops a submap to it and takes a grid without one for empty.  Reading,
  cells outside the box are unknown (a grid without a box is read by its values alone), and
  a corner ``max`` on the resolution lattice (within 1e-6 cells) gives ``grid_origin`` as an
  exact multiple of the resolution, so grids built on that lattice round-trip bit for bit.
* **Node points**: ``filtered_gravity_aligned_point_cloud`` in Cartographer's compressed form
  (1 mm raster in blocks of 1024 mm: ``[count, bx, by, bz, (z << 20 | y << 10 | x) * count]``,
  repeated), so points round-trip to 0.5 mm.  We write one block per run of consecutive points
  in the same block, which keeps the order of the points.  The points are in the node's
  gravity-aligned frame; the gravity alignment written is the identity.

Frames: a :class:`PoseGraphMap` lives in one map frame that also serves as each trajectory's
local frame, so ``Submap2D.local_pose`` and ``TrajectoryNodeData.local_pose`` are written equal
to the global poses of the pose graph.  A Cartographer file has a local frame per trajectory,
and the optimisation moves the global poses away from the local ones: a submap grid lies in
its trajectory's local frame, and a local point ``q`` of submap ``k`` is at
``submap_global[k] * submap_local[k]^-1 * q`` in the map frame (what
``cartographer_pbstream_to_ros_map`` paints).  :func:`read_pbstream` keeps both poses;
:meth:`PbstreamData.to_grid` renders with that correction.  Node poses (pose graph and
``local_pose``) are those of the tracking frame; a node's point cloud is in its
gravity-aligned frame, ``node_pose * gravity_alignment^-1``, and Cartographer 2D without an
IMU puts the integrated heading into ``gravity_alignment``, so the reader rotates the points
by the inverse of its yaw to give them in the node frame.  (In the Cartographer file we
checked, INTRA_SUBMAP relative poses equal ``submap_local^-1 * node_local`` exactly.)

Errors: anything malformed in a file (wrong magic, truncated record, corrupt gzip, protobuf
that does not parse, a field of the wrong wire type, inconsistent sizes or ids) raises
:class:`~ogm2pgbm_jax.errors.MapError` naming the file, the record and the problem.  Writing
raises :class:`~ogm2pgbm_jax.errors.ParameterError` for a map that cannot be written (non-
finite poses, stamps out of range) or a path that cannot be written to; the file is written
to a temporary file and renamed, so a failure never leaves a half-written one.
"""

from __future__ import annotations

import gzip
import math
import os
import struct
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from .._fileio import atomic_write
from ..errors import MapError, ParameterError
from ..maps.grid import OccupancyGrid
from .model import (
    INTER_SUBMAP,
    INTRA_SUBMAP,
    MAX_PROBABILITY,
    MIN_PROBABILITY,
    PoseGraphMap,
    Submap,
)
from .probability import MAX_VALUE, UNKNOWN_VALUE, probability_to_value, value_to_probability
from .protobuf import _WIRE_LEN, Message, MessageWriter
from .render import submaps_to_grid

__all__ = [
    "FORMAT_VERSION",
    "MAGIC",
    "PbstreamData",
    "SENSOR_RANGE",
    "TICKS_PER_SECOND",
    "UNIX_EPOCH_TICKS",
    "compress_point_cloud",
    "decompress_point_cloud",
    "hit_points",
    "pbstream_records",
    "probability_to_value",
    "read_pbstream",
    "read_records",
    "ticks_to_unix",
    "unix_to_ticks",
    "value_to_probability",
    "write_pbstream",
    "write_records",
]

MAGIC = 0x7B1D1F7B5BF501DB
FORMAT_VERSION = 2
TICKS_PER_SECOND = 10_000_000
# 0001-01-01 -> 1970-01-01 in 100 ns ticks (719162 days).
UNIX_EPOCH_TICKS = 621_355_968_000_000_000

# SerializedData's oneof: field number -> name.
RECORD_KINDS = {
    1: "pose_graph",
    2: "all_trajectory_builder_options",
    3: "submap",
    4: "node",
    5: "trajectory_data",
    6: "imu_data",
    7: "odometry_data",
    8: "fixed_frame_pose_data",
    9: "landmark_data",
}
_POSE_GRAPH, _OPTIONS, _SUBMAP, _NODE, _TRAJECTORY_DATA = 1, 2, 3, 4, 5
_IMU, _ODOMETRY, _FIXED_FRAME, _LANDMARK = 6, 7, 8, 9

# SensorId.SensorType
SENSOR_RANGE = 0
# GridOptions2D.GridType / RangeDataInserterOptions.RangeDataInserterType
_PROBABILITY_GRID = 1
_PROBABILITY_GRID_INSERTER_2D = 1

# Cartographer's compressed point cloud.
_POINT_PRECISION = np.float32(0.001)  # m
_BLOCK_BITS = 10
_BLOCK_MASK = (1 << _BLOCK_BITS) - 1
_MAX_RASTER = 1 << 23                 # kMaxBitsPerDirection

# A corner lying within this many cells of the resolution lattice is taken to be on it.
_LATTICE_TOLERANCE = 1e-6


# ======================================================================================
# Records: magic + [uint64 length][gzip message]...
# ======================================================================================
def _gzip(data: bytes) -> bytes:
    # mtime=0: no wall-clock time in the gzip header, so the same state gives the same bytes.
    return gzip.compress(data, compresslevel=6, mtime=0)


def _records_bytes(payloads: Iterable[bytes]) -> bytes:
    out = bytearray(struct.pack("<Q", MAGIC))
    for payload in payloads:
        blob = _gzip(payload)
        out += struct.pack("<Q", len(blob))
        out += blob
    return bytes(out)


def write_records(path: str | os.PathLike, payloads: Iterable[bytes]) -> Path:
    """Write a proto stream of the given (uncompressed) messages, atomically."""
    path = Path(path)
    data = _records_bytes(payloads)
    blocker = next((p for p in path.parents if os.path.lexists(p) and not p.is_dir()), None)
    if blocker is not None:
        raise ParameterError(
            f"{path}: cannot write a pbstream there ({blocker} is not a directory)")
    try:
        with atomic_write(path, "wb") as f:
            f.write(data)
    except OSError as exc:
        raise ParameterError(f"{path}: cannot write the pbstream ({exc.strerror or exc})") from None
    return path


def _split_records(raw: bytes, where: str) -> list[bytes]:
    if len(raw) < 8:
        raise MapError(f"{where}: not a Cartographer pbstream ({len(raw)} bytes, "
                       "shorter than the 8-byte magic)")
    magic = struct.unpack_from("<Q", raw, 0)[0]
    if magic != MAGIC:
        raise MapError(f"{where}: not a Cartographer pbstream (magic 0x{magic:016x}, "
                       f"expected 0x{MAGIC:016x})")
    records = []
    pos, end = 8, len(raw)
    while pos < end:
        k = len(records)
        if end - pos < 8:
            raise MapError(f"{where}: record {k} at byte {pos}: truncated length field "
                           f"({end - pos} of 8 bytes)")
        n = struct.unpack_from("<Q", raw, pos)[0]
        pos += 8
        if n > end - pos:
            raise MapError(f"{where}: record {k} at byte {pos - 8} claims {n} bytes, only "
                           f"{end - pos} remain (truncated file)")
        try:
            d = zlib.decompressobj(wbits=31)
            payload = d.decompress(raw[pos:pos + n])
            if not d.eof:
                raise zlib.error("incomplete gzip stream")
        except zlib.error as exc:
            raise MapError(f"{where}: record {k} at byte {pos - 8}: corrupt gzip data "
                           f"({exc})") from None
        records.append(payload)
        pos += n
    if not records:
        raise MapError(f"{where}: empty pbstream (no serialization header)")
    return records


def _read_file(path: str | os.PathLike) -> tuple[bytes, str]:
    path = Path(path)
    where = str(path)
    if not path.exists():
        raise MapError(f"{where}: pbstream file not found")
    if not path.is_file():
        raise MapError(f"{where}: not a file (expected a Cartographer .pbstream)")
    try:
        return path.read_bytes(), where
    except OSError as exc:
        raise MapError(f"{where}: cannot read ({exc.strerror or exc})") from None


def read_records(path: str | os.PathLike) -> list[bytes]:
    """The uncompressed messages of a proto stream: the header first, then the
    ``SerializedData`` records (decode them with :class:`Message`)."""
    raw, where = _read_file(path)
    return _split_records(raw, where)


# ======================================================================================
# Poses, time, cells, points
# ======================================================================================
def _rigid3d(pose: Sequence[float]) -> MessageWriter:
    x, y, yaw = (float(v) for v in pose)
    half = 0.5 * math.remainder(yaw, 2 * math.pi)  # w = cos(half) >= 0
    translation = MessageWriter().double(1, x).double(2, y)
    rotation = MessageWriter().double(3, math.sin(half)).double(4, math.cos(half))
    return MessageWriter().message(1, translation).message(2, rotation)


def _identity_quaternion() -> MessageWriter:
    return MessageWriter().double(4, 1.0)


def _quaternion(msg: Message | None) -> tuple[float, float, float, float]:
    """(x, y, z, w); an absent message is the proto default (all zeros)."""
    if msg is None:
        return 0.0, 0.0, 0.0, 0.0
    return msg.double(1), msg.double(2), msg.double(3), msg.double(4)


def _yaw(q: tuple[float, float, float, float]) -> float:
    """Rotation about z of a quaternion (ZYX Euler yaw; scale-free, 0 for all zeros)."""
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


def _pose2d(msg: Message | None) -> tuple[float, float, float]:
    if msg is None:
        return 0.0, 0.0, 0.0
    t = msg.message(1)
    x, y = (t.double(1), t.double(2)) if t is not None else (0.0, 0.0)
    return x, y, _yaw(_quaternion(msg.message(2)))


def unix_to_ticks(start_time: float, offsets: np.ndarray) -> np.ndarray:
    """(N,) int64 Cartographer ticks of ``start_time + offsets`` (seconds), exact to 100 ns:
    the integer seconds of ``start_time`` are added as integers."""
    if not math.isfinite(start_time):
        raise ParameterError(f"start_time must be a finite Unix time, got {start_time!r}")
    offsets = np.asarray(offsets, np.float64)
    if not np.isfinite(offsets).all():
        bad = int(np.flatnonzero(~np.isfinite(offsets))[0])
        raise ParameterError(f"node_stamps[{bad}] is not finite ({offsets[bad]!r})")
    sec = math.floor(start_time)
    start = UNIX_EPOCH_TICKS + sec * TICKS_PER_SECOND + round(
        (Fraction(start_time) - sec) * TICKS_PER_SECOND)
    if len(offsets) and np.abs(offsets).max() > 1e11:
        raise ParameterError("node_stamps are out of range of a Cartographer time")
    ticks = start + np.round(offsets * TICKS_PER_SECOND).astype(np.int64)
    if len(ticks) and ticks.min() < 0:
        raise ParameterError("node stamps before 0001-01-01 cannot be written")
    return ticks


def ticks_to_unix(ticks: np.ndarray) -> np.ndarray:
    """(N,) float64 Unix seconds of Cartographer ticks (to float64's ~0.2 us near 2020)."""
    rel = np.asarray(ticks, np.int64) - UNIX_EPOCH_TICKS
    sec, frac = np.divmod(rel, TICKS_PER_SECOND)
    return sec.astype(np.float64) + frac / TICKS_PER_SECOND


def _values_to_probability(values: np.ndarray, min_cost: float, max_cost: float) -> np.ndarray:
    if min_cost == MIN_PROBABILITY and max_cost == MAX_PROBABILITY:
        return value_to_probability(values)
    # Grids with other limits than Cartographer's probability grid (never written by it).
    cost = min_cost + (values.astype(np.float64) - 1.0) * (max_cost - min_cost) / (MAX_VALUE - 1)
    p = (1.0 - cost).astype(np.float32)
    return np.where(values == UNKNOWN_VALUE, np.float32(np.nan), p)


def _lattice_corner(origin: float, extent: float) -> float:
    """``origin + extent``, moved by a few ulps if that makes ``corner - extent == origin``
    (the reader's subtraction), so that off-lattice origins round-trip exactly when they can."""
    corner = origin + extent
    if corner - extent == origin:
        return corner
    for direction in (math.inf, -math.inf):
        c = corner
        for _ in range(4):
            c = math.nextafter(c, direction)
            if c - extent == origin:
                return c
    return corner


def _origin_from_corner(corner: float, n: int, resolution: float) -> float:
    """The lower-left coordinate of a grid whose upper-right is ``corner``.

    A corner on the resolution lattice (within 1e-6 cells) gives an exact multiple of the
    resolution, so grids built on that lattice (as ours are) read back bit for bit.
    """
    q = corner / resolution
    if math.isfinite(q):
        k = round(q)
        if abs(q - k) <= _LATTICE_TOLERANCE:
            return float(k - n) * resolution
    return corner - n * resolution


def compress_point_cloud(points: np.ndarray) -> tuple[int, np.ndarray]:
    """Cartographer's ``CompressedPointCloud`` of (K, 2) or (K, 3) points (metres):
    ``(num_points, point_data int32)``.  One block per run of consecutive points in the same
    1.024 m block, so the order of the points is kept."""
    pts = np.asarray(points, np.float32)
    if pts.ndim != 2:
        raise ParameterError(f"points must be (K, 2) or (K, 3), got shape {pts.shape}")
    if pts.shape[1] == 2:
        pts = np.concatenate([pts, np.zeros((len(pts), 1), np.float32)], axis=1)
    if pts.shape[1] != 3:
        raise ParameterError(f"points must be (K, 2) or (K, 3), got shape {pts.shape}")
    k = len(pts)
    if k == 0:
        return 0, np.zeros(0, np.int32)
    if not np.isfinite(pts).all():
        raise ParameterError("point cloud has non-finite points")
    q = (pts / _POINT_PRECISION).astype(np.float64)          # float32 division, as Cartographer
    raster = np.where(q >= 0, np.floor(q + 0.5), np.ceil(q - 0.5)).astype(np.int64)  # lround
    if np.abs(raster).max() >= _MAX_RASTER:
        raise ParameterError(f"point cloud coordinate beyond {_MAX_RASTER * 0.001:.0f} m")
    block = raster >> _BLOCK_BITS
    local = raster & _BLOCK_MASK
    codes = (local[:, 2] << (2 * _BLOCK_BITS)) | (local[:, 1] << _BLOCK_BITS) | local[:, 0]
    new_run = np.ones(k, bool)
    new_run[1:] = (block[1:] != block[:-1]).any(axis=1)
    starts = np.flatnonzero(new_run)
    lengths = np.diff(np.append(starts, k))
    run_of_point = np.cumsum(new_run) - 1
    out = np.empty(4 * len(starts) + k, np.int64)
    head = starts + 4 * np.arange(len(starts))
    out[head] = lengths
    out[head + 1] = block[starts, 0]
    out[head + 2] = block[starts, 1]
    out[head + 3] = block[starts, 2]
    out[np.arange(k) + 4 * (run_of_point + 1)] = codes
    return k, out.astype(np.int32)


def decompress_point_cloud(num_points: int, point_data: np.ndarray,
                           where: str = "point cloud") -> np.ndarray:
    """(num_points, 3) float32 points of a ``CompressedPointCloud`` (1 mm raster)."""
    data = np.asarray(point_data, np.int64).ravel()
    if num_points < 0:
        raise MapError(f"{where}: point cloud has num_points = {num_points}")
    # Walk the block headers in Python (a few dozen per scan), then gather with numpy.
    values = data.tolist()
    heads = []
    pos = done = 0
    while done < num_points:
        if pos + 4 > len(values):
            raise MapError(f"{where}: point cloud data ends after {done} of {num_points} points")
        count = values[pos]
        if count <= 0 or count > num_points - done or pos + 4 + count > len(values):
            raise MapError(f"{where}: corrupt point cloud block of {count} points at {pos}")
        heads.append(pos)
        pos += 4 + count
        done += count
    if pos != len(values):
        raise MapError(f"{where}: {len(values) - pos} values of point cloud data after "
                       f"{num_points} points")
    if not heads:
        return np.zeros((0, 3), np.float32)
    heads_ = np.array(heads)
    counts = data[heads_]
    is_point = np.ones(len(data), bool)
    is_point[(heads_[:, None] + np.arange(4)).ravel()] = False
    code = data[is_point]
    base = np.repeat(data[heads_[:, None] + np.arange(1, 4)], counts, axis=0) << _BLOCK_BITS
    out = np.empty((num_points, 3), np.int64)
    out[:, 0] = base[:, 0] + (code & _BLOCK_MASK)
    out[:, 1] = base[:, 1] + ((code >> _BLOCK_BITS) & _BLOCK_MASK)
    out[:, 2] = base[:, 2] + (code >> (2 * _BLOCK_BITS))
    return out.astype(np.float32) * _POINT_PRECISION


def hit_points(ranges: np.ndarray, lidar: Any) -> np.ndarray:
    """(K, 2) float32 endpoints, in the sensor frame, of the beams that hit something
    (``range_min <= r < range_max``), in beam order."""
    r = np.asarray(ranges, np.float64)
    hit = np.isfinite(r) & (r >= lidar.range_min) & (r < lidar.range_max)
    a = lidar.angles[hit]
    return np.stack([r[hit] * np.cos(a), r[hit] * np.sin(a)], axis=-1).astype(np.float32)


# ======================================================================================
# Reading
# ======================================================================================
@dataclass(frozen=True, eq=False)
class PbstreamData:
    """What :func:`read_pbstream` gets out of a ``.pbstream``.

    Nodes are sorted by ``(trajectory_id, node_index)``, submaps by
    ``(trajectory_id, submap_index)``; the constraint arrays index into these.

    Attributes:
        path: the file.
        format_version: of the serialization header (2).
        trajectory_ids: sorted ids of every trajectory that has nodes or submaps.
        node_trajectory, node_index: (N,) int32 Cartographer ``NodeId`` of each node.
        node_ticks: (N,) int64 Cartographer time (100 ns since 0001-01-01).
        node_stamps: (N,) float64 Unix seconds of the same.
        node_global_poses: (N, 3) pose of the pose graph (map frame), NaN if missing.
        node_local_poses: (N, 3) ``local_pose`` of the node data (trajectory's local frame).
        node_gravity_alignment: (N, 4) quaternion (x, y, z, w) of the node data.
        node_points: per node, (K, 2) float32 xy of ``filtered_gravity_aligned_point_cloud``
            in the node frame (the gravity alignment's yaw undone; identical for files we
            write, whose alignment is the identity).
        submaps: our :class:`Submap` of each 2D submap: ``pose`` is its global pose from the
            pose graph, ``probability`` the decoded cells (NaN for value 0 and outside
            ``known_cells_box``), row 0 the lowest y, ``grid_origin`` its lower-left corner in
            the trajectory's local frame (see the module docstring).
        submap_ids: (trajectory_id, submap_index) of each submap.
        submap_local_poses: (S, 3) ``Submap2D.local_pose``.
        constraint_submap, constraint_node: (M,) int32 indices into ``submaps`` / the nodes.
        constraint_pose: (M, 3) ``relative_pose``: the node in the submap frame.
        constraint_kind: (M,) int8 ``INTRA_SUBMAP`` / ``INTER_SUBMAP``.
        constraint_weight: (M, 2) translation and rotation weights.
        num_imu, num_odometry, num_fixed_frame_pose, num_landmark: sensor records.
        trajectory_builder_options: raw ``TrajectoryBuilderOptionsWithSensorIds`` of each
            trajectory, in file order.
        sensor_ids: per trajectory, its ``(SensorType, id)`` pairs.
        gravity_constants: ``TrajectoryData.gravity_constant`` by trajectory id.
    """

    path: str
    format_version: int
    trajectory_ids: list[int]
    node_trajectory: np.ndarray
    node_index: np.ndarray
    node_ticks: np.ndarray
    node_stamps: np.ndarray
    node_global_poses: np.ndarray
    node_local_poses: np.ndarray
    node_gravity_alignment: np.ndarray
    node_points: list[np.ndarray]
    submaps: tuple[Submap, ...]
    submap_ids: list[tuple[int, int]]
    submap_local_poses: np.ndarray
    constraint_submap: np.ndarray
    constraint_node: np.ndarray
    constraint_pose: np.ndarray
    constraint_kind: np.ndarray
    constraint_weight: np.ndarray
    num_imu: int = 0
    num_odometry: int = 0
    num_fixed_frame_pose: int = 0
    num_landmark: int = 0
    trajectory_builder_options: tuple[bytes, ...] = ()
    sensor_ids: tuple[tuple[tuple[int, str], ...], ...] = ()
    gravity_constants: dict[int, float] = field(default_factory=dict)

    @property
    def num_nodes(self) -> int:
        return len(self.node_index)

    @property
    def num_submaps(self) -> int:
        return len(self.submaps)

    @property
    def num_constraints(self) -> int:
        return len(self.constraint_kind)

    def constraint_counts(self) -> dict[str, int]:
        return {"INTRA_SUBMAP": int((self.constraint_kind == INTRA_SUBMAP).sum()),
                "INTER_SUBMAP": int((self.constraint_kind == INTER_SUBMAP).sum())}

    def to_grid(self, resolution: float | None = None, threshold_occupied: float = 0.65,
                threshold_free: float = 0.196) -> OccupancyGrid:
        """The submaps rendered in the map frame with their optimised poses
        (:func:`submaps_to_grid` with ``local_poses``)."""
        return submaps_to_grid(self.submaps, resolution, threshold_occupied, threshold_free,
                               local_poses=self.submap_local_poses)


def _decode_grid(grid: Message, where: str) -> tuple[np.ndarray, float, np.ndarray]:
    """Grid2D -> (probability (H, W) in our layout, resolution, grid_origin)."""
    if grid.has(5) and not grid.has(4):
        raise MapError(f"{where}: TSDF submaps are not supported (probability grids only)")
    limits = grid.message(1)
    if limits is None:
        raise MapError(f"{where}: grid has no map limits")
    res = limits.double(1)
    corner = limits.message(2)
    cell_limits = limits.message(3)
    if not (math.isfinite(res) and res > 0):
        raise MapError(f"{where}: grid resolution must be > 0, got {res!r}")
    if corner is None or cell_limits is None:
        raise MapError(f"{where}: grid limits lack max or cell_limits")
    max_x, max_y = corner.double(1), corner.double(2)
    nx, ny = cell_limits.int32(1), cell_limits.int32(2)
    if nx <= 0 or ny <= 0:
        raise MapError(f"{where}: grid has {nx} x {ny} cells")
    if not (math.isfinite(max_x) and math.isfinite(max_y)):
        raise MapError(f"{where}: grid max corner is not finite")
    cells = grid.repeated_varints(2)
    if len(cells) != nx * ny:
        raise MapError(f"{where}: grid has {len(cells)} cells, cell limits say {nx} x {ny}")
    if len(cells) and cells.max() > MAX_VALUE:
        raise MapError(f"{where}: cell value {int(cells.max())} beyond {MAX_VALUE}")
    # cells2d[index y, index x]: index x counts rows down from max.y, index y columns leftwards.
    cells2d = cells.astype(np.uint16).reshape(ny, nx)
    box = grid.message(3)
    if box is not None:
        x0, x1 = max(box.int32(3), 0), min(box.int32(1), nx - 1)
        y0, y1 = max(box.int32(4), 0), min(box.int32(2), ny - 1)
        mask = np.zeros_like(cells2d, bool)
        if x0 <= x1 and y0 <= y1:
            mask[y0:y1 + 1, x0:x1 + 1] = True
        cells2d = np.where(mask, cells2d, np.uint16(UNKNOWN_VALUE))
    min_cost, max_cost = grid.float(6), grid.float(7)
    if min_cost == 0.0 and max_cost == 0.0:  # older files: Cartographer's defaults
        min_cost, max_cost = MIN_PROBABILITY, MAX_PROBABILITY
    else:
        # The file holds floats (0.1f, 0.9f): use the doubles they stand for if so.
        if np.float32(min_cost) == np.float32(MIN_PROBABILITY):
            min_cost = MIN_PROBABILITY
        if np.float32(max_cost) == np.float32(MAX_PROBABILITY):
            max_cost = MAX_PROBABILITY
        if not min_cost < max_cost:
            raise MapError(f"{where}: grid correspondence cost limits {min_cost}, {max_cost}")
    values = cells2d.T[::-1, ::-1]                     # (H = nx, W = ny), row 0 = lowest y
    probability = np.ascontiguousarray(_values_to_probability(values, min_cost, max_cost))
    origin = np.array([_origin_from_corner(max_x, ny, res), _origin_from_corner(max_y, nx, res)])
    if not np.isfinite(origin).all():
        raise MapError(f"{where}: grid limits give a non-finite origin")
    return probability, res, origin


def _options_sensor_ids(options: Message) -> tuple[tuple[int, str], ...]:
    return tuple((s.int32(1), s.string(2)) for s in options.messages(1))


def read_pbstream(path: str | os.PathLike) -> PbstreamData:
    """Read a Cartographer ``.pbstream`` (format version 2) into :class:`PbstreamData`.

    2D probability-grid submaps only (3D submaps and TSDF grids raise :class:`MapError`).
    Sensor data records are counted, not decoded.
    """
    raw, where = _read_file(path)
    records = _split_records(raw, where)
    header = Message(records[0], f"{where}: serialization header")
    version = header.uint(1)
    if version != FORMAT_VERSION:
        hint = (" (legacy layout: convert it with cartographer_migrate_serialization_format)"
                if version == 1 else "")
        raise MapError(f"{where}: unsupported pbstream format version {version}, expected "
                       f"{FORMAT_VERSION}{hint}")

    pose_graph: Message | None = None
    options: list[Message] = []
    submap_msgs: dict[tuple[int, int], tuple[Message, str]] = {}
    node_msgs: dict[tuple[int, int], tuple[Message | None, str]] = {}
    counts = dict.fromkeys((_IMU, _ODOMETRY, _FIXED_FRAME, _LANDMARK), 0)
    gravity: dict[int, float] = {}
    for k, payload in enumerate(records[1:], start=1):
        rec = Message(payload, f"{where}: record {k}")
        for number in rec.fields:
            kind = RECORD_KINDS.get(number)
            if kind is None:
                continue  # a newer record kind: skipped
            rwhere = f"{where}: record {k} ({kind})"
            if number in counts:
                rec._last(number, _WIRE_LEN)   # check the wire type; the content is not needed
                counts[number] += len(rec.fields[number])
                continue
            msg = Message(rec._last(number, _WIRE_LEN), rwhere)
            if number == _POSE_GRAPH:
                if pose_graph is not None:
                    raise MapError(f"{rwhere}: a second pose graph")
                pose_graph = msg
            elif number == _OPTIONS:
                options.extend(msg.messages(1))
            elif number == _SUBMAP:
                sid = msg.message(1)
                key = (sid.int32(1), sid.int32(2)) if sid is not None else (0, 0)
                if key in submap_msgs:
                    raise MapError(f"{rwhere}: submap {key} given twice")
                if msg.has(3) and not msg.has(2):
                    raise MapError(f"{rwhere}: 3D submaps are not supported")
                submap_msgs[key] = (msg, rwhere)
            elif number == _NODE:
                nid = msg.message(1)
                key = (nid.int32(1), nid.int32(2)) if nid is not None else (0, 0)
                if key in node_msgs:
                    raise MapError(f"{rwhere}: node {key} given twice")
                node_msgs[key] = (msg.message(5), rwhere)
            elif number == _TRAJECTORY_DATA:
                gravity[msg.int32(1)] = msg.double(2)
    if pose_graph is None:
        raise MapError(f"{where}: no pose graph record")

    # --- pose graph: trajectories (global poses) -------------------------------------
    node_global: dict[tuple[int, int], tuple[tuple[float, float, float], int]] = {}
    submap_global: dict[tuple[int, int], tuple[float, float, float]] = {}
    for traj in pose_graph.messages(4):
        t = traj.int32(3)
        for node in traj.messages(1):
            node_global[(t, node.int32(7))] = (_pose2d(node.message(5)), node.int64(1))
        for sub in traj.messages(2):
            submap_global[(t, sub.int32(2))] = _pose2d(sub.message(1))

    # --- nodes --------------------------------------------------------------------------
    node_keys = sorted(set(node_msgs) | set(node_global))
    n = len(node_keys)
    node_ticks = np.zeros(n, np.int64)
    global_poses = np.full((n, 3), np.nan)
    local_poses = np.full((n, 3), np.nan)
    gravity_alignment = np.zeros((n, 4))
    gravity_alignment[:, 3] = 1.0
    points: list[np.ndarray] = []
    for i, key in enumerate(node_keys):
        if key in node_global:
            global_poses[i], node_ticks[i] = node_global[key]
        data, nwhere = node_msgs.get(key, (None, where))
        cloud = np.zeros((0, 2), np.float32)
        if data is not None:
            node_ticks[i] = data.int64(1, int(node_ticks[i]))
            q = _quaternion(data.message(2)) if data.has(2) else (0.0, 0.0, 0.0, 1.0)
            gravity_alignment[i] = q
            if data.has(7):
                local_poses[i] = _pose2d(data.message(7))
            pc = data.message(3)
            if pc is not None:
                xyz = decompress_point_cloud(pc.int32(1), pc.repeated_int32(3),
                                             f"{nwhere}: node {key}")
                cloud = xyz[:, :2]
                yaw = _yaw(q)
                if yaw != 0.0:  # gravity-aligned frame -> node frame
                    c, s = math.cos(yaw), math.sin(yaw)
                    cloud = np.stack([c * cloud[:, 0] + s * cloud[:, 1],
                                      -s * cloud[:, 0] + c * cloud[:, 1]], -1).astype(np.float32)
        points.append(np.ascontiguousarray(cloud))
    node_lookup = {key: i for i, key in enumerate(node_keys)}

    # --- submaps ------------------------------------------------------------------------
    submap_keys = sorted(submap_msgs)
    submaps = []
    submap_local = np.zeros((len(submap_keys), 3))
    for j, key in enumerate(submap_keys):
        msg, swhere = submap_msgs[key]
        sub2d = msg.message(2)
        if sub2d is None:
            raise MapError(f"{swhere}: submap {key} has no 2D submap")
        grid = sub2d.message(4)
        if grid is None:
            raise MapError(f"{swhere}: submap {key} has no grid")
        probability, res, origin = _decode_grid(grid, f"{swhere}: submap {key}")
        submap_local[j] = _pose2d(sub2d.message(1))
        if key not in submap_global:
            raise MapError(f"{where}: submap {key} has no pose in the pose graph")
        submaps.append(Submap(pose=np.array(submap_global[key]), resolution=res,
                              grid_origin=origin, probability=probability,
                              num_range_data=sub2d.int32(2), finished=sub2d.bool(3),
                              trajectory=key[0]))
    submap_lookup = {key: j for j, key in enumerate(submap_keys)}

    # --- constraints --------------------------------------------------------------------
    constraints = pose_graph.messages(2)
    m = len(constraints)
    c_submap = np.zeros(m, np.int32)
    c_node = np.zeros(m, np.int32)
    c_pose = np.zeros((m, 3))
    c_kind = np.zeros(m, np.int8)
    c_weight = np.zeros((m, 2))
    for k, con in enumerate(constraints):
        sid, nid = con.message(1), con.message(2)
        skey = (sid.int32(1), sid.int32(2)) if sid is not None else (0, 0)
        nkey = (nid.int32(1), nid.int32(2)) if nid is not None else (0, 0)
        if skey not in submap_lookup:
            raise MapError(f"{where}: constraint {k} refers to submap {skey}, which is not in "
                           "the file")
        if nkey not in node_lookup:
            raise MapError(f"{where}: constraint {k} refers to node {nkey}, which is not in "
                           "the file")
        tag = con.int32(5)
        if tag not in (INTRA_SUBMAP, INTER_SUBMAP):
            raise MapError(f"{where}: constraint {k} has unknown tag {tag}")
        c_submap[k], c_node[k] = submap_lookup[skey], node_lookup[nkey]
        c_pose[k] = _pose2d(con.message(3))
        c_kind[k] = tag
        c_weight[k] = con.double(6), con.double(7)

    trajectory_ids = sorted({t for t, _ in node_keys} | {t for t, _ in submap_keys})
    return PbstreamData(
        path=where,
        format_version=version,
        trajectory_ids=trajectory_ids,
        node_trajectory=np.array([t for t, _ in node_keys], np.int32),
        node_index=np.array([i for _, i in node_keys], np.int32),
        node_ticks=node_ticks,
        node_stamps=ticks_to_unix(node_ticks),
        node_global_poses=global_poses,
        node_local_poses=local_poses,
        node_gravity_alignment=gravity_alignment,
        node_points=points,
        submaps=tuple(submaps),
        submap_ids=submap_keys,
        submap_local_poses=submap_local,
        constraint_submap=c_submap,
        constraint_node=c_node,
        constraint_pose=c_pose,
        constraint_kind=c_kind,
        constraint_weight=c_weight,
        num_imu=counts[_IMU],
        num_odometry=counts[_ODOMETRY],
        num_fixed_frame_pose=counts[_FIXED_FRAME],
        num_landmark=counts[_LANDMARK],
        trajectory_builder_options=tuple(bytes(o.data) for o in options),
        sensor_ids=tuple(_options_sensor_ids(o) for o in options),
        gravity_constants=gravity,
    )


# ======================================================================================
# Writing
# ======================================================================================
def _grid2d(submap: Submap) -> MessageWriter:
    h, w = submap.shape
    if h == 0 or w == 0:
        raise ParameterError(f"submap grid is empty (shape {submap.shape})")
    res = float(submap.resolution)
    values = probability_to_value(submap.probability)       # (H, W), 0 = unknown
    cells2d = values[::-1, ::-1].T                            # [index y, index x]
    ox, oy = (float(v) for v in submap.grid_origin)
    corner = MessageWriter().double(1, _lattice_corner(ox, w * res)).double(
        2, _lattice_corner(oy, h * res))
    limits = (MessageWriter().double(1, res).message(2, corner)
              .message(3, MessageWriter().varint(1, h).varint(2, w)))
    grid = MessageWriter().message(1, limits).packed_varints(2, cells2d.ravel())
    known = cells2d != UNKNOWN_VALUE
    if known.any():
        ys = np.flatnonzero(known.any(axis=1))
        xs = np.flatnonzero(known.any(axis=0))
        grid.message(3, MessageWriter().varint(1, xs[-1]).varint(2, ys[-1])
                     .varint(3, xs[0]).varint(4, ys[0]))
    grid.message(4, MessageWriter())                          # probability_grid_2d {}
    grid.float(6, 1.0 - MAX_PROBABILITY).float(7, 1.0 - MIN_PROBABILITY)
    return grid


def _trajectory_options(pgbm: PoseGraphMap, submaps: list[Submap]) -> MessageWriter:
    """A minimal ``TrajectoryBuilderOptionsWithSensorIds``: one RANGE sensor "scan" and the
    2D builder options that describe the data (ranges, submap size and resolution)."""
    config = pgbm.source.get("config", {}) if isinstance(pgbm.source, dict) else {}
    config = config if isinstance(config, dict) else {}

    def number(key: str, default: float) -> float:
        # The builder's config (PgbmConfig.to_dict) where the map has one.
        v = config.get(key)
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
        return float(v) if ok else default

    lidar = pgbm.lidar
    resolution = submaps[0].resolution if submaps else number("submap_resolution", 0.05)
    # A finished Cartographer submap holds 2 * num_range_data scans.
    most = max((s.num_range_data for s in submaps), default=2)
    num_range_data = int(number("num_range_data", max(1, (most + 1) // 2)))
    missing = number("missing_data_ray_length", lidar.range_max)
    hit = number("hit_probability", 0.55)
    miss = number("miss_probability", 0.49)
    inserter = (MessageWriter().varint(1, _PROBABILITY_GRID_INSERTER_2D)
                .message(2, MessageWriter().double(1, hit).double(2, miss).varint(3, 1)))
    submaps_options = (MessageWriter().varint(1, num_range_data)
                       .message(2, MessageWriter().varint(1, _PROBABILITY_GRID)
                                .float(2, resolution))
                       .message(3, inserter))
    builder_2d = (MessageWriter().float(1, -0.8).float(2, 2.0)           # min_z, max_z
                  .message(11, submaps_options)
                  .float(14, lidar.range_min).float(15, lidar.range_max)
                  .float(16, missing).varint(19, 1))                     # accumulated: 1
    sensor = MessageWriter().varint(1, SENSOR_RANGE).string(2, "scan")
    return (MessageWriter().message(1, sensor)
            .message(2, MessageWriter().message(1, builder_2d)))


def pbstream_records(pgbm: PoseGraphMap) -> list[bytes]:
    """The uncompressed messages :func:`write_pbstream` writes (header first)."""
    if not isinstance(pgbm, PoseGraphMap):
        raise ParameterError(f"write_pbstream: expected a PoseGraphMap, got {type(pgbm).__name__}")
    if not np.isfinite(pgbm.node_poses).all():
        raise ParameterError("node_poses must be finite to be written to a pbstream")
    submaps = list(pgbm.submaps)
    for j, s in enumerate(submaps):
        if not (np.isfinite(s.pose).all() and np.isfinite(s.grid_origin).all()):
            raise ParameterError(f"submap {j}: pose and grid_origin must be finite")
    if not (np.isfinite(pgbm.constraint_pose).all() and np.isfinite(pgbm.constraint_weight).all()):
        raise ParameterError("constraint poses and weights must be finite")
    ticks = unix_to_ticks(float(pgbm.start_time), pgbm.node_stamps)

    node_traj = pgbm.node_trajectory
    submap_traj = np.array([s.trajectory for s in submaps], np.int64)
    trajectory_ids = sorted(set(node_traj.tolist()) | set(submap_traj.tolist()))
    node_index = np.zeros(len(node_traj), np.int64)
    submap_index = np.zeros(len(submaps), np.int64)
    for t in trajectory_ids:
        ids = np.flatnonzero(node_traj == t)
        node_index[ids] = np.arange(len(ids))
        ids = np.flatnonzero(submap_traj == t)
        submap_index[ids] = np.arange(len(ids))

    def submap_id(j: int) -> MessageWriter:
        return MessageWriter().varint(1, submap_traj[j]).varint(2, submap_index[j])

    def node_id(i: int) -> MessageWriter:
        return MessageWriter().varint(1, node_traj[i]).varint(2, node_index[i])

    records = [MessageWriter().varint(1, FORMAT_VERSION).to_bytes()]

    graph = MessageWriter()
    for k in range(len(pgbm.constraint_kind)):
        j, i = int(pgbm.constraint_submap[k]), int(pgbm.constraint_node[k])
        graph.message(2, MessageWriter()
                      .message(1, submap_id(j)).message(2, node_id(i))
                      .message(3, _rigid3d(pgbm.constraint_pose[k]))
                      .varint(5, int(pgbm.constraint_kind[k]))
                      .double(6, pgbm.constraint_weight[k, 0])
                      .double(7, pgbm.constraint_weight[k, 1]))
    for t in trajectory_ids:
        traj = MessageWriter()
        for i in np.flatnonzero(node_traj == t):
            traj.message(1, MessageWriter().varint(1, ticks[i])
                         .message(5, _rigid3d(pgbm.node_poses[i])).varint(7, node_index[i]))
        for j in np.flatnonzero(submap_traj == t):
            traj.message(2, MessageWriter().message(1, _rigid3d(submaps[j].pose))
                         .varint(2, submap_index[j]))
        traj.varint(3, t)
        graph.message(4, traj)
    records.append(MessageWriter().message(_POSE_GRAPH, graph).to_bytes())

    all_options = MessageWriter()
    for t in trajectory_ids:
        all_options.message(1, _trajectory_options(
            pgbm, [s for s, st in zip(submaps, submap_traj) if st == t]))
    records.append(MessageWriter().message(_OPTIONS, all_options).to_bytes())

    for j, s in enumerate(submaps):
        sub2d = (MessageWriter().message(1, _rigid3d(s.pose)).varint(2, s.num_range_data)
                 .varint(3, bool(s.finished)).message(4, _grid2d(s)))
        submap = MessageWriter().message(1, submap_id(j)).message(2, sub2d)
        records.append(MessageWriter().message(_SUBMAP, submap).to_bytes())

    for i in range(len(node_traj)):
        num, data = compress_point_cloud(hit_points(pgbm.node_ranges[i], pgbm.lidar))
        cloud = MessageWriter().varint(1, num).packed_varints(3, data)
        node_data = (MessageWriter().varint(1, ticks[i]).message(2, _identity_quaternion())
                     .message(3, cloud).message(7, _rigid3d(pgbm.node_poses[i])))
        node = MessageWriter().message(1, node_id(i)).message(5, node_data)
        records.append(MessageWriter().message(_NODE, node).to_bytes())

    for t in trajectory_ids:
        data = (MessageWriter().varint(1, t).double(2, 9.8)
                .message(3, _identity_quaternion()))
        records.append(MessageWriter().message(_TRAJECTORY_DATA, data).to_bytes())
    return records


def write_pbstream(pgbm: PoseGraphMap, path: str | os.PathLike) -> Path:
    """Write ``pgbm`` as a Cartographer ``.pbstream`` (format version 2), atomically.

    Contents (see the module docstring): the pose graph (one trajectory per trajectory id,
    node ids and submap ids numbered in order within their trajectory; the constraints with
    their relative poses, weights and tags), one ``TrajectoryBuilderOptionsWithSensorIds`` per
    trajectory (a RANGE sensor ``"scan"``; 2D options with the lidar's ranges, the submap
    resolution and ``num_range_data``), one ``Submap2D`` per submap (local pose = its pose),
    one ``TrajectoryNodeData`` per node (the hit points of its scan, ``range_min <= r <
    range_max``, in the node frame; identity gravity alignment; local pose = its pose) and a
    ``TrajectoryData`` per trajectory (gravity 9.8, identity IMU calibration).  The same map
    always gives the same bytes.  Returns ``path``.
    """
    return write_records(path, pbstream_records(pgbm))
