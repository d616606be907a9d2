"""ROS bag export (ROS 1 .bag and ROS 2 MCAP), read back with rosbags' AnyReader."""

import math
import os
import tempfile
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from ogm2pgbm_jax.errors import Ogm2PgbmError, ParameterError
from ogm2pgbm_jax.pgbm import PoseGraphMap
from ogm2pgbm_jax.pgbm import rosbag as rb
from ogm2pgbm_jax.pgbm.rosbag import read_bag_scans, write_bag
from ogm2pgbm_jax.sensors.lidar import LidarSpec

SPEC_181 = LidarSpec.from_fov(181, 270, 10.0)
FORMATS = [("ros1", "run.bag"), ("mcap", "run")]


def make_pgbm(n=25, lidar=SPEC_181, seed=0, trajectories=1, start_time=1_600_000_000.25,
              stamps=None) -> PoseGraphMap:
    """``n`` nodes along an arc, random ranges, ~20 % of them no-returns (== range_max)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.5 * math.pi, n)
    poses = np.stack([3.0 * np.cos(t), 3.0 * np.sin(t), t + math.pi / 2 + 0.01], axis=1)
    poses[:, 2] = (poses[:, 2] + math.pi) % (2 * math.pi) - math.pi
    ranges = rng.uniform(lidar.range_min + 0.1, lidar.range_max - 0.1,
                         (n, lidar.num_beams)).astype(np.float32)
    ranges[rng.random(ranges.shape) < 0.2] = lidar.range_max
    if stamps is None:
        stamps = 0.5 + np.cumsum(rng.uniform(0.1, 0.3, n))
    traj = np.repeat(np.arange(trajectories), -(-n // trajectories))[:n]
    empty = np.zeros(0)
    return PoseGraphMap(
        lidar=lidar, node_poses=poses, node_ranges=ranges, node_stamps=stamps,
        node_trajectory=traj, submaps=(), constraint_submap=empty, constraint_node=empty,
        constraint_pose=np.zeros((0, 3)), constraint_kind=empty, constraint_weight=np.zeros((0, 2)),
        start_time=start_time,
    )


def expected_ns(pgbm: PoseGraphMap) -> np.ndarray:
    """start_time + node_stamps, exactly, rounded to the nanosecond."""
    start = Fraction(pgbm.start_time)
    return np.array([round((start + Fraction(float(s))) * 10**9) for s in pgbm.node_stamps],
                    np.int64)


def angle_diff(a, b):
    return (np.asarray(a) - np.asarray(b) + math.pi) % (2 * math.pi) - math.pi


def check_bag(path: Path, pgbm: PoseGraphMap) -> None:
    got = read_bag_scans(path)
    n, lidar = pgbm.num_nodes, pgbm.lidar
    stamps = expected_ns(pgbm)
    assert got["topics"]["/scan"] == ("sensor_msgs/msg/LaserScan", n)
    assert got["topics"]["/odom"] == ("nav_msgs/msg/Odometry", n)
    assert got["topics"]["/tf"] == ("tf2_msgs/msg/TFMessage", n)
    assert got["topics"]["/tf_static"] == ("tf2_msgs/msg/TFMessage", 1)

    # Scans: one per node, in order, stamped to the nanosecond, spec geometry, REP 117 inf.
    np.testing.assert_array_equal(got["scan_stamps"], stamps)
    np.testing.assert_array_equal(got["scan_times"], stamps)
    assert got["scan_frames"] == ["laser"] * n
    info = got["scan_info"]
    for field in ("angle_min", "angle_increment", "angle_max", "range_min", "range_max",
                  "scan_time"):
        assert info[field] == pytest.approx(getattr(lidar, field), rel=1e-6, abs=1e-7), field
    assert info["time_increment"] == 0.0
    no_return = pgbm.node_ranges >= np.float32(lidar.range_max)
    assert no_return.any() and (~no_return).any()
    want = np.where(no_return, np.float32(np.inf), pgbm.node_ranges)
    np.testing.assert_array_equal(got["ranges"], want)
    assert got["ranges"].dtype == np.float32

    # Odometry: base_link in odom == node pose.
    np.testing.assert_array_equal(got["odom_stamps"], stamps)
    assert got["odom_frames"] == [("odom", "base_link")] * n
    poses = got["odom_poses"]
    np.testing.assert_allclose(poses[:, :2], pgbm.node_poses[:, :2], atol=1e-12)
    np.testing.assert_allclose(angle_diff(poses[:, 2], pgbm.node_poses[:, 2]), 0, atol=1e-12)

    # TF odom -> base_link equals the odometry; static base_link -> laser identity.
    assert len(got["tf"]) == n
    assert [t[0] for t in got["tf"]] == stamps.tolist()
    assert {(t[1], t[2]) for t in got["tf"]} == {("odom", "base_link")}
    np.testing.assert_array_equal(np.array([t[3] for t in got["tf"]]), poses)
    [(stamp, parent, child, xyz, quat)] = got["tf_static"]
    assert (stamp, parent, child) == (stamps[0], "base_link", "laser")
    assert xyz == (0.0, 0.0, 0.0) and quat == (0.0, 0.0, 0.0, 1.0)


@pytest.mark.parametrize("fmt,name", FORMATS)
def test_round_trip(tmp_path, fmt, name):
    pgbm = make_pgbm()
    out = write_bag(pgbm, tmp_path / name, fmt)
    assert out == tmp_path / name
    check_bag(out, pgbm)
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]  # no scratch left behind
    if fmt == "mcap":
        assert sorted(p.name for p in out.iterdir()) == ["metadata.yaml", "run.mcap"]


@pytest.mark.parametrize("fmt,name", FORMATS)
def test_default_lidar_and_two_trajectories(tmp_path, fmt, name):
    pgbm = make_pgbm(n=12, lidar=LidarSpec(), seed=1, trajectories=2, start_time=1_700_000_000.0)
    check_bag(write_bag(pgbm, tmp_path / name, fmt), pgbm)
    got = read_bag_scans(tmp_path / name)
    assert got["ranges"].shape == (12, 1081)
    # The twist is zero at each trajectory's first node, a finite difference elsewhere.
    tw = got["odom_twists"]
    assert np.all(tw[[0, 6]] == 0) and np.all(np.abs(tw[1:6, 0]) > 0)
    only = write_bag(pgbm, tmp_path / f"t1{Path(name).suffix}", fmt, trajectory=1)
    np.testing.assert_array_equal(read_bag_scans(only)["scan_stamps"], expected_ns(pgbm)[6:])


def test_ros1_connections_match_ros(tmp_path):
    """MD5 sums are ROS 1's own (subscribers check them); /tf_static is latched."""
    path = write_bag(make_pgbm(n=3), tmp_path / "a.bag")
    with AnyReader([path]) as reader:
        conns = {c.topic: c for c in reader.connections}
    assert conns["/tf"].digest == "94810edda583a504dfda3829e70d7eec"
    assert conns["/scan"].digest == "90c7ef2dc6895d81024acba2ac42f369"
    assert conns["/odom"].digest == "cd5e73d190d741a2f92e81eda573aca7"
    assert conns["/tf_static"].ext.latching == 1
    assert conns["/tf"].ext.latching is None


