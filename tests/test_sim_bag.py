"""Sequences through ROS bags (ROS 1 and ROS 2 MCAP) and CARMEN logs."""

import gzip
import math

import numpy as np
import pytest
from conftest import SHARED_DATA
from test_sim_sequence import make_sequence

from ogm2pgbm_jax.errors import Ogm2PgbmError
from ogm2pgbm_jax.sim import load_carmen, load_sequence, read_sequence_bag, write_sequence_bag

CARMEN = SHARED_DATA / "lidar" / "carmen_corrected"
needs_carmen = pytest.mark.skipif(not (CARMEN / "intel-corrected.log.gz").exists(),
                                  reason="../shared/data not present")


def f32(x):
    return np.asarray(x, np.float64).astype(np.float32)


@pytest.mark.parametrize("name", ["run.bag", "run.mcap"])
def test_round_trip_keeps_every_stamp_range_and_pose(tmp_path, name):
    seq = make_sequence(n=40)
    write_sequence_bag(seq, tmp_path / name)
    back = load_sequence(tmp_path / name)
    assert back.start_time == seq.start_time
    for field in ("scan_stamps", "odom_stamps", "gt_stamps", "imu_stamps"):
        np.testing.assert_array_equal(getattr(back, field), getattr(seq, field))
    np.testing.assert_array_equal(back.ranges, seq.ranges)            # float32, inf kept
    for field in ("odom_poses", "gt_poses"):
        a, b = getattr(back, field), getattr(seq, field)
        np.testing.assert_array_equal(f32(a[:, :2]), f32(b[:, :2]))
        assert np.abs(np.remainder(a[:, 2] - b[:, 2] + math.pi, 2 * math.pi) - math.pi).max() \
            < 1e-6
    np.testing.assert_array_equal(f32(back.imu_yaw_rate), f32(seq.imu_yaw_rate))
    np.testing.assert_allclose(back.T_base_laser, seq.T_base_laser, atol=1e-12)
    lid, lid0 = back.lidar, seq.lidar
    assert lid.num_beams == lid0.num_beams
    for f in ("angle_min", "angle_increment", "range_min", "range_max", "scan_time"):
        assert np.float32(getattr(lid, f)) == np.float32(getattr(lid0, f))


def test_bags_are_reproducible(tmp_path):
    seq = make_sequence()
    write_sequence_bag(seq, tmp_path / "a.bag")
    write_sequence_bag(seq, tmp_path / "b.bag")
    assert (tmp_path / "a.bag").read_bytes() == (tmp_path / "b.bag").read_bytes()


def test_odometry_from_tf_when_the_topic_is_absent(tmp_path):
    seq = make_sequence()
    write_sequence_bag(seq, tmp_path / "r.bag", topics={"odom": "/wheel_odom"})
    back = read_sequence_bag(tmp_path / "r.bag")          # /odom absent: odom -> base_link TF
    np.testing.assert_array_equal(back.odom_stamps, seq.odom_stamps)
    np.testing.assert_allclose(back.odom_poses[:, :2], seq.odom_poses[:, :2], atol=1e-12)
    assert back.metadata["source"]["topics"]["odom"] == "/tf"


def test_bag_without_the_named_topics(tmp_path):
    seq = make_sequence()
    write_sequence_bag(seq, tmp_path / "r.bag", topics={"scan": "/front_laser"})
    with pytest.raises(Ogm2PgbmError) as e:
        read_sequence_bag(tmp_path / "r.bag")
    msg = str(e.value)
    assert "no sensor_msgs/LaserScan topic '/scan'" in msg and "/front_laser" in msg
    assert "\n" not in msg
    # Named explicitly, it reads.
    assert read_sequence_bag(tmp_path / "r.bag", scan_topic="/front_laser").num_scans == 30
    with pytest.raises(Ogm2PgbmError, match="bag not found"):
        read_sequence_bag(tmp_path / "none.bag")


# --------------------------------------------------------------------------------------
# CARMEN
# --------------------------------------------------------------------------------------
def _flaser_lines(path):
    with gzip.open(path, "rt") as f:
        return [t for t in (line.split() for line in f) if t and t[0] == "FLASER"]


def _assert_poses(got, want):
    """x, y bit for bit; the yaw up to its wrap into [-pi, pi)."""
    got, want = np.asarray(got), np.asarray(want)
    np.testing.assert_array_equal(got[:, :2], want[:, :2])
    np.testing.assert_allclose(np.angle(np.exp(1j * (got[:, 2] - want[:, 2]))), 0, atol=1e-12)


def _first_flaser(path):
    return _flaser_lines(path)[0]


