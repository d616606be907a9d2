"""The :class:`Sequence`: one recorded (or simulated) robot run, and its directory format.

A sequence is what the localization experiments consume: LiDAR scans with their stamps, wheel
odometry, IMU yaw rate and ground truth, all as numpy arrays on one time axis.

Time: every ``*_stamps`` array holds float64 seconds since ``start_time`` (a Unix time in
whole seconds, so that ``start_time + stamp`` is exact to the nanosecond when written to a ROS
bag).  Frames (REP 105): ``gt_poses`` are ``T_map_base`` (the robot base in the map frame),
``odom_poses`` are ``T_odom_base`` (the odometry frame starts wherever the odometry source put
it; the simulator starts it at identity), ``T_base_laser`` places the LiDAR on the base.
Poses are ``[x, y, yaw]`` in metres / radians, yaw in [-pi, pi).

Directory layout written by :func:`save_sequence` (every file written atomically):

* ``meta.yaml``: name, start time, lidar spec, ``T_base_laser``, counts and the free-form
  ``metadata`` (world, seed, map, robot, noise, overlap, ...);
* ``groundtruth.tum``, ``odometry.tum``: ``t x y z qx qy qz qw`` per line (TUM / evo), ``t``
  relative to ``start_time`` and printed with ``repr`` precision so that it reads back exactly;
* ``scans.npz``: ``stamps`` (S,) float64 and ``ranges`` (S, B) float32 (``inf`` = no return),
  a deflate-compressed numpy archive with fixed member dates (the same arrays give the same
  bytes);
* ``imu.txt``: ``t yaw_rate`` per line (rad/s), when the sequence has IMU data.

The simulator adds its world maps and agent tracks beside these (see :mod:`.pipeline`).
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from .. import se2
from .._fileio import atomic_write, write_text_atomic
from ..errors import ParameterError
from ..sensors.lidar import LidarSpec

SEQUENCE_FORMAT = 1
META_FILE = "meta.yaml"
GROUNDTRUTH_FILE = "groundtruth.tum"
ODOMETRY_FILE = "odometry.tum"
SCANS_FILE = "scans.npz"
IMU_FILE = "imu.txt"

# A fixed member date for the npz archives written here (zip cannot store dates before 1980).
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


#: Robot drives a sequence may record (:attr:`Sequence.drive`).
DRIVES = ("holonomic", "differential")


def _float_array(value: Any, name: str, shape_tail: tuple[int, ...],
                 dtype=np.float64) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError):
        raise ParameterError(f"Sequence {name} must be numeric, got "
                             f"{type(value).__name__}") from None
    if arr.size == 0:
        arr = arr.reshape((0, *shape_tail))
    if arr.ndim != 1 + len(shape_tail) or tuple(arr.shape[1:]) != shape_tail:
        want = "(N" + "".join(f", {s}" for s in shape_tail) + ")"
        raise ParameterError(f"Sequence {name} must have shape {want}, got {arr.shape}")
    return arr


def _check_finite(arr: np.ndarray, name: str) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.flatnonzero(bad.reshape(len(arr), -1).any(axis=1))[0])
        raise ParameterError(f"Sequence {name}[{i}] is not finite ({arr[i].tolist()!r})")


def _check_stamps(stamps: np.ndarray, name: str, strict: bool) -> None:
    _check_finite(stamps, name)
    if len(stamps) > 1:
        steps = np.diff(stamps)
        bad = steps <= 0 if strict else steps < 0
        if bad.any():
            i = int(np.flatnonzero(bad)[0]) + 1
            order = "strictly increase" if strict else "not decrease"
            raise ParameterError(
                f"Sequence {name} must {order}: {name}[{i}] = {stamps[i]!r} after "
                f"{stamps[i - 1]!r}"
            )


def _interp_poses(stamps: np.ndarray, poses: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Linear interpolation of (x, y) and of the unwrapped yaw; held at both ends."""
    query = np.asarray(query, np.float64)
    if len(stamps) == 0:
        raise ParameterError("cannot interpolate poses: the sequence has none")
    if len(stamps) == 1:
        return np.repeat(poses[:1], len(query.reshape(-1)), 0).reshape(*query.shape, 3)
    yaw = np.unwrap(poses[:, 2])
    out = np.stack([np.interp(query, stamps, poses[:, 0]), np.interp(query, stamps, poses[:, 1]),
                    np.interp(query, stamps, yaw)], axis=-1)
    out[..., 2] = se2.wrap_angle(out[..., 2])
    return out