def test_mcap_qos_and_custom_names(tmp_path):
    from rosbags.interfaces import QosDurability

    pgbm = make_pgbm(n=4)
    path = write_bag(pgbm, tmp_path / "b.mcap", scan_topic="/robot/scan", odom_topic="/wheel",
                     laser_frame="lidar", base_frame="base", odom_frame="world")
    assert path.is_dir() and (path / "b.mcap").is_file()
    with AnyReader([path]) as reader:
        conns = {c.topic: c for c in reader.connections}
    assert set(conns) == {"/robot/scan", "/wheel", "/tf", "/tf_static"}
    [static_qos] = conns["/tf_static"].ext.offered_qos_profiles
    assert static_qos.durability == QosDurability.TRANSIENT_LOCAL and static_qos.depth == 1
    got = read_bag_scans(path, scan_topic="/robot/scan", odom_topic="/wheel")
    assert got["scan_frames"][0] == "lidar" and got["odom_frames"][0] == ("world", "base")
    assert got["tf_static"][0][1:3] == ("base", "lidar")


@pytest.mark.parametrize("fmt,name", FORMATS)
def test_deterministic(tmp_path, fmt, name):
    pgbm = make_pgbm(n=8)
    a = write_bag(pgbm, tmp_path / "a" / name, fmt)
    b = write_bag(pgbm, tmp_path / "b" / name, fmt)
    files_a = sorted(p.relative_to(a) for p in a.rglob("*")) if a.is_dir() else [Path()]
    files_b = sorted(p.relative_to(b) for p in b.rglob("*")) if b.is_dir() else [Path()]
    assert files_a == files_b
    for rel in files_a:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel


def test_format_from_suffix(tmp_path):
    pgbm = make_pgbm(n=2)
    assert write_bag(pgbm, tmp_path / "x.bag").is_file()
    assert (write_bag(pgbm, tmp_path / "y") / "y.mcap").is_file()
    assert (write_bag(pgbm, tmp_path / "z.mcap") / "z.mcap").is_file()
    for bad, fmt in (("x.db3", None), ("x.txt", "ros1"), ("x.bag", "mcap"), ("x.bag", "ros2")):
        with pytest.raises(ParameterError):
            write_bag(pgbm, tmp_path / bad, fmt)


@pytest.mark.parametrize("fmt,name", FORMATS)
def test_replaces_previous_bag_only_on_success(tmp_path, monkeypatch, fmt, name):
    path = tmp_path / name
    old = make_pgbm(n=5, seed=3)
    write_bag(old, path, fmt)
    before = {p.relative_to(tmp_path): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}

    calls = {"n": 0}
    real_scan = rb.Messages.scan

    def failing_scan(self, *args):
        calls["n"] += 1
        if calls["n"] > 10:
            raise RuntimeError("disk on fire")
        return real_scan(self, *args)

    monkeypatch.setattr(rb.Messages, "scan", failing_scan)
    with pytest.raises(RuntimeError, match="disk on fire"):
        write_bag(make_pgbm(n=25), path, fmt)
    after = {p.relative_to(tmp_path): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    assert after == before  # old bag intact, no scratch directory left
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]

    monkeypatch.setattr(rb.Messages, "scan", real_scan)
    new = make_pgbm(n=25)
    write_bag(new, path, fmt)
    check_bag(path, new)
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]