@needs_carmen
@pytest.mark.parametrize("name,scans", [("intel", 910), ("aces", 440)])
def test_carmen_logs_load(name, scans):
    path = CARMEN / f"{name}-corrected.log.gz"
    seq = load_sequence(path)
    assert seq.num_scans == scans and seq.num_beams == 180
    assert seq.drive == "differential"  # the logs' robots; localize picks nav2's settings
    np.testing.assert_allclose(np.degrees(seq.lidar.angles[[0, 1, -1]]), [-90.0, -89.0, 89.0],
                               atol=1e-9)
    # Reference poses: the first FLASER line's pose fields, in ground truth.
    t = _first_flaser(path)
    n = int(t[1])
    np.testing.assert_array_equal(seq.gt_poses[0], [float(v) for v in t[2 + n:5 + n]])
    assert seq.start_time + seq.scan_stamps[0] == float(t[-3])
    np.testing.assert_array_equal(seq.ranges[0][:5], np.float32([float(v) for v in t[2:7]]))
    np.testing.assert_array_equal(seq.gt_stamps, seq.scan_stamps)
    # The scans keep the file's order: every FLASER pose, line by line.
    flaser = _flaser_lines(path)
    _assert_poses(seq.gt_poses, [[float(v) for v in t[2 + n:5 + n]] for t in flaser])
    # Stamps: strictly increasing; the file's own wherever the file's are in order, and the
    # number changed is the number of stamps the log has out of order (counted, reported).
    file_ts = np.array([float(t[-3]) for t in flaser])
    got = seq.scan_stamps + seq.start_time
    assert np.all(np.diff(seq.scan_stamps) > 0)
    changed = int(np.sum(got != file_ts))
    repairs = seq.metadata["source"]["repairs"]["scan"]
    assert changed == repairs["out_of_order_stamps"] <= np.sum(np.diff(file_ts) <= 0)
    if changed == 0:
        # Odometry from the timestamped ODOM lines, in time order.
        assert seq.metadata["source"]["odometry"] == "ODOM"
        assert len(seq.odom_stamps) > 5 * scans and np.all(np.diff(seq.odom_stamps) > 0)
    else:
        # The scan stamps needed repair: odometry from the scans' own fields.
        _assert_poses(seq.odom_poses, [[float(v) for v in t[5 + n:8 + n]] for t in flaser])
    # No-return beams (the scanner's saturation value) are inf, and counted.
    assert np.isinf(seq.ranges).any() and np.isfinite(seq.ranges).mean() > 0.95
    assert repairs is not None and seq.metadata["source"]["repairs"]["ranges"][
        "over_max_ranges"] == int(np.isinf(seq.ranges).sum())


SYNTH = """# a synthetic log
PARAM robot_frontlaser_offset 0.1 nohost 0
ODOM 0 0 0 0 0 0 0.5 host 0.5
ODOM 0.1 0 0 0 0 0 1.0 host 1.0
ODOM 0.1 0 0 0 0 0 0 pippo 0
FLASER 4 1.0 2.0 3.0 50.0 0.05 0.0 0.1 0.05 0.0 0.1 1.01 host 1.01
NEFF 4
ODOM 0.2 0 0.1 0 0 0 1.5 host 1.5
FLASER 4 1.5 2.5 3.5 4.5 0.15 0.0 0.1 0.15 0.0 0.1 1.51 host 1.51
"""


def test_synthetic_carmen_log(tmp_path):
    path = tmp_path / "s.log"
    path.write_text(SYNTH)
    seq = load_carmen(path)
    assert seq.num_scans == 2 and seq.num_beams == 4
    # CARMEN's rule for a beam count it does not know: 180 deg from -90 deg, pi / (n - 1).
    np.testing.assert_allclose(seq.lidar.angles, -np.pi / 2 + np.arange(4) * np.pi / 3)
    # Stamp-0 ODOM lines are skipped; the others give the odometry.
    np.testing.assert_array_equal(seq.odom_stamps + seq.start_time, [0.5, 1.0, 1.5])
    np.testing.assert_array_equal(seq.gt_poses, [[0.05, 0.0, 0.1], [0.15, 0.0, 0.1]])
    assert seq.T_base_laser[0] == 0.1
    # No saturation value (the largest reading occurs once): every reading is valid.
    assert np.isfinite(seq.ranges).all() and seq.lidar.range_max == 50.0
    seq = load_carmen(path, max_range=4.0)
    assert np.isinf(seq.ranges[0, 3]) and np.isinf(seq.ranges[1, 3])


@pytest.mark.parametrize("bad,msg", [
    ("FLASER 4 1.0 2.0 3.0 0.05 0.0 0.1 0.05 0.0 0.1 1.01 host 1.01",
     "s.log:6: FLASER with 4 readings needs 15 fields, found 14"),
    ("FLASER 4 1.0 2.0 3.0 4.0 nan 0.0 0.1 0.05 0.0 0.1 1.01 host 1.01",
     "s.log:6: FLASER pose is not finite (nan 0.0 0.1)"),
    ("ODOM 0.2 0 0.1 0 0 1.5 host 1.5", "s.log:6: ODOM needs 10 fields, found 9"),
    ("FLASER 4 1.0 x 3.0 4.0 0.05 0.0 0.1 0.05 0.0 0.1 1.01 host 1.01",
     "s.log:6: FLASER: 'x' is not a number"),
])
def test_bad_carmen_lines_name_file_and_line(tmp_path, bad, msg):
    lines = SYNTH.splitlines()
    lines[5] = bad
    path = tmp_path / "s.log"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(Ogm2PgbmError) as e:
        load_carmen(path)
    assert str(e.value).endswith(msg) and "\n" not in str(e.value)


