"""The Sequence type, its directory format and TUM files."""

import math

import numpy as np
import pytest

from ogm2pgbm_jax import se2
from ogm2pgbm_jax.errors import Ogm2PgbmError, ParameterError
from ogm2pgbm_jax.sensors.lidar import LidarSpec
from ogm2pgbm_jax.sim import Sequence, load_sequence, read_tum, save_sequence
from ogm2pgbm_jax.sim.sequence import npz_bytes

SPEC = LidarSpec.from_fov(91, 270.0, 10.0)


def make_sequence(n=30, seed=0, **kw) -> Sequence:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 40.0
    ranges = rng.uniform(0.1, 9.0, (n, SPEC.num_beams)).astype(np.float32)
    ranges[rng.random(ranges.shape) < 0.1] = np.inf
    m = 2 * n
    ot = np.arange(m) / 50.0
    odom = np.stack([0.3 * ot, 0.1 * np.sin(ot), se2.wrap_angle(0.7 * ot + 3.0)], 1)
    gt = np.stack([1 + 0.3 * t, 2 + 0.1 * np.sin(t), se2.wrap_angle(0.7 * t + 3.05)], 1)
    args = dict(lidar=SPEC, scan_stamps=t, ranges=ranges, odom_stamps=ot, odom_poses=odom,
                gt_stamps=t, gt_poses=gt, imu_stamps=ot, imu_yaw_rate=np.full(m, 0.7),
                T_base_laser=np.array([0.2, 0.0, 0.0]), start_time=1_700_000_000,
                name="test", metadata={"world": "unit", "overlap": 0.5})
    args.update(kw)
    return Sequence(**args)


def test_fields_are_read_only_arrays_of_the_documented_types():
    seq = make_sequence()
    assert seq.ranges.dtype == np.float32 and seq.scan_stamps.dtype == np.float64
    assert seq.num_scans == 30 and seq.num_beams == 91
    with pytest.raises(ValueError):
        seq.ranges[0, 0] = 1.0
    assert math.isclose(seq.duration, (60 - 1) / 50.0)
    assert "30 scans x 91 beams" in repr(seq)


def test_odometry_at_interpolates_and_is_exact_at_samples():
    seq = make_sequence()
    np.testing.assert_array_equal(seq.odometry_at(seq.odom_stamps[7]), seq.odom_poses[7])
    mid = 0.5 * (seq.odom_stamps[3] + seq.odom_stamps[4])
    got = seq.odometry_at(mid)
    a, b = seq.odom_poses[3], seq.odom_poses[4]
    np.testing.assert_allclose(got[:2], 0.5 * (a[:2] + b[:2]), atol=1e-12)
    # Yaw interpolates the short way round, across the +-pi seam.
    d = math.remainder(b[2] - a[2], 2 * math.pi)
    assert abs(math.remainder(got[2] - (a[2] + 0.5 * d), 2 * math.pi)) < 1e-12
    # Held at the ends.
    np.testing.assert_array_equal(seq.odometry_at(-5.0), seq.odom_poses[0])
    assert seq.scan_odometry().shape == (30, 3) and seq.scan_groundtruth().shape == (30, 3)


def test_odom_twists_are_the_body_frame_finite_differences():
    seq = make_sequence()
    tw = seq.odom_twists()
    assert np.all(tw[0] == 0)
    k = 9
    delta = se2.between(seq.odom_poses[k - 1], seq.odom_poses[k])
    np.testing.assert_allclose(tw[k], np.asarray(delta) * 50.0, atol=1e-9)


def test_scan_points_in_the_map_frame():
    seq = make_sequence()
    pts = seq.scan_points(4, frame="map")
    r = seq.ranges[4]
    ok = np.isfinite(r)
    pose = se2.compose(seq.gt_poses[4], seq.T_base_laser)
    a = pose[2] + SPEC.angles[ok]
    want = np.stack([pose[0] + r[ok] * np.cos(a), pose[1] + r[ok] * np.sin(a)], 1)
    np.testing.assert_allclose(pts, want, atol=1e-5)


