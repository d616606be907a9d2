"""CARMEN logs (``.log``, ``.clf``, optionally gzipped) as a :class:`~.sequence.Sequence`.

Messages read (one per line, space-separated; ``#`` lines are comments):

* ``FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta ipc_ts host logger_ts``: a front
  laser scan with the robot's pose (in the *corrected* logs the SLAM-corrected reference
  pose) and its odometry; ``RLASER`` the same for the rear laser (mounted facing backwards at
  ``robot_rearlaser_offset``).  The beams follow CARMEN's ``carmen_laser_get_fov`` /
  ``carmen_laser_get_angle_increment``: 180 / 181 beams every 1 deg, 360 / 361 every 0.5 deg,
  both from -90 deg; 400 / 401 every 0.25 deg from -50 deg; any other count spans 180 deg
  from -90 deg (``pi / (n - 1)``).
* ``ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r_1 .. r_n
  m e_1 .. e_m laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv forward_safety
  side_safety turn_axis ipc_ts host logger_ts``: a scan with its own geometry and the laser's
  and the robot's poses;
* ``RAWLASER1`` .. ``RAWLASER4 type start_angle fov resolution max_range accuracy
  remission_mode n r_1 .. r_n m e_1 .. e_m ipc_ts host logger_ts``: a scan without a pose
  (laser 1 is the front laser);
* ``ODOM x y theta tv rv accel ipc_ts host logger_ts``: odometry;
* ``PARAM robot_frontlaser_offset v`` (also ``_side_offset``, ``_angular_offset``) and
  ``PARAM robot_rearlaser_offset v``: the laser's mounting on the robot.

One laser stream is read, the first present of ROBOTLASER1, FLASER, RAWLASER1, RLASER,
RAWLASER2..4; every other message type is skipped and counted (``skipped_messages``).

Repairs (:mod:`.repair`; counted in ``metadata["source"]["repairs"]`` and reported in one
warning line): each stream keeps its file order (the logger's order); exact duplicate records
are dropped; implausible stamps (garbage such as ``1.19877e-71``, negative ones) and stamps out
of order are interpolated between their neighbours; runs of equal stamps (stamps printed with
6 significant digits, ``1.13486e+09``) are spread evenly.  The stamp field (``ipc_ts`` or
``logger_ts``) with more distinct values among the scans is used for every stream.  Where the
scan stamps needed repair and the scans carry odometry fields (FLASER / RLASER), the odometry
comes from those fields, which are synchronous with the scans by construction.  The corrected
Radish logs' ``ODOM ... 0 pippo 0`` lines (stamp exactly 0, a copy of the previous scan's
pose) are skipped and counted (``odom_zero_stamp_lines``), not reported as a repair.

The sequence: scans at their stamps; ground truth = the scan poses (FLASER ``x y theta``,
ROBOTLASER1 ``robot_*``; none for RAWLASER); odometry = the ODOM lines, else the scans'
odometry fields; no IMU.  ``range_max``: the given ``max_range``, else the message's
``max_range``, else the largest reading when it occurs on 10 beams or more (the scanner's "no
return" value, 81.83 m in ``intel``, 50 m in ``aces``), else the largest reading.  NaN,
readings <= 0 and readings at or above the no-return value become ``inf`` (counted).
``start_time`` is the whole second of the first stamp.
"""

from __future__ import annotations

import gzip
import math
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .. import se2
from ..errors import ParameterError
from ..sensors.lidar import LidarSpec
from .repair import clean_ranges, repair_stamps, warn_repairs
from .sequence import Sequence

#: Laser message types in the order one is chosen when a log holds several.
LASER_PRIORITY = ("ROBOTLASER1", "FLASER", "RAWLASER1", "RLASER", "RAWLASER2", "RAWLASER3",
                  "RAWLASER4")
_OLD_LASERS = ("FLASER", "RLASER")
_RAW_LASERS = ("RAWLASER1", "RAWLASER2", "RAWLASER3", "RAWLASER4")


class _Scan(NamedTuple):
    line: int
    ipc: float
    logger: float
    ranges: list[float]
    geom: tuple[int, float, float, float | None]   # n, start, increment, max range
    pose: tuple[float, float, float] | None
    odom: tuple[float, float, float] | None
    laser_pose: tuple[float, float, float] | None  # ROBOTLASER1: the laser on the map