#: Poses (x, y, yaw) at given stamps, interpolated as :meth:`Sequence.odometry_at` does.
interp_poses = _interp_poses


@dataclasses.dataclass(frozen=True, eq=False)
class Sequence:
    """One robot run: scans, odometry, IMU, ground truth (numpy arrays, read-only).

    Attributes:
        lidar: beam geometry and range limits of the scans.
        scan_stamps: (S,) float64 seconds since ``start_time``, strictly increasing.
        ranges: (S, B) float32 metres; ``inf`` where the beam has no valid return (nothing
            within ``range_max``, below ``range_min``, or a dropout).
        odom_stamps: (M,) float64 seconds, strictly increasing.
        odom_poses: (M, 3) ``T_odom_base`` [x, y, yaw] (metres, radians).
        gt_stamps: (G,) float64 seconds, strictly increasing (G may be 0: no ground truth).
        gt_poses: (G, 3) ``T_map_base``.
        imu_stamps: (K,) float64 seconds, strictly increasing (K may be 0).
        imu_yaw_rate: (K,) float64 rad/s, angular velocity about the base's z axis.
        T_base_laser: (3,) pose of the LiDAR on the base.
        start_time: Unix time (seconds) of stamp 0; whole seconds keep ROS stamps exact.
        name: a label ("1-2", "intel-corrected", ...).
        metadata: YAML-serialisable dict (world, seed, map, robot, noise, overlap, source...).
    """

    lidar: LidarSpec
    scan_stamps: np.ndarray
    ranges: np.ndarray
    odom_stamps: np.ndarray
    odom_poses: np.ndarray
    gt_stamps: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    gt_poses: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    imu_stamps: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    imu_yaw_rate: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    T_base_laser: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    start_time: float = 0.0
    name: str = "sequence"
    metadata: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.lidar, LidarSpec):
            raise ParameterError(f"Sequence lidar must be a LidarSpec, got "
                                 f"{type(self.lidar).__name__}")
        b = self.lidar.num_beams
        fields = {
            "scan_stamps": _float_array(self.scan_stamps, "scan_stamps", ()),
            "ranges": _float_array(self.ranges, "ranges", (b,), np.float32),
            "odom_stamps": _float_array(self.odom_stamps, "odom_stamps", ()),
            "odom_poses": _float_array(self.odom_poses, "odom_poses", (3,)),
            "gt_stamps": _float_array(self.gt_stamps, "gt_stamps", ()),
            "gt_poses": _float_array(self.gt_poses, "gt_poses", (3,)),
            "imu_stamps": _float_array(self.imu_stamps, "imu_stamps", ()),
            "imu_yaw_rate": _float_array(self.imu_yaw_rate, "imu_yaw_rate", ()),
        }
        for stamps, values in (("scan_stamps", "ranges"), ("odom_stamps", "odom_poses"),
                               ("gt_stamps", "gt_poses"), ("imu_stamps", "imu_yaw_rate")):
            if len(fields[stamps]) != len(fields[values]):
                raise ParameterError(
                    f"Sequence {stamps} and {values} differ in length "
                    f"({len(fields[stamps])} vs {len(fields[values])})"
                )
            _check_stamps(fields[stamps], stamps, strict=True)
        for name in ("odom_poses", "gt_poses", "imu_yaw_rate"):
            _check_finite(fields[name], name)
        for name in ("odom_poses", "gt_poses"):
            # Wrap only the yaws outside [-pi, pi): the others stay bit for bit.
            fields[name] = fields[name].copy()
            yaw = fields[name][:, 2]
            fields[name][:, 2] = np.where((yaw >= -np.pi) & (yaw < np.pi), yaw,
                                          se2.wrap_angle(yaw))
        ranges = fields["ranges"]
        if np.isnan(ranges).any():
            i = int(np.flatnonzero(np.isnan(ranges).any(axis=1))[0])
            raise ParameterError(f"Sequence ranges[{i}] holds NaN (use inf for no return)")
        if (ranges < 0).any():
            i = int(np.flatnonzero((ranges < 0).any(axis=1))[0])
            raise ParameterError(f"Sequence ranges[{i}] holds a negative range")
        tbl = np.asarray(self.T_base_laser, np.float64).reshape(-1)
        if tbl.shape != (3,) or not np.isfinite(tbl).all():
            raise ParameterError(f"Sequence T_base_laser must be three finite numbers, got "
                                 f"{self.T_base_laser!r}")
        fields["T_base_laser"] = tbl
        start = self.start_time
        if isinstance(start, bool) or not isinstance(start, (int, float, np.integer, np.floating)) \
                or not math.isfinite(float(start)):
            raise ParameterError(f"Sequence start_time must be a finite number, got {start!r}")
        for key, arr in fields.items():
            arr = np.ascontiguousarray(arr)
            arr.setflags(write=False)
            object.__setattr__(self, key, arr)
        object.__setattr__(self, "start_time", float(start))
        object.__setattr__(self, "name", str(self.name))
        object.__setattr__(self, "metadata", dict(self.metadata or {}))

    # --- sizes ---------------------------------------------------------------------------
    @property
    def num_scans(self) -> int:
        return int(self.ranges.shape[0])

    @property
    def num_beams(self) -> int:
        return int(self.ranges.shape[1])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last stamp of any stream."""
        stamps = [s for s in (self.scan_stamps, self.odom_stamps, self.gt_stamps, self.imu_stamps)
                  if len(s)]
        if not stamps:
            return 0.0
        return float(max(s[-1] for s in stamps) - min(s[0] for s in stamps))

    @property
    def has_groundtruth(self) -> bool:
        return len(self.gt_stamps) > 0

    @property
    def drive(self) -> str | None:
        """The robot's drive, ``"holonomic"`` or ``"differential"``, from ``metadata["drive"]``
        (the simulator's robot is holonomic, CARMEN's robots differential); None = unknown.
        ``localize`` picks its default filter settings by it."""
        drive = self.metadata.get("drive")
        if drive in DRIVES:
            return drive
        robot = self.metadata.get("robot")
        if isinstance(robot, dict) and "max_lateral_accel" in robot:
            return "holonomic"  # written by the simulator before it recorded the drive
        return None

    # --- poses at given stamps -----------------------------------------------------------
    def odometry_at(self, stamps: Any) -> np.ndarray:
        """``T_odom_base`` (..., 3) at ``stamps`` (...): linear interpolation of x, y and
        yaw (the shorter way round), held constant before the first / after the last sample.
        Exact where a stamp equals an odometry stamp."""
        return _interp_poses(self.odom_stamps, self.odom_poses, stamps)

    def groundtruth_at(self, stamps: Any) -> np.ndarray:
        """``T_map_base`` (..., 3) at ``stamps``, interpolated like :meth:`odometry_at`."""
        if not self.has_groundtruth:
            raise ParameterError(f"sequence {self.name!r} has no ground truth")
        return _interp_poses(self.gt_stamps, self.gt_poses, stamps)

    def scan_odometry(self) -> np.ndarray:
        """(S, 3) odometry pose at each scan stamp (what a localization filter is fed)."""
        return self.odometry_at(self.scan_stamps)

    def scan_groundtruth(self) -> np.ndarray:
        """(S, 3) ground-truth base pose at each scan stamp."""
        return self.groundtruth_at(self.scan_stamps)

    def odom_twists(self) -> np.ndarray:
        """(M, 3) base-frame velocity ``(vx, vy, wz)`` of each odometry sample: the motion
        from the previous sample divided by the time step (zero for the first)."""
        twist = np.zeros_like(self.odom_poses)
        if len(self.odom_poses) > 1:
            delta = np.asarray(se2.between(self.odom_poses[:-1], self.odom_poses[1:]))
            twist[1:] = delta / np.diff(self.odom_stamps)[:, None]
        return twist

    def scan_points(self, i: int, frame: str = "laser") -> np.ndarray:
        """(n, 2) endpoints of the valid beams of scan ``i`` in the ``laser`` frame or, with
        ``frame="map"``, in the map frame through the ground truth."""
        r = self.ranges[i].astype(np.float64)
        ok = np.isfinite(r)
        a = self.lidar.angles[ok]
        pts = np.stack([r[ok] * np.cos(a), r[ok] * np.sin(a)], -1)
        if frame == "laser":
            return pts
        if frame != "map":
            raise ParameterError(f"frame must be 'laser' or 'map', got {frame!r}")
        pose = se2.compose(self.groundtruth_at(self.scan_stamps[i]), self.T_base_laser)
        return np.asarray(se2.transform_points(pose, pts))

    def replace(self, **changes: Any) -> Sequence:
        return dataclasses.replace(self, **changes)

    def __repr__(self) -> str:
        return (f"Sequence({self.name!r}: {self.num_scans} scans x {self.num_beams} beams, "
                f"{len(self.odom_stamps)} odometry, {len(self.gt_stamps)} ground truth, "
                f"{len(self.imu_stamps)} IMU samples, {self.duration:.2f} s)")


# --------------------------------------------------------------------------------------
# TUM trajectories
# --------------------------------------------------------------------------------------
def format_tum(stamps: np.ndarray, poses: np.ndarray) -> str:
    """TUM lines ``t x y z qx qy qz qw``; numbers in ``repr`` precision (exact round trip)."""
    half = 0.5 * np.asarray(poses[:, 2], np.float64)
    qz, qw = np.sin(half), np.cos(half)
    lines = [
        f"{float(t)!r} {float(x)!r} {float(y)!r} 0.0 0.0 0.0 {float(z)!r} {float(w)!r}\n"
        for t, x, y, z, w in zip(stamps, poses[:, 0], poses[:, 1], qz, qw)
    ]
    return "# t x y z qx qy qz qw\n" + "".join(lines)


def read_tum(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM trajectory: ``(stamps (N,), poses (N, 3) [x, y, yaw])``.

    The yaw is the heading of the quaternion's rotation projected on the plane.  Blank lines
    and ``#`` comments are skipped.

    Raises:
        ParameterError: a line without 8 numbers, a non-finite value or stamps that do not
            increase (the message names the file and line).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParameterError(f"{path}: trajectory file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"{path}: cannot read the trajectory ({exc})") from None
    stamps: list[float] = []
    poses: list[tuple[float, float, float]] = []
    last = -math.inf
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        if len(fields) != 8:
            raise ParameterError(f"{path}:{lineno}: expected 8 fields (t x y z qx qy qz qw), "
                                 f"found {len(fields)}")
        try:
            t, x, y, _, qx, qy, qz, qw = (float(f) for f in fields)
        except ValueError:
            raise ParameterError(f"{path}:{lineno}: not a number in {line!r}") from None
        if not all(math.isfinite(v) for v in (t, x, y, qx, qy, qz, qw)):
            raise ParameterError(f"{path}:{lineno}: pose or stamp is not finite ({line!r})")
        if t <= last:
            raise ParameterError(f"{path}:{lineno}: stamp {t!r} does not come after {last!r}")
        last = t
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        stamps.append(t)
        poses.append((x, y, yaw))
    return np.asarray(stamps, np.float64), np.asarray(poses, np.float64).reshape(-1, 3)


# --------------------------------------------------------------------------------------
# Deterministic npz
# --------------------------------------------------------------------------------------
def npz_bytes(arrays: dict[str, np.ndarray], compress: bool = True) -> bytes:
    """A ``.npz`` archive (readable by ``np.load``) with fixed member dates and order, so the
    same arrays always give the same bytes (``np.savez`` stamps the current time)."""
    buf = io.BytesIO()
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(buf, "w", compression=method) as zf:
        for key, arr in arrays.items():
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE)
            info.compress_type = method
            info.external_attr = 0o644 << 16
            member = io.BytesIO()
            np.lib.format.write_array(member, np.ascontiguousarray(arr), allow_pickle=False)
            zf.writestr(info, member.getvalue(), compresslevel=1 if compress else None)
    return buf.getvalue()


def write_npz(path: str | os.PathLike, arrays: dict[str, np.ndarray],
              compress: bool = True) -> None:
    with atomic_write(path) as f:
        f.write(npz_bytes(arrays, compress))


def read_npz(path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in keys if k not in z.files]
            if missing:
                raise ParameterError(f"{path}: missing array(s) {missing} (has {z.files})")
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise ParameterError(f"{path}: file not found") from None
    except ParameterError:
        raise
    except Exception as exc:  # zipfile / numpy format errors
        raise ParameterError(f"{path}: not a readable numpy archive ({exc})") from None


# --------------------------------------------------------------------------------------
# Sequence directories
# --------------------------------------------------------------------------------------
def _plain(value: Any) -> Any:
    """numpy scalars / arrays / tuples -> plain Python for YAML."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def dump_yaml(data: dict) -> str:
    import yaml

    return yaml.safe_dump(_plain(data), sort_keys=False, default_flow_style=None, width=100)


