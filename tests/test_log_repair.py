"""Real logs as they are: stamp repairs, CARMEN beam geometry, every laser message type, and
the one-line errors of logs that cannot be read (hand-written logs with known answers)."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings

import numpy as np
import pytest

from ogm2pgbm_jax.errors import Ogm2PgbmError
from ogm2pgbm_jax.sim import load_carmen
from ogm2pgbm_jax.sim.carmen import carmen_beam_geometry
from ogm2pgbm_jax.sim.repair import clean_ranges, repair_stamps

T0 = 1_134_860_000.0   # a Unix time of the era of the Radish logs


# --------------------------------------------------------------------------------------
# repair_stamps
# --------------------------------------------------------------------------------------
def test_increasing_stamps_are_kept_bit_for_bit():
    t = T0 + np.cumsum(np.random.default_rng(0).uniform(0.01, 0.3, 200))
    out, keep, counts = repair_stamps(t)
    np.testing.assert_array_equal(out, t)
    np.testing.assert_array_equal(keep, np.arange(200))
    assert not any(counts.values())


def test_a_swapped_pair_keeps_the_file_order_and_interpolates_one_stamp():
    t = T0 + np.array([0.0, 1.0, 3.0, 2.0, 4.0, 5.0])
    out, keep, counts = repair_stamps(t)
    # The longest run in order is 0 1 2 4 5 (records 0, 1, 3, 4, 5): record 2 lies between
    # records 1 and 3 and gets the stamp half way.
    np.testing.assert_array_equal(out, T0 + np.array([0.0, 1.0, 1.5, 2.0, 4.0, 5.0]))
    assert len(keep) == 6 and counts["out_of_order_stamps"] == 1


def test_garbage_stamps_are_interpolated_not_collapsed():
    t = np.array([T0, T0 + 1, 1.19877e-71, T0 + 3, -5.0, T0 + 5])
    out, keep, counts = repair_stamps(t)
    np.testing.assert_array_equal(out, T0 + np.arange(6.0))
    assert counts["implausible_stamps"] == 2 and counts["out_of_order_stamps"] == 0


def test_coarse_stamps_are_spread_at_the_rate_between_distinct_values():
    # Four records per printed value, 4 s apart: one record per second.
    t = np.repeat(T0 + np.array([0.0, 4.0, 8.0]), 4)
    out, _, counts = repair_stamps(t)
    np.testing.assert_array_equal(out, T0 + np.arange(12.0))
    assert counts["repeated_stamps_spread"] == 9


def test_exact_duplicates_are_dropped_and_different_content_is_kept():
    t = T0 + np.array([0.0, 1.0, 1.0, 2.0, 2.0])
    dup = np.array([False, False, True, False, False])   # record 4 differs from record 3
    out, keep, counts = repair_stamps(t, dup)
    np.testing.assert_array_equal(keep, [0, 1, 3, 4])
    np.testing.assert_array_equal(out, T0 + np.array([0.0, 1.0, 2.0, 3.0]))
    assert counts["exact_duplicates_dropped"] == 1 and counts["repeated_stamps_spread"] == 1


def test_a_wrong_first_stamp_is_extrapolated_by_the_period():
    out, _, counts = repair_stamps(T0 + np.array([9.0, 1.0, 2.0, 3.0]))
    np.testing.assert_array_equal(out, T0 + np.array([0.0, 1.0, 2.0, 3.0]))
    assert counts["out_of_order_stamps"] == 1


def test_repaired_stamps_always_increase():
    rng = np.random.default_rng(3)
    for _ in range(50):
        t = T0 + np.cumsum(rng.uniform(0.0, 0.2, 300))     # steps of 0 included
        for i in rng.integers(0, 299, 6):
            t[i], t[i + 1] = t[i + 1], t[i]
        t[rng.integers(0, 300, 2)] = rng.choice([0.0, -1.0, 1e-71, np.nan])
        out, keep, _ = repair_stamps(np.round(t, 1))
        assert np.all(np.diff(out) > 0) and len(keep) == 300


def test_no_plausible_stamp_is_an_error():
    with pytest.raises(Ogm2PgbmError, match="log.x: no finite stamp"):
        repair_stamps(np.array([np.nan, np.inf]), what="log.x")


def test_clean_ranges_counts_every_kind():
    r = np.array([[1.0, np.nan, 0.0, -2.0, 0.01, 12.0, np.inf, 5.0]])
    out, counts = clean_ranges(r, 0.05, 10.0)
    np.testing.assert_array_equal(out, np.float32([[1.0] + [np.inf] * 6 + [5.0]]))
    assert counts == {"nan_ranges": 1, "nonpositive_ranges": 2, "below_min_ranges": 1,
                      "over_max_ranges": 1}


# --------------------------------------------------------------------------------------
# CARMEN
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("n,first,last", [(180, -90.0, 89.0), (181, -90.0, 90.0),
                                          (360, -90.0, 89.5), (361, -90.0, 90.0),
                                          (400, -50.0, 49.75), (401, -50.0, 50.0),
                                          (91, -90.0, 90.0)])
def test_carmen_beam_geometry(n, first, last):
    start, inc = carmen_beam_geometry(n)
    np.testing.assert_allclose(np.degrees([start, start + (n - 1) * inc]), [first, last],
                               atol=1e-9)


def _flaser(kind, ranges, pose, ts, logger=None, odom=None):
    odom = pose if odom is None else odom
    fields = [kind, str(len(ranges))] + [repr(float(r)) if np.isfinite(r) else str(r)
                                         for r in ranges]
    fields += [repr(float(v)) for v in (*pose, *odom)]
    fields += [ts if isinstance(ts, str) else repr(float(ts)), "host",
               repr(float(ts if logger is None else logger)) if not isinstance(logger, str)
               else logger]
    return " ".join(fields)


def _odom(pose, ts):
    ts = ts if isinstance(ts, str) else repr(float(ts))
    return " ".join(["ODOM", *(repr(float(v)) for v in pose), "0", "0", "0", ts, "host", ts])


def _log(tmp_path, lines, name="x.log"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def _load(path, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        seq = load_carmen(path, **kw)
    return seq, [str(w.message) for w in caught]


def _scans(n_scans, beams=180, dt=0.2):
    poses = [(0.1 * i, 0.0, 0.01 * i) for i in range(n_scans)]
    ranges = [2.0 + 0.001 * i + 0.01 * np.arange(beams) for i in range(n_scans)]
    stamps = [T0 + 0.123 + dt * i for i in range(n_scans)]
    return poses, ranges, stamps


def test_coarse_ipc_stamps_use_the_precise_logger_stamps(tmp_path):
    poses, ranges, stamps = _scans(406)
    lines = [_flaser("FLASER", r, p, f"{t:.6g}", logger=t - T0 + 0.5)
             for r, p, t in zip(ranges, poses, stamps)]
    seq, warned = _load(_log(tmp_path, lines))
    assert seq.num_scans == 406 and seq.metadata["source"]["stamp_field"] == "logger_ts"
    # (0.2 s steps up to the float64 rounding of the test's own stamps near 1.1e9 s)
    np.testing.assert_allclose(np.diff(seq.scan_stamps), 0.2, atol=1e-6)
    assert warned == []


def test_coarse_stamps_everywhere_are_spread_and_reported(tmp_path):
    poses, ranges, stamps = _scans(406)
    lines = [_flaser("FLASER", r, p, f"{t:.6g}", logger=f"{t:.6g}")
             for r, p, t in zip(ranges, poses, stamps)]
    lines += [_odom(p, f"{t + 0.05:.6g}") for p, t in zip(poses, stamps)]
    path = _log(tmp_path, lines)
    seq, warned = _load(path)
    assert seq.num_scans == 406 and np.all(np.diff(seq.scan_stamps) > 0)
    counts = seq.metadata["source"]["repairs"]["scan"]
    assert counts["repeated_stamps_spread"] == 406 - len({f"{t:.6g}" for t in stamps})
    # The odometry comes with the scans (their own fields), not from stamps 10^4 s coarse.
    np.testing.assert_array_equal(seq.odom_stamps, seq.scan_stamps)
    np.testing.assert_array_equal(seq.odom_poses[:, :2], np.array(poses)[:, :2])
    assert len(warned) == 1 and warned[0].startswith(f"{path}: repaired while loading: ")
    assert "repeated scan stamps spread" in warned[0] and "\n" not in warned[0]


def test_garbage_odom_stamps_are_repaired_and_reported(tmp_path):
    poses, ranges, stamps = _scans(20)
    lines = []
    for i, (r, p, t) in enumerate(zip(ranges, poses, stamps)):
        lines.append(_odom(p, {5: "1.19877e-71", 9: "-3.5"}.get(i, repr(t - 0.01))))
        lines.append(_flaser("FLASER", r, p, t))
    seq, warned = _load(_log(tmp_path, lines))
    assert len(seq.odom_stamps) == 20 and seq.metadata["source"]["odometry"] == "ODOM"
    assert seq.metadata["source"]["repairs"]["odometry"]["implausible_stamps"] == 2
    # The repaired ODOM stamps fall between their neighbours (0.2 s apart).
    odom_abs = seq.odom_stamps + seq.start_time
    np.testing.assert_allclose(odom_abs[[5, 9]], [stamps[5] - 0.01, stamps[9] - 0.01],
                               atol=1e-6)
    assert len(warned) == 1 and "2 implausible odometry stamps interpolated" in warned[0]


def test_swapped_stamps_keep_the_file_order(tmp_path):
    poses, ranges, stamps = _scans(40)
    file_stamps = list(stamps)
    for i in (3, 11, 20, 31):
        file_stamps[i], file_stamps[i + 1] = file_stamps[i + 1], file_stamps[i]
    lines = [_flaser("FLASER", r, p, t) for r, p, t in zip(ranges, poses, file_stamps)]
    seq, warned = _load(_log(tmp_path, lines))
    np.testing.assert_array_equal(seq.gt_poses, poses)       # pose i at scan i
    assert seq.metadata["source"]["repairs"]["scan"]["out_of_order_stamps"] == 4
    np.testing.assert_allclose(seq.scan_stamps + seq.start_time, stamps, atol=1e-6)
    assert len(warned) == 1 and "4 out-of-order scan stamps interpolated" in warned[0]


def test_exact_duplicate_lines_are_dropped_and_other_types_counted(tmp_path):
    poses, ranges, stamps = _scans(5)
    lines = [_flaser("FLASER", r, p, t) for r, p, t in zip(ranges, poses, stamps)]
    lines.insert(2, lines[1])
    lines += ["NEFF 3", "SYNC 1 2 3", "TRUEPOS 0 0 0 0 0 0 1 h 1"]
    seq, warned = _load(_log(tmp_path, lines))
    src = seq.metadata["source"]
    assert seq.num_scans == 5 and src["repairs"]["scan"]["exact_duplicates_dropped"] == 1
    assert src["skipped_messages"] == {"NEFF": 1, "SYNC": 1, "TRUEPOS": 1}
    assert len(warned) == 1 and "1 exact duplicate scan dropped" in warned[0]


def test_nan_and_negative_readings_become_no_return(tmp_path):
    poses, ranges, stamps = _scans(3, beams=181)
    ranges[1][[4, 7]] = [np.nan, -1.0]
    lines = [_flaser("FLASER", r, p, t) for r, p, t in zip(ranges, poses, stamps)]
    seq, warned = _load(_log(tmp_path, lines))
    assert np.isinf(seq.ranges[1, [4, 7]]).all() and np.isfinite(seq.ranges[0]).all()
    counts = seq.metadata["source"]["repairs"]["ranges"]
    assert counts["nan_ranges"] == 1 and counts["nonpositive_ranges"] == 1
    assert math.degrees(seq.lidar.angles[-1]) == pytest.approx(90.0, abs=1e-9)
    assert len(warned) == 1


def test_a_log_whose_beam_count_changes_is_refused_at_the_line(tmp_path):
    poses, ranges, stamps = _scans(4)
    ranges[2] = 2.0 + 0.01 * np.arange(181)
    lines = ["# comment"] + [_flaser("FLASER", r, p, t) for r, p, t in zip(ranges, poses, stamps)]
    with pytest.raises(Ogm2PgbmError) as e:
        load_carmen(_log(tmp_path, lines))
    msg = str(e.value)
    assert msg.startswith(f"{tmp_path / 'x.log'}:4: FLASER has 181 readings") and "line 2" in msg
    assert "\n" not in msg


def test_rawlaser_log_takes_odometry_from_odom_lines(tmp_path):
    lines = []
    for i in range(6):
        t = T0 + 0.1 * i
        lines.append(_odom((0.05 * i, 0, 0), t - 0.02))
        fields = ["RAWLASER1", "0", "-1.5", "3.0", "0.75", "20.0", "0.01", "0", "5"]
        fields += ["1.0", "2.0", "20.0", "3.0", "4.0", "0", repr(t), "host", repr(t)]
        lines.append(" ".join(fields))
    lines.insert(0, "PARAM robot_frontlaser_offset 0.25 nohost 0")
    seq, _ = _load(_log(tmp_path, lines))
    assert seq.metadata["source"]["laser"] == "RAWLASER1" and not seq.has_groundtruth
    np.testing.assert_allclose(seq.lidar.angles, [-1.5, -0.75, 0.0, 0.75, 1.5])
    assert np.isinf(seq.ranges[:, 2]).all()                 # 20 m = the given maximum range
    np.testing.assert_array_equal(seq.T_base_laser, [0.25, 0.0, 0.0])
    assert len(seq.odom_stamps) == 6
    # Without ODOM lines a pose-less laser stream has no odometry: one line.
    with pytest.raises(Ogm2PgbmError, match="RAWLASER1 scans carry no pose and the log has no "
                                            "ODOM line"):
        load_carmen(_log(tmp_path, [ln for ln in lines if not ln.startswith("ODOM")], "r.log"))


def test_rear_laser_faces_backwards(tmp_path):
    poses, ranges, stamps = _scans(3)
    lines = ["PARAM robot_rearlaser_offset -0.3 nohost 0"]
    lines += [_flaser("RLASER", r, p, t) for r, p, t in zip(ranges, poses, stamps)]
    seq, _ = _load(_log(tmp_path, lines))
    np.testing.assert_allclose(seq.T_base_laser[:2], [-0.3, 0.0], atol=1e-12)
    assert math.cos(seq.T_base_laser[2]) == pytest.approx(-1.0, abs=1e-12)
    # With a front laser in the same log, the front one is read and the rear one skipped.
    lines += [_flaser("FLASER", r, p, t + 0.01) for r, p, t in zip(ranges, poses, stamps)]
    seq, _ = _load(_log(tmp_path, lines, "both.log"))
    assert seq.metadata["source"]["laser"] == "FLASER"
    assert seq.metadata["source"]["skipped_messages"] == {"RLASER": 3}


def test_sequence_info_prints_the_repairs(tmp_path):
    poses, ranges, stamps = _scans(12)
    stamps[5], stamps[6] = stamps[6], stamps[5]
    path = _log(tmp_path, [_flaser("FLASER", r, p, t) for r, p, t in zip(ranges, poses, stamps)])
    run = subprocess.run([sys.executable, "-m", "ogm2pgbm_jax", "sequence", "info", str(path)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "repairs     1 out-of-order scan stamps interpolated" in run.stdout
    assert run.stderr.count("repaired while loading") == 1
    bad = _log(tmp_path, ["ODOM 0 0 0 0 0 0 1.0 host 1.0"], "empty.log")
    run = subprocess.run([sys.executable, "-m", "ogm2pgbm_jax", "sequence", "info", str(bad)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert run.stderr.strip().count("\n") == 0 and "no laser scan in the log" in run.stderr