def carmen_beam_geometry(n: int) -> tuple[float, float]:
    """``(angle_min, angle_increment)`` of an ``n``-beam FLASER / RLASER scan, by CARMEN's
    ``carmen_laser_get_fov`` / ``carmen_laser_get_angle_increment``."""
    if n in (180, 181):
        return -math.pi / 2, math.pi / 180.0
    if n in (360, 361):
        return -math.pi / 2, math.pi / 360.0
    if n in (400, 401):
        return -math.radians(50.0), math.pi / 720.0
    return -math.pi / 2, math.pi / (n - 1) if n > 1 else math.pi


def _open_text(path: Path):
    with open(path, "rb") as f:
        magic = f.read(2)
    if magic == b"\x1f\x8b":
        return gzip.open(path, "rt", encoding="utf-8", errors="replace")
    return open(path, encoding="utf-8", errors="replace")


def _floats(tokens: list[str], where: str, what: str) -> list[float]:
    try:
        return [float(t) for t in tokens]
    except ValueError:
        bad = next(t for t in tokens if not _is_float(t))
        raise ParameterError(f"{where}: {what}: {bad!r} is not a number") from None


def _is_float(t: str) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False


def _finite_pose(vals: list[float], where: str, what: str) -> tuple[float, float, float]:
    if not all(math.isfinite(v) for v in vals):
        raise ParameterError(f"{where}: {what} is not finite ({' '.join(map(str, vals))})")
    return vals[0], vals[1], vals[2]


def _count(tokens: list[str], i: int, where: str, kind: str, what: str) -> int:
    if len(tokens) <= i or not tokens[i].isdigit():
        raise ParameterError(f"{where}: {kind} needs {what} in field {i + 1}")
    return int(tokens[i])


def _parse_old(tokens: list[str], where: str, lineno: int) -> _Scan:
    kind = tokens[0]
    n = _count(tokens, 1, where, kind, "a beam count")
    need = n + 11
    if len(tokens) != need:
        raise ParameterError(f"{where}: {kind} with {n} readings needs {need} fields, found "
                             f"{len(tokens)}")
    vals = _floats(tokens[2:2 + n + 7], where, kind)
    logger = _floats([tokens[-1]], where, f"{kind} logger timestamp")[0]
    pose = _finite_pose(vals[n:n + 3], where, f"{kind} pose")
    opose = _finite_pose(vals[n + 3:n + 6], where, f"{kind} odometry pose")
    start, inc = carmen_beam_geometry(n)
    return _Scan(lineno, vals[n + 6], logger, vals[:n], (n, start, inc, None), pose, opose, None)


def _parse_new(tokens: list[str], where: str, lineno: int) -> _Scan:
    kind = tokens[0]
    raw = kind.startswith("RAWLASER")
    n = _count(tokens, 8, where, kind, "a beam count")
    m = _count(tokens, 9 + n, where, kind, f"a remission count after its {n} readings")
    need = n + m + (13 if raw else 24)
    if len(tokens) != need:
        raise ParameterError(f"{where}: {kind} with {n} readings and {m} remissions needs {need} "
                             f"fields, found {len(tokens)}")
    head = _floats(tokens[2:7], where, kind)
    ranges = _floats(tokens[9:9 + n], where, kind)
    ipc = _floats([tokens[-3]], where, f"{kind} timestamp")[0]
    logger = _floats([tokens[-1]], where, f"{kind} logger timestamp")[0]
    geom = (n, head[0], head[2], head[3])
    if raw:
        return _Scan(lineno, ipc, logger, ranges, geom, None, None, None)
    tail = _floats(tokens[10 + n + m:10 + n + m + 6], where, kind)
    lpose = _finite_pose(tail[0:3], where, f"{kind} laser pose")
    rpose = _finite_pose(tail[3:6], where, f"{kind} robot pose")
    return _Scan(lineno, ipc, logger, ranges, geom, rpose, rpose, lpose)


def _laser_on_robot(scan: _Scan) -> tuple[float, float, float]:
    x, y = se2.relative_position(np.asarray(scan.pose, np.float64),
                                 np.asarray(scan.laser_pose, np.float64))
    return (float(x), float(y), math.remainder(scan.laser_pose[2] - scan.pose[2], 2 * math.pi))