@pytest.mark.parametrize("field,value,msg", [
    ("gt_poses", "nan", "gt_poses[5] is not finite"),
    ("odom_poses", "inf", "odom_poses[5] is not finite"),
    ("scan_stamps", "repeat", "must strictly increase"),
    ("ranges", "nan", "NaN (use inf for no return)"),
    ("ranges", "shape", "must have shape (N, 91)"),
])
def test_bad_fields_are_one_line_errors(field, value, msg):
    seq = make_sequence()
    arr = np.array(getattr(seq, field))
    if value == "nan":
        arr[5, 0] = np.nan
    elif value == "inf":
        arr[5, 1] = np.inf
    elif value == "repeat":
        arr[5] = arr[4]
    else:
        arr = arr[:, :10]
    with pytest.raises(ParameterError) as e:
        make_sequence(**{field: arr})
    assert msg in str(e.value) and "\n" not in str(e.value)


def test_directory_round_trip_keeps_everything(tmp_path):
    seq = make_sequence()
    save_sequence(seq, tmp_path / "seq")
    files = sorted(p.name for p in (tmp_path / "seq").iterdir())
    assert files == ["groundtruth.tum", "imu.txt", "meta.yaml", "odometry.tum", "scans.npz"]
    back = load_sequence(tmp_path / "seq")
    for name in ("scan_stamps", "ranges", "odom_stamps", "gt_stamps", "imu_stamps",
                 "imu_yaw_rate", "T_base_laser"):
        np.testing.assert_array_equal(getattr(back, name), getattr(seq, name))
    # Poses go through quaternions: equal to rounding.
    np.testing.assert_allclose(back.gt_poses, seq.gt_poses, atol=1e-12)
    np.testing.assert_allclose(back.odom_poses, seq.odom_poses, atol=1e-12)
    assert back.lidar == seq.lidar and back.start_time == seq.start_time
    assert back.metadata["world"] == "unit" and back.metadata["overlap"] == 0.5


def test_same_sequence_gives_identical_bytes(tmp_path):
    seq = make_sequence()
    save_sequence(seq, tmp_path / "a")
    save_sequence(seq, tmp_path / "b")
    for name in ("scans.npz", "meta.yaml", "groundtruth.tum", "odometry.tum", "imu.txt"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert npz_bytes({"x": np.arange(3)}) == npz_bytes({"x": np.arange(3)})


def test_tum_is_what_evo_reads(tmp_path):
    seq = make_sequence()
    save_sequence(seq, tmp_path / "s")
    line = (tmp_path / "s" / "groundtruth.tum").read_text().splitlines()[3]
    t, x, y, z, qx, qy, qz, qw = (float(v) for v in line.split())
    assert t == seq.gt_stamps[2] and z == qx == qy == 0.0
    assert math.isclose(2 * math.atan2(qz, qw), seq.gt_poses[2, 2], abs_tol=1e-12)
    stamps, poses = read_tum(tmp_path / "s" / "groundtruth.tum")
    np.testing.assert_array_equal(stamps, seq.gt_stamps)


def test_tum_with_nan_pose_names_file_and_line(tmp_path):
    path = tmp_path / "bad.tum"
    path.write_text("# t x y z qx qy qz qw\n0.0 0 0 0 0 0 0 1\n0.1 nan 0 0 0 0 0 1\n")
    with pytest.raises(ParameterError, match=r"bad.tum:3: pose or stamp is not finite"):
        read_tum(path)
    path.write_text("0.0 0 0 0 0 0 0\n")
    with pytest.raises(ParameterError, match=r"bad.tum:1: expected 8 fields"):
        read_tum(path)


def test_loading_something_else_is_an_error(tmp_path):
    with pytest.raises(Ogm2PgbmError, match="no such sequence"):
        load_sequence(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(Ogm2PgbmError, match="neither a sequence directory"):
        load_sequence(tmp_path / "empty")
    (tmp_path / "x.csv").write_text("1,2\n")
    with pytest.raises(Ogm2PgbmError, match="unknown sequence format"):
        load_sequence(tmp_path / "x.csv")