def test_mcap_directory_restored_if_final_rename_fails(tmp_path, monkeypatch):
    path = tmp_path / "run"
    write_bag(make_pgbm(n=5), path)
    before = sorted((p.name, p.read_bytes()) for p in path.iterdir())
    real_rename = os.rename

    def rename(src, dst):
        if Path(dst) == path and Path(src).name == "run":
            raise OSError(28, "No space left on device")
        return real_rename(src, dst)

    monkeypatch.setattr(rb.os, "rename", rename)
    with pytest.raises(ParameterError, match="run"):
        write_bag(make_pgbm(n=9), path)
    assert sorted((p.name, p.read_bytes()) for p in path.iterdir()) == before
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_refuses_to_replace_other_things(tmp_path):
    pgbm = make_pgbm(n=2)
    (tmp_path / "dir.bag").mkdir()
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "keep.txt").write_text("mine")
    (tmp_path / "file").write_text("mine")
    for name in ("dir.bag", "notes", "file"):
        with pytest.raises(ParameterError, match=name):
            write_bag(pgbm, tmp_path / name)
    assert (tmp_path / "notes" / "keep.txt").read_text() == "mine"
    assert (tmp_path / "file").read_text() == "mine"
    (tmp_path / "empty").mkdir()
    check_bag(write_bag(pgbm, tmp_path / "empty"), pgbm)


def test_unwritable_path(tmp_path, monkeypatch):
    pgbm = make_pgbm(n=2)
    with monkeypatch.context() as m:  # what a read-only directory gives a non-root user
        def denied(*args, **kw):
            raise PermissionError(13, "Permission denied")

        m.setattr(tempfile, "mkdtemp", denied)
        with pytest.raises(ParameterError, match=r"ro_dir.*Permission denied"):
            write_bag(pgbm, tmp_path / "ro_dir" / "run")
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(ParameterError, match="a_file") as err:
        write_bag(pgbm, tmp_path / "a_file" / "run.bag")
    assert isinstance(err.value, Ogm2PgbmError) and "\n" not in str(err.value)
    if hasattr(os, "geteuid") and os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o555)
        try:
            for name in ("run.bag", "run"):
                with pytest.raises(ParameterError, match="locked"):
                    write_bag(pgbm, locked / name)
        finally:
            locked.chmod(0o755)


def test_bad_stamps_and_names(tmp_path):
    stamps = np.arange(6, dtype=float)
    stamps[3:] -= 3.0  # restarts with the second trajectory
    with pytest.raises(ParameterError, match="increase strictly"):
        write_bag(make_pgbm(n=6, trajectories=2, stamps=stamps), tmp_path / "a.bag")
    # ... but each trajectory on its own is fine.
    write_bag(make_pgbm(n=6, trajectories=2, stamps=stamps), tmp_path / "b.bag", trajectory=1)
    with pytest.raises(ParameterError, match="trajectory 7"):
        write_bag(make_pgbm(n=3), tmp_path / "c.bag", trajectory=7)
    with pytest.raises(ParameterError, match="2038"):
        write_bag(make_pgbm(n=3, start_time=3e9), tmp_path / "d.bag")
    with pytest.raises(ParameterError, match="not finite"):
        write_bag(make_pgbm(n=3, stamps=[0.0, np.nan, 1.0]), tmp_path / "e.bag")
    empty = make_pgbm(n=1)  # PoseGraphMap(...) itself refuses 0 nodes (reshape(0, -1))
    for name in ("node_poses", "node_ranges", "node_stamps", "node_trajectory"):
        object.__setattr__(empty, name, getattr(empty, name)[:0])
    with pytest.raises(ParameterError, match="no nodes"):
        write_bag(empty, tmp_path / "f.bag")
    with pytest.raises(ParameterError, match="scan_topic"):
        write_bag(make_pgbm(n=3), tmp_path / "g.bag", scan_topic="scan")
    with pytest.raises(ParameterError, match="frames must differ"):
        write_bag(make_pgbm(n=3), tmp_path / "h.bag", laser_frame="odom")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.bag"]


def test_stamps_keep_nanoseconds():
    pgbm = make_pgbm(n=4, start_time=1_600_000_000.123456789,
                     stamps=[0.0, 1e-9, 0.333333333, 7200.000000001])
    np.testing.assert_array_equal(rb.stamps_ns(pgbm), expected_ns(pgbm))
    assert rb.stamps_ns(pgbm)[1] - rb.stamps_ns(pgbm)[0] == 1


def test_read_bag_scans_errors(tmp_path):
    with pytest.raises(ParameterError, match="not found"):
        read_bag_scans(tmp_path / "missing.bag")
    (tmp_path / "junk.bag").write_bytes(b"not a bag")
    with pytest.raises(ParameterError, match="junk.bag"):
        read_bag_scans(tmp_path / "junk.bag")