def load_carmen(path: str | os.PathLike, max_range: float | None = None,
                name: str | None = None) -> Sequence:
    """Read a CARMEN log (module docstring), repairing what a real log gets wrong.

    Raises:
        ParameterError: unreadable file, a laser / ODOM line with the wrong number of fields
            or a non-number, a non-finite pose, a scan whose beam geometry differs from the
            first one's, no laser record at all, a pose-less laser stream without ODOM lines,
            or no plausible stamp; the message names the file and, where one is at fault,
            the line.
    """
    path = Path(path)
    if not path.is_file():
        raise ParameterError(f"{path}: CARMEN log not found")
    if max_range is not None and not (max_range > 0 and math.isfinite(max_range)):
        raise ParameterError(f"max_range must be > 0 m, got {max_range!r}")
    lasers: dict[str, list[_Scan]] = {k: [] for k in LASER_PRIORITY}
    odom: list[tuple[int, float, float, tuple[float, float, float]]] = []
    params: dict[str, float] = {}
    skipped: dict[str, int] = {}
    zero_odom = 0
    try:
        f = _open_text(path)
        with f:
            for lineno, line in enumerate(f, 1):
                tokens = line.split()
                if not tokens or tokens[0].startswith("#"):
                    continue
                kind = tokens[0]
                where = f"{path}:{lineno}"
                if kind in _OLD_LASERS:
                    lasers[kind].append(_parse_old(tokens, where, lineno))
                elif kind == "ROBOTLASER1" or kind in _RAW_LASERS:
                    lasers[kind].append(_parse_new(tokens, where, lineno))
                elif kind == "ODOM":
                    if len(tokens) != 10:
                        raise ParameterError(f"{where}: ODOM needs 10 fields, found {len(tokens)}")
                    vals = _floats(tokens[1:8], where, "ODOM")
                    logger = _floats([tokens[9]], where, "ODOM logger timestamp")[0]
                    if vals[6] == 0.0 and logger == 0.0:  # "ODOM ... 0 pippo 0" copies
                        zero_odom += 1
                        continue
                    odom.append((lineno, vals[6], logger, _finite_pose(vals[0:3], where,
                                                                       "ODOM pose")))
                elif kind == "PARAM" and len(tokens) >= 3 and tokens[1].startswith("robot_") \
                        and "laser" in tokens[1]:
                    if _is_float(tokens[2]):
                        params[tokens[1]] = float(tokens[2])
                else:
                    skipped[kind] = skipped.get(kind, 0) + 1
    except ParameterError:
        raise
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise ParameterError(f"{path}: cannot read the log ({exc})") from None
    present = [k for k in LASER_PRIORITY if lasers[k]]
    if not present:
        raise ParameterError(f"{path}: no laser scan in the log (no FLASER, RLASER, ROBOTLASER1 "
                             "or RAWLASER1..4 line)")
    kind = present[0]
    scans = lasers[kind]
    for other in present[1:]:
        skipped[other] = len(lasers[other])
    first = scans[0]
    for s in scans[1:]:
        if s.geom[:3] != first.geom[:3]:
            what = "readings" if s.geom[0] != first.geom[0] else "beam angles"
            raise ParameterError(
                f"{path}:{s.line}: {kind} has {s.geom[0]} {what} from {s.geom[1]:g} rad in steps "
                f"of {s.geom[2]:g} rad, the first scan (line {first.line}) {first.geom[0]} from "
                f"{first.geom[1]:g} in steps of {first.geom[2]:g}: a log must keep one beam "
                "geometry")
    has_pose = first.pose is not None
    if not has_pose and not odom:
        raise ParameterError(f"{path}: {kind} scans carry no pose and the log has no ODOM line: "
                             "no odometry")

    # Stamps: the field with more distinct values among the scans, for every stream.
    ipc = np.array([s.ipc for s in scans], np.float64)
    logger = np.array([s.logger for s in scans], np.float64)
    use_logger = len(np.unique(logger[np.isfinite(logger)])) > len(np.unique(ipc[np.isfinite(ipc)]))
    stamp_field = "logger_ts" if use_logger else "ipc_ts"
    ranges_all = np.array([s.ranges for s in scans], np.float64)
    raw_ts = logger if use_logger else ipc
    same = np.zeros(len(scans), bool)
    same[1:] = [scans[i].ranges == scans[i - 1].ranges and scans[i].pose == scans[i - 1].pose
                for i in range(1, len(scans))]
    scan_t, keep, scan_counts = repair_stamps(raw_ts, same, what=f"{path}: {kind} stamps")
    scans = [scans[i] for i in keep]
    ranges_all = ranges_all[keep]
    repairs: dict[str, dict[str, int]] = {"scan": scan_counts}
    scan_stamps_repaired = any(scan_counts[k] for k in ("implausible_stamps",
                                                         "out_of_order_stamps",
                                                         "repeated_stamps_spread"))
    odom_src = "ODOM"
    if odom and not (scan_stamps_repaired and has_pose):
        o_raw = np.array([o[2] if use_logger else o[1] for o in odom], np.float64)
        o_pose = np.array([o[3] for o in odom], np.float64)
        o_same = np.zeros(len(odom), bool)
        o_same[1:] = [odom[i][3] == odom[i - 1][3] for i in range(1, len(odom))]
        odom_t, o_keep, odom_counts = repair_stamps(o_raw, o_same, what=f"{path}: ODOM stamps")
        odom_p = o_pose[o_keep]
        repairs["odometry"] = odom_counts
    else:
        odom_t = scan_t
        odom_p = np.array([s.odom for s in scans], np.float64)
        odom_src = ("scan odometry fields (the scan stamps needed repair)" if odom
                    else "scan odometry fields")

    # Ranges: the no-return value, then everything without a valid return -> inf.
    n, angle_min, inc, rmax_msg = first.geom
    saturation = None
    if max_range is not None:
        rmax = float(max_range)
        saturation = rmax
    elif rmax_msg is not None and rmax_msg > 0:
        rmax = float(rmax_msg)
        saturation = rmax
    else:
        finite = ranges_all[np.isfinite(ranges_all)]
        top = float(finite.max()) if finite.size else 1.0
        rmax = top if top > 0 else 1.0
        if int(np.sum(ranges_all == top)) >= 10:
            saturation = top
    out, range_counts = clean_ranges(ranges_all, 0.0, rmax, saturation=saturation)
    repairs["ranges"] = range_counts
    extra = (["odometry taken from the scans' odometry fields (synchronous with the scans)"]
             if odom_src.startswith("scan odometry fields (") else [])
    warn_repairs(str(path), repairs, extra)

    period = float(np.median(np.diff(scan_t))) if len(scan_t) > 1 else 0.0
    lidar = LidarSpec(num_beams=int(n), angle_min=float(angle_min), angle_increment=float(inc),
                      range_min=0.0, range_max=rmax,
                      scan_time=period if period > 0 else 1.0, name=f"carmen:{kind}")
    if kind == "ROBOTLASER1":
        tbl = _laser_on_robot(first)
    elif kind == "RLASER":
        tbl = (params.get("robot_rearlaser_offset", 0.0),
               params.get("robot_rearlaser_side_offset", 0.0),
               math.remainder(math.pi + params.get("robot_rearlaser_angular_offset", 0.0),
                              2 * math.pi))
    else:
        tbl = (params.get("robot_frontlaser_offset", 0.0),
               params.get("robot_frontlaser_side_offset", 0.0),
               params.get("robot_frontlaser_angular_offset", 0.0))
    t0 = math.floor(min(scan_t[0], odom_t[0]))
    gt_t = scan_t - t0 if has_pose else np.zeros(0)
    gt_p = np.array([s.pose for s in scans], np.float64) if has_pose else np.zeros((0, 3))
    stem = path.name
    for suffix in (".gz", ".log", ".clf"):
        stem = stem[: -len(suffix)] if stem.endswith(suffix) else stem
    return Sequence(
        lidar=lidar, scan_stamps=scan_t - t0, ranges=out, odom_stamps=odom_t - t0,
        odom_poses=odom_p, gt_stamps=gt_t, gt_poses=gt_p, T_base_laser=np.asarray(tbl),
        start_time=t0, name=name or stem,
        metadata={"drive": "differential",  # the robots of the CARMEN logs
                  "source": {"format": "carmen", "file": str(path), "laser": kind,
                             "messages": sorted(set(present) | ({"ODOM"} if odom else set())),
                             "stamp_field": stamp_field, "odometry": odom_src,
                             "groundtruth": ("scan poses (corrected reference poses)"
                                             if has_pose else None),
                             "repairs": repairs, "skipped_messages": skipped,
                             "odom_zero_stamp_lines": zero_odom}},
    )
