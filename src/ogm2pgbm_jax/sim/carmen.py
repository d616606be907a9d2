"""CARMEN logs (``.log``, ``.clf``, optionally gzipped) as a :class:`~.sequence.Sequence`.

Messages read (one per line, space-separated; ``#`` lines are comments):

* ``FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta ipc_ts host logger_ts``: a front
  laser scan, ``n`` beams from -90 deg in steps of 180 deg / n, with the robot's pose (in the
  *corrected* logs, the SLAM-corrected reference pose) and its odometry;
* ``ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r_1 .. r_n
  m e_1 .. e_m laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv forward_safety
  side_safety turn_axis ipc_ts host logger_ts``: a scan with its own geometry, and the laser and
  robot poses;
* ``ODOM x y theta tv rv accel ipc_ts host logger_ts``: odometry;
* ``PARAM robot_frontlaser_offset v``: the laser's forward offset on the robot.

Everything else (``NEFF``, ``SYNC``, ``RAWLASER*``, other ``PARAM``) is skipped.  Quirks of
the corrected Radish logs: after every FLASER comes an ``ODOM ... 0 pippo 0`` line stamped
0, which is skipped (stamp 0 = not a measurement); ODOM stamps are not monotonic, so odometry
is ordered by stamp and a repeated stamp keeps its first line.

The sequence: scans at their ``ipc_ts``; ground truth = the scan poses (FLASER ``x y theta``,
ROBOTLASER1 ``robot_*``); odometry = the ODOM lines, or the scans' odometry fields in a log
without any; no IMU.  ``range_max``: the given ``max_range``, else the largest reading when it
occurs on 10 beams or more (the scanner's "no return" value, 81.83 m in ``intel``, 50 m in
``aces``; those beams become ``inf``), else the largest reading.  Readings <= 0 are invalid.
``start_time`` is the whole second of the first stamp.
"""

from __future__ import annotations

import gzip
import math
import os
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..sensors.lidar import LidarSpec
from .sequence import Sequence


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