def test_carmen_without_scans(tmp_path):
    path = tmp_path / "e.log"
    path.write_text("ODOM 0 0 0 0 0 0 0.5 host 0.5\n")
    with pytest.raises(Ogm2PgbmError, match="e.log: no laser scan in the log"):
        load_carmen(path)


def _robotlaser(ranges, robot, offset, ts):
    """A ROBOTLASER1 line: start -1 rad, 0.5 rad steps, max range 8 m, no remissions; the
    laser ``offset`` metres ahead of the robot pose."""
    x, y, th = robot
    lx, ly = x + offset * np.cos(th), y + offset * np.sin(th)
    fields = ["ROBOTLASER1", "0", "-1.0", "1.5", "0.5", "8.0", "0.01", "0", str(len(ranges))]
    fields += [repr(float(r)) for r in ranges] + ["0"]
    fields += [repr(float(v)) for v in (lx, ly, th, x, y, th)]
    fields += ["0.3", "0.0", "0.5", "0.2", "0.0", repr(ts), "host", repr(ts)]
    return " ".join(fields)


def test_synthetic_robotlaser1_log(tmp_path):
    path = tmp_path / "r.log"
    lines = [_robotlaser([1.0, 2.0, 8.0, 3.0], (1.0, 2.0, np.pi / 2), 0.2, 10.25),
             _robotlaser([1.5, 0.0, 2.5, 3.5], (1.5, 2.0, np.pi / 2), 0.2, 10.5)]
    path.write_text("\n".join(lines) + "\n")
    seq = load_carmen(path)
    assert seq.num_scans == 2 and seq.num_beams == 4
    np.testing.assert_allclose(seq.lidar.angles, [-1.0, -0.5, 0.0, 0.5])
    assert seq.lidar.range_max == 8.0
    # Readings at the maximum range and readings <= 0 are no return.
    np.testing.assert_array_equal(seq.ranges, np.float32([[1.0, 2.0, np.inf, 3.0],
                                                          [1.5, np.inf, 2.5, 3.5]]))
    # Ground truth = the robot poses; the laser's pose on the base from the first line.
    np.testing.assert_array_equal(seq.gt_poses, [[1.0, 2.0, np.pi / 2], [1.5, 2.0, np.pi / 2]])
    np.testing.assert_allclose(seq.T_base_laser, [0.2, 0.0, 0.0], atol=1e-12)
    assert seq.start_time == 10 and list(seq.scan_stamps) == [0.25, 0.5]
    # Without ODOM lines the odometry is the scans' pose fields.
    np.testing.assert_array_equal(seq.odom_poses, seq.gt_poses)
    # A line with a field missing names the file and the line.
    path.write_text(lines[0] + "\n" + lines[1].rsplit(" ", 1)[0] + "\n")
    with pytest.raises(Ogm2PgbmError) as e:
        load_carmen(path)
    assert str(e.value).endswith("r.log:2: ROBOTLASER1 with 4 readings and 0 remissions needs "
                                 "28 fields, found 27") and "\n" not in str(e.value)


def test_bag_header_stamps_out_of_order_are_repaired_in_recording_order(tmp_path, monkeypatch):
    """Two scans whose header stamps were swapped by the driver (recorded in the right
    order): the scans keep the bag's order, one stamp is interpolated, one warning line."""
    import ogm2pgbm_jax.sim.bagio as bagio

    seq = make_sequence()
    ns = bagio.stamps_to_ns(seq, seq.scan_stamps)
    swap = {int(ns[3]): int(ns[4]), int(ns[4]): int(ns[3])}

    class Swapped(bagio.Messages):
        def header(self, stamp_ns, frame_id, seq=0):
            if frame_id == "laser":
                stamp_ns = swap.get(int(stamp_ns), stamp_ns)
            return super().header(stamp_ns, frame_id, seq)

    monkeypatch.setattr(bagio, "Messages", Swapped)
    write_sequence_bag(seq, tmp_path / "s.bag")
    monkeypatch.undo()
    with pytest.warns(UserWarning, match="s.bag: repaired while loading: 1 out-of-order scan "
                                         "stamps interpolated"):
        back = read_sequence_bag(tmp_path / "s.bag")
    np.testing.assert_array_equal(back.ranges, seq.ranges)           # the recording order
    assert back.metadata["source"]["repairs"]["scan"]["out_of_order_stamps"] == 1
    assert np.all(np.diff(back.scan_stamps) > 0)
    keep = np.r_[0:3, 5:len(ns)]
    np.testing.assert_allclose(back.scan_stamps[keep], seq.scan_stamps[keep], atol=1e-9)