def make_sequence_dir(path: str | os.PathLike) -> Path:
    """``path`` as a directory (created with its parents), or a one-line error."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ParameterError(f"{path}: exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"{path}: cannot create the sequence directory "
                             f"({exc.strerror or exc})") from None
    return path


def save_sequence(seq: Sequence, path: str | os.PathLike) -> Path:
    """Write ``seq`` into the directory ``path`` (created if needed; see the module
    docstring).  Existing files of the same names are replaced atomically; ``meta.yaml``
    comes last, so a directory with a ``meta.yaml`` is complete.  Returns ``path``."""
    if not isinstance(seq, Sequence):
        raise ParameterError(f"save_sequence: expected a Sequence, got {type(seq).__name__}")
    path = make_sequence_dir(path)
    write_npz(path / SCANS_FILE, {"stamps": seq.scan_stamps, "ranges": seq.ranges})
    write_text_atomic(path / ODOMETRY_FILE, format_tum(seq.odom_stamps, seq.odom_poses))
    files = [SCANS_FILE, ODOMETRY_FILE]
    if seq.has_groundtruth:
        write_text_atomic(path / GROUNDTRUTH_FILE, format_tum(seq.gt_stamps, seq.gt_poses))
        files.append(GROUNDTRUTH_FILE)
    if len(seq.imu_stamps):
        lines = "".join(f"{float(t)!r} {float(w)!r}\n"
                        for t, w in zip(seq.imu_stamps, seq.imu_yaw_rate))
        write_text_atomic(path / IMU_FILE, "# t yaw_rate\n" + lines)
        files.append(IMU_FILE)
    meta = {
        "format": SEQUENCE_FORMAT,
        "name": seq.name,
        "start_time": seq.start_time,
        "duration": seq.duration,
        "counts": {"scans": seq.num_scans, "beams": seq.num_beams,
                   "odometry": len(seq.odom_stamps), "groundtruth": len(seq.gt_stamps),
                   "imu": len(seq.imu_stamps)},
        "lidar": seq.lidar.to_dict(),
        "T_base_laser": seq.T_base_laser,
        "files": files + [f for f in seq.metadata.get("files", []) if f not in files],
        **{k: v for k, v in seq.metadata.items() if k != "files"},
    }
    write_text_atomic(path / META_FILE, dump_yaml(meta))
    return path


_META_KEYS = ("format", "name", "start_time", "duration", "counts", "lidar", "T_base_laser")


def load_sequence_dir(path: str | os.PathLike) -> Sequence:
    """Read a sequence directory written by :func:`save_sequence`."""
    import yaml

    path = Path(path)
    meta_path = path / META_FILE
    if not meta_path.is_file():
        raise ParameterError(f"{path}: not a sequence directory (no {META_FILE})")
    try:
        meta = yaml.safe_load(meta_path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ParameterError(f"{meta_path}: not valid YAML ({first})") from None
    if not isinstance(meta, dict):
        raise ParameterError(f"{meta_path}: expected a mapping of sequence fields")
    if meta.get("format") != SEQUENCE_FORMAT:
        raise ParameterError(f"{meta_path}: field 'format' must be {SEQUENCE_FORMAT}, got "
                             f"{meta.get('format')!r}")
    if "lidar" not in meta:
        raise ParameterError(f"{meta_path}: missing field 'lidar'")
    try:
        lidar = LidarSpec.from_dict(meta["lidar"], where=f"{meta_path}: lidar")
    except TypeError as exc:
        raise ParameterError(f"{meta_path}: field 'lidar' is malformed ({exc})") from None
    scans = read_npz(path / SCANS_FILE, ("stamps", "ranges"))
    odom_t, odom_p = read_tum(path / ODOMETRY_FILE)
    gt_t, gt_p = (read_tum(path / GROUNDTRUTH_FILE) if (path / GROUNDTRUTH_FILE).exists()
                  else (np.zeros(0), np.zeros((0, 3))))
    imu_t, imu_w = np.zeros(0), np.zeros(0)
    if (path / IMU_FILE).exists():
        try:
            imu = np.loadtxt(path / IMU_FILE, comments="#", ndmin=2, dtype=np.float64)
        except ValueError as exc:
            raise ParameterError(f"{path / IMU_FILE}: malformed ({exc})") from None
        if imu.size and imu.shape[1] != 2:
            raise ParameterError(f"{path / IMU_FILE}: expected 2 columns (t yaw_rate), found "
                                 f"{imu.shape[1]}")
        imu = imu.reshape(-1, 2)
        imu_t, imu_w = imu[:, 0], imu[:, 1]
    metadata = {k: v for k, v in meta.items() if k not in _META_KEYS}
    try:
        return Sequence(
            lidar=lidar, scan_stamps=scans["stamps"], ranges=scans["ranges"],
            odom_stamps=odom_t, odom_poses=odom_p, gt_stamps=gt_t, gt_poses=gt_p,
            imu_stamps=imu_t, imu_yaw_rate=imu_w,
            T_base_laser=meta.get("T_base_laser", [0.0, 0.0, 0.0]),
            start_time=meta.get("start_time", 0.0), name=meta.get("name", path.name),
            metadata=metadata,
        )
    except ParameterError as exc:
        raise ParameterError(f"{path}: {exc}") from None