def load_carmen(path: str | os.PathLike, max_range: float | None = None,
                name: str | None = None) -> Sequence:
    """Read a CARMEN log (module docstring).

    Raises:
        ParameterError: unreadable file, a FLASER / ROBOTLASER1 / ODOM line with the wrong
            number of fields or a non-number, a non-finite pose, scans of different beam
            geometry, or no scan at all; the message names the file and the line.
    """
    path = Path(path)
    if not path.is_file():
        raise ParameterError(f"{path}: CARMEN log not found")
    if max_range is not None and not (max_range > 0 and math.isfinite(max_range)):
        raise ParameterError(f"max_range must be > 0 m, got {max_range!r}")
    scans: list[tuple[float, list[float], tuple, tuple, tuple]] = []  # ts, ranges, geom, pose, odom
    odom: list[tuple[float, float, float, float]] = []
    laser_offset = 0.0
    tbl_robotlaser = None
    kinds: set[str] = set()
    try:
        f = _open_text(path)
        with f:
            for lineno, line in enumerate(f, 1):
                tokens = line.split()
                if not tokens or tokens[0].startswith("#"):
                    continue
                kind = tokens[0]
                where = f"{path}:{lineno}"
                if kind == "FLASER":
                    if len(tokens) < 2 or not tokens[1].isdigit():
                        raise ParameterError(f"{where}: FLASER needs a beam count, got "
                                             f"{tokens[1:2]}")
                    n = int(tokens[1])
                    need = n + 11
                    if len(tokens) != need:
                        raise ParameterError(f"{where}: FLASER with {n} readings needs {need} "
                                             f"fields, found {len(tokens)}")
                    vals = _floats(tokens[2:2 + n + 7], where, "FLASER")
                    ranges = vals[:n]
                    pose = _finite_pose(vals[n:n + 3], where, "FLASER pose")
                    opose = _finite_pose(vals[n + 3:n + 6], where, "FLASER odometry pose")
                    ts = vals[n + 6]
                    geom = (n, -math.pi / 2, math.pi / n, None)
                    scans.append((ts, ranges, geom, pose, opose))
                    kinds.add("FLASER")
                elif kind == "ROBOTLASER1":
                    if len(tokens) < 10 or not tokens[8].isdigit():
                        raise ParameterError(f"{where}: ROBOTLASER1 needs a beam count in field 9")
                    n = int(tokens[8])
                    if len(tokens) < 10 + n or not tokens[9 + n].isdigit():
                        raise ParameterError(f"{where}: ROBOTLASER1 with {n} readings has no "
                                             f"remission count in field {10 + n}")
                    m = int(tokens[9 + n])
                    need = n + m + 24
                    if len(tokens) != need:
                        raise ParameterError(f"{where}: ROBOTLASER1 with {n} readings and {m} "
                                             f"remissions needs {need} fields, found {len(tokens)}")
                    head = _floats(tokens[2:7], where, "ROBOTLASER1")
                    ranges = _floats(tokens[9:9 + n], where, "ROBOTLASER1")
                    tail = _floats(tokens[10 + n + m:10 + n + m + 12], where, "ROBOTLASER1")
                    lpose = _finite_pose(tail[0:3], where, "ROBOTLASER1 laser pose")
                    rpose = _finite_pose(tail[3:6], where, "ROBOTLASER1 robot pose")
                    ts = float(_floats([tokens[-3]], where, "ROBOTLASER1 timestamp")[0])
                    start, fov, res, rmax = head[0], head[1], head[2], head[3]
                    del fov  # the beams are start_angle + i * resolution
                    geom = (n, start, res, rmax)
                    if tbl_robotlaser is None:
                        dx, dy = lpose[0] - rpose[0], lpose[1] - rpose[1]
                        c, s = math.cos(rpose[2]), math.sin(rpose[2])
                        tbl_robotlaser = (c * dx + s * dy, -s * dx + c * dy,
                                          math.remainder(lpose[2] - rpose[2], 2 * math.pi))
                    scans.append((ts, ranges, geom, rpose, rpose))
                    kinds.add("ROBOTLASER1")
                elif kind == "ODOM":
                    if len(tokens) != 10:
                        raise ParameterError(f"{where}: ODOM needs 10 fields, found {len(tokens)}")
                    vals = _floats(tokens[1:8], where, "ODOM")
                    ts = vals[6]
                    if ts == 0.0:   # the corrected logs' "ODOM ... 0 pippo 0" duplicates
                        continue
                    pose = _finite_pose(vals[0:3], where, "ODOM pose")
                    odom.append((ts, *pose))
                elif kind == "PARAM" and len(tokens) >= 3 \
                        and tokens[1] == "robot_frontlaser_offset":
                    laser_offset = _floats([tokens[2]], where, "PARAM")[0]
    except ParameterError:
        raise
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise ParameterError(f"{path}: cannot read the log ({exc})") from None
    if not scans:
        raise ParameterError(f"{path}: no FLASER or ROBOTLASER1 scan in the log")
    geoms = {s[2][:3] for s in scans}
    if len(geoms) != 1 or len({len(s[1]) for s in scans}) != 1:
        raise ParameterError(f"{path}: scans of different geometry ({sorted(geoms)[:3]}...)")
    n, angle_min, inc, rmax_msg = scans[0][2]
    ts = np.array([s[0] for s in scans], np.float64)
    ranges = np.array([s[1] for s in scans], np.float64)
    gt = np.array([s[3] for s in scans], np.float64)
    scan_odom = np.array([s[4] for s in scans], np.float64)
    order = np.argsort(ts, kind="stable")
    ts, ranges, gt, scan_odom = ts[order], ranges[order], gt[order], scan_odom[order]
    keep = np.concatenate([[True], np.diff(ts) > 0])
    dropped = int((~keep).sum())
    ts, ranges, gt, scan_odom = ts[keep], ranges[keep], gt[keep], scan_odom[keep]

    if max_range is not None:
        rmax = float(max_range)
        invalid = ranges >= rmax
    elif rmax_msg is not None and rmax_msg > 0:
        rmax = float(rmax_msg)
        invalid = ranges >= rmax
    else:
        top = float(ranges.max())
        saturated = int(np.sum(ranges >= top)) >= 10
        rmax = top if top > 0 else 1.0
        invalid = ranges >= top if saturated else np.zeros(ranges.shape, bool)
    invalid |= ranges <= 0
    out = np.where(invalid, np.inf, ranges).astype(np.float32)
    period = float(np.median(np.diff(ts))) if len(ts) > 1 else 0.0
    lidar = LidarSpec(num_beams=int(n), angle_min=float(angle_min), angle_increment=float(inc),
                      range_min=0.0, range_max=rmax,
                      scan_time=period if period > 0 else 1.0,
                      name=f"carmen:{'/'.join(sorted(kinds))}")
    if odom:
        o = np.array(odom, np.float64)
        o = o[np.argsort(o[:, 0], kind="stable")]
        o = o[np.concatenate([[True], np.diff(o[:, 0]) > 0])]
        odom_t, odom_p, odom_src = o[:, 0], o[:, 1:], "ODOM"
    else:
        odom_t, odom_p, odom_src = ts, scan_odom, "scan odometry fields"
    t0 = math.floor(min(ts[0], odom_t[0]))
    tbl = tbl_robotlaser if tbl_robotlaser is not None else (laser_offset, 0.0, 0.0)
    stem = path.name
    for suffix in (".gz", ".log", ".clf"):
        stem = stem[: -len(suffix)] if stem.endswith(suffix) else stem
    return Sequence(
        lidar=lidar, scan_stamps=ts - t0, ranges=out, odom_stamps=odom_t - t0, odom_poses=odom_p,
        gt_stamps=ts - t0, gt_poses=gt, T_base_laser=np.asarray(tbl), start_time=t0,
        name=name or stem,
        metadata={"drive": "differential",  # the robots of the CARMEN logs
                  "source": {"format": "carmen", "file": str(path), "messages": sorted(kinds),
                             "odometry": odom_src, "duplicate_scan_stamps_dropped": dropped,
                             "groundtruth": "scan poses (corrected reference poses)"}},
    )
