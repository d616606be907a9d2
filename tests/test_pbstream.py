"""Cartographer .pbstream writer / reader (ogm2pgbm_jax.pgbm.pbstream)."""

from __future__ import annotations

import gzip
import math
import struct
import time
from fractions import Fraction

import numpy as np
import pytest
from conftest import SHARED_DATA
from reference import pbstream_ref as ref

import ogm2pgbm_jax as og
from ogm2pgbm_jax import se2
from ogm2pgbm_jax.errors import MapError, Ogm2PgbmError, ParameterError
from ogm2pgbm_jax.pgbm import pbstream as pb
from ogm2pgbm_jax.pgbm import protobuf as wire
from ogm2pgbm_jax.pgbm.render import submaps_to_grid
from ogm2pgbm_jax.pgbm.model import INTER_SUBMAP, INTRA_SUBMAP, PoseGraphMap, Submap
from ogm2pgbm_jax.sensors.lidar import LidarSpec

REAL = SHARED_DATA / "pbstream" / "WithoutPeopleEmptyNewStart.bag.pbstream"
GAZEBO = SHARED_DATA / "maps" / "ogm2pgbm_office" / "gazeboMap.yaml"
needs_real = pytest.mark.skipif(not REAL.exists(), reason="shared pbstream not present")

UNIX_EPOCH_TICKS = 621355968000000000  # 0001-01-01 -> 1970-01-01, 100 ns


def wrapped(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def assert_poses_close(a, b, tol=1e-12):
    a, b = np.asarray(a), np.asarray(b)
    np.testing.assert_allclose(a[..., :2], b[..., :2], rtol=0, atol=tol)
    assert np.abs(wrapped(a[..., 2] - b[..., 2])).max(initial=0) <= tol


def expected_hits(ranges, lidar):
    """The beam endpoints a node should carry (computed here, not with the module)."""
    r = np.asarray(ranges, np.float64)
    angles = lidar.angle_min + lidar.angle_increment * np.arange(lidar.num_beams)
    keep = np.isfinite(r) & (r >= lidar.range_min) & (r < lidar.range_max)
    return np.stack([r[keep] * np.cos(angles[keep]), r[keep] * np.sin(angles[keep])], -1)


def lround(x):
    return int(math.floor(x + 0.5)) if x >= 0 else int(math.ceil(x - 0.5))


# --------------------------------------------------------------------------------------
# A synthetic map: 2 interleaved trajectories (ids 0 and 3), non-square submaps with
# unknown regions, random poses, both constraint kinds.
# --------------------------------------------------------------------------------------
LIDAR = LidarSpec.from_fov(64, 270.0, 8.0, range_min=0.1, name="test")


def synthetic_map(seed: int = 0) -> PoseGraphMap:
    rng = np.random.default_rng(seed)
    traj = np.array([0, 0, 3, 0, 3, 3, 0, 0, 3, 0, 3, 0], np.int32)
    n = len(traj)
    poses = np.c_[rng.uniform(-6, 6, (n, 2)), rng.uniform(-np.pi, np.pi, n)]
    poses[0, 2] = np.pi - 1e-13          # near the wrap
    ranges = rng.uniform(0.02, 9.0, (n, LIDAR.num_beams)).astype(np.float32)
    ranges[:, ::7] = LIDAR.range_max     # no return
    ranges[1, :5] = np.inf
    ranges[2, 3] = np.nan
    ranges[3, :] = LIDAR.range_max       # a scan without a single hit
    stamps = np.cumsum(rng.uniform(0.05, 0.5, n)) + 1.23456789e-3
    submaps = []
    for k, (shape, res, t) in enumerate([((7, 11), 0.05, 0), ((12, 5), 0.05, 3),
                                         ((1, 9), 0.1, 3), ((9, 9), 0.05, 0), ((6, 4), 0.05, 0)]):
        values = rng.integers(1, 32768, shape)
        values[rng.random(shape) < 0.2] = 0
        if shape[0] > 2:
            values[:2] = 0                   # unknown rows and a column: the known box is smaller
            values[:, -1] = 0
        x0, y0 = rng.integers(-150, 150, 2)
        submaps.append(Submap(
            pose=np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), 0.0]),
            resolution=res,
            grid_origin=np.array([x0 * res, y0 * res]),  # on the resolution lattice, as built
            probability=pb.value_to_probability(values.astype(np.uint16)),
            num_range_data=int(rng.integers(1, 200)),
            finished=bool(k % 2),
            trajectory=t,
        ))
    m = 40
    c_submap = rng.integers(0, len(submaps), m)
    c_node = rng.integers(0, n, m)
    c_pose = np.array([se2.between(submaps[j].pose, poses[i]) for j, i in zip(c_submap, c_node)])
    c_pose[:3] += rng.normal(0, 0.1, (3, 3))
    kind = rng.integers(0, 2, m).astype(np.int8)
    weight = rng.uniform(1, 1e5, (m, 2))
    return PoseGraphMap(
        lidar=LIDAR, node_poses=poses, node_ranges=ranges, node_stamps=stamps,
        node_trajectory=traj, submaps=tuple(submaps), constraint_submap=c_submap,
        constraint_node=c_node, constraint_pose=c_pose, constraint_kind=kind,
        constraint_weight=weight, start_time=1_600_000_000.25,
    )


@pytest.fixture(scope="module")
def synthetic():
    return synthetic_map()


@pytest.fixture(scope="module")
def written(synthetic, tmp_path_factory):
    path = tmp_path_factory.mktemp("pbstream") / "synthetic.pbstream"
    pb.write_pbstream(synthetic, path)
    return path


def order_in_file(trajectory: np.ndarray) -> np.ndarray:
    """Original indices in the reader's order: by trajectory, then by order within it."""
    return np.lexsort((np.arange(len(trajectory)), trajectory))


# --------------------------------------------------------------------------------------
# Value mapping
# --------------------------------------------------------------------------------------
def test_value_mapping_round_trips_every_value():
    v = np.arange(1, 32768, dtype=np.uint16)
    p = pb.value_to_probability(v)
    assert p.dtype == np.float32
    np.testing.assert_array_equal(pb.probability_to_value(p), v)
    assert p.min() >= np.float32(0.1) and p.max() <= np.float32(0.9)
    assert np.all(np.diff(p.astype(np.float64)) < 0)       # value = cost: p falls with it
    # Cartographer's mapping: cost = 0.1 + (v - 1) * 0.8 / 32766, p = 1 - cost.
    np.testing.assert_allclose(p, 1 - (0.1 + (v - 1.0) * 0.8 / 32766), rtol=0, atol=1e-7)
    assert np.isnan(pb.value_to_probability(np.uint16(0)))
    assert pb.probability_to_value(np.float32(np.nan)) == 0
    assert pb.probability_to_value(0.9) == 1 and pb.probability_to_value(0.1) == 32767
    assert pb.probability_to_value(0.99) == 1 and pb.probability_to_value(0.0) == 32767


# --------------------------------------------------------------------------------------
# Wire format
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("value", [0, 1, 127, 128, 300, 2**31 - 1, 2**32 - 1, 2**63, 2**64 - 1])
def test_varint_round_trip(value):
    data = wire.encode_varint(value)
    assert ref.varint(data, 0) == (value, len(data))
    assert wire.decode_packed_varints(data).tolist() == [value]


def test_negative_int32_is_ten_bytes():
    assert wire.encode_varint(-1) == b"\xff" * 9 + b"\x01"
    m = wire.Message(wire.MessageWriter().varint(1, -5).to_bytes())
    assert m.int32(1) == -5 and m.int64(1) == -5


def test_packed_varints_vectorised_match_scalar():
    rng = np.random.default_rng(1)
    values = np.concatenate([rng.integers(-2**31, 2**31, 500), [0, 1, -1, 127, 128, 32767]])
    data = wire.encode_packed_varints(values)
    assert data == b"".join(wire.encode_varint(int(v)) for v in values)
    np.testing.assert_array_equal(wire.decode_packed_varints(data).view(np.int64), values)
    with pytest.raises(MapError, match="truncated"):
        wire.decode_packed_varints(data[:-1] + b"\x80", "somewhere")


def test_message_accessors_and_unknown_fields():
    w = (wire.MessageWriter().varint(1, 7).double(2, -0.5).float(3, 0.25).string(4, "scan")
         .message(5, wire.MessageWriter().varint(1, 2)).message(5, wire.MessageWriter())
         .packed_varints(6, np.array([3, 300, 70000])).varint(99, 12345)
         .double(7, 0.0).varint(8, 0))                   # defaults: omitted
    m = wire.Message(w.to_bytes())
    assert (m.uint(1), m.double(2), m.float(3), m.string(4)) == (7, -0.5, 0.25, "scan")
    assert [s.uint(1) for s in m.messages(5)] == [2, 0]
    assert m.repeated_varints(6).tolist() == [3, 300, 70000]
    assert not m.has(7) and not m.has(8) and m.double(7) == 0.0
    assert m.uint(99) == 12345 and m.message(42) is None
    with pytest.raises(MapError, match="wire type"):
        m.double(1)


@pytest.mark.parametrize("data", [b"\x08", b"\x0a\x05ab", b"\x09\x00\x00", b"\x0b", b"\x00\x01",
                                  b"\x08\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff\x01"])
def test_garbage_message_raises_map_error(data):
    with pytest.raises(MapError, match="^somewhere: "):
        wire.Message(data, "somewhere")


def test_point_cloud_round_trip_keeps_order():
    rng = np.random.default_rng(2)
    pts = rng.uniform(-9, 9, (300, 2)).astype(np.float32)
    pts[:3] = [[-1.024, 0.0], [1.0235, -0.0005], [0.0, 0.0]]
    n, data = pb.compress_point_cloud(pts)
    back = pb.decompress_point_cloud(n, data)
    assert back.shape == (300, 3) and not back[:, 2].any()
    np.testing.assert_allclose(back[:, :2], pts, rtol=0, atol=5e-4 + 1e-6)
    np.testing.assert_allclose(back[:, :2], np.round(pts.astype(np.float64) * 1000) / 1000,
                               rtol=0, atol=2e-6)


def test_point_cloud_decodes_cartographer_blocks():
    # Two blocks as Cartographer writes them (a block holds every point in its 1.024 m cube):
    # block (-1, 0, 0) with 2 points, block (0, 2, 0) with 1.
    code = lambda x, y, z: (z << 20) | (y << 10) | x  # noqa: E731
    data = [2, -1, 0, 0, code(1000, 5, 0), code(0, 1023, 0), 1, 0, 2, 0, code(7, 8, 0)]
    pts = pb.decompress_point_cloud(3, np.array(data, np.int32))
    expected = np.array([[-24, 5, 0], [-1024, 1023, 0], [7, 2048 + 8, 0]]) * 0.001
    np.testing.assert_allclose(pts, expected, atol=1e-6)
    for bad_n, bad in [(3, data[:-1]), (2, data), (4, data), (1, [0, 0, 0, 0])]:
        with pytest.raises(MapError):
            pb.decompress_point_cloud(bad_n, np.array(bad, np.int32))


# --------------------------------------------------------------------------------------
# Write -> read
# --------------------------------------------------------------------------------------
def test_round_trip(synthetic, written):
    data = pb.read_pbstream(written)
    assert data.format_version == 2
    assert data.trajectory_ids == [0, 3]

    perm = order_in_file(synthetic.node_trajectory)
    np.testing.assert_array_equal(data.node_trajectory, synthetic.node_trajectory[perm])
    expected_index = np.concatenate([np.arange((synthetic.node_trajectory == t).sum())
                                     for t in (0, 3)])
    np.testing.assert_array_equal(data.node_index, expected_index)
    assert_poses_close(data.node_global_poses, synthetic.node_poses[perm])
    assert_poses_close(data.node_local_poses, synthetic.node_poses[perm])
    np.testing.assert_array_equal(data.node_gravity_alignment, [[0, 0, 0, 1]] * len(perm))

    # Stamps: Cartographer ticks exact to 100 ns, computed here with fractions.
    stamps = synthetic.node_stamps[perm]
    ticks = [UNIX_EPOCH_TICKS + round((Fraction(synthetic.start_time) + Fraction(s)) * 10**7)
             for s in stamps]
    assert data.node_ticks.tolist() == ticks
    np.testing.assert_allclose(data.node_stamps, synthetic.start_time + stamps, rtol=0, atol=3e-7)

    for k, i in enumerate(perm):
        hits = expected_hits(synthetic.node_ranges[i], LIDAR)
        assert data.node_points[k].shape == hits.shape and data.node_points[k].dtype == np.float32
        np.testing.assert_allclose(data.node_points[k], hits, rtol=0, atol=5e-4 + 1e-6)
    assert len(data.node_points[list(perm).index(3)]) == 0

    sperm = order_in_file(np.array([s.trajectory for s in synthetic.submaps]))
    assert data.submap_ids == [(0, 0), (0, 1), (0, 2), (3, 0), (3, 1)]
    for k, j in enumerate(sperm):
        assert data.submaps[k].equals(synthetic.submaps[j]), k
    np.testing.assert_array_equal(data.submap_local_poses,
                                  [synthetic.submaps[j].pose for j in sperm])

    node_pos = np.argsort(perm)
    submap_pos = np.argsort(sperm)
    np.testing.assert_array_equal(data.constraint_node, node_pos[synthetic.constraint_node])
    np.testing.assert_array_equal(data.constraint_submap, submap_pos[synthetic.constraint_submap])
    assert_poses_close(data.constraint_pose, synthetic.constraint_pose)
    np.testing.assert_array_equal(data.constraint_kind, synthetic.constraint_kind)
    np.testing.assert_array_equal(data.constraint_weight, synthetic.constraint_weight)
    assert data.constraint_counts() == synthetic.constraint_counts()

    assert data.num_odometry == data.num_imu == data.num_fixed_frame_pose == data.num_landmark == 0
    assert data.sensor_ids == (((pb.SENSOR_RANGE, "scan"),),) * 2
    assert data.gravity_constants == {0: 9.8, 3: 9.8}
    assert len(data.trajectory_builder_options) == 2


def test_written_file_read_independently(synthetic, written):
    """The layout of what we write, read with the plain reference parser."""
    records = ref.read_stream(written)
    n, s, t = synthetic.num_nodes, len(synthetic.submaps), 2
    assert len(records) == 1 + 1 + 1 + s + n + t
    assert ref.parse(records[0]) == [(1, 0, 2)]                      # format_version 2
    kinds = [ref.parse(r)[0][0] for r in records[1:]]
    assert kinds == [1, 2] + [3] * s + [4] * n + [5] * t
    graph = ref.one(records[1], 1)
    constraints = ref.values(graph, 2)
    assert len(constraints) == len(synthetic.constraint_kind)
    tags = [ref.one(c, 5, 0) for c in constraints]
    assert tags == synthetic.constraint_kind.tolist()
    c0 = constraints[0]
    assert ref.as_double(ref.one(c0, 6)) == synthetic.constraint_weight[0, 0]
    assert_poses_close(ref.rigid2d(ref.one(c0, 3)), synthetic.constraint_pose[0])
    trajectories = ref.values(graph, 4)
    assert [ref.as_int32(ref.one(tr, 3)) for tr in trajectories] == [0, 3]
    assert [len(ref.values(tr, 1)) for tr in trajectories] == [7, 5]
    assert [len(ref.values(tr, 2)) for tr in trajectories] == [3, 2]
    first_node = ref.values(trajectories[0], 1)[1]
    assert ref.as_int32(ref.one(first_node, 7)) == 1                # node_index
    assert_poses_close(ref.rigid2d(ref.one(first_node, 5)), synthetic.node_poses[1])
    # Builder options: RANGE sensor "scan"; 2D options with the submap resolution.
    options = ref.values(ref.one(records[2], 2), 1)
    assert len(options) == 2
    sensor = ref.one(options[0], 1)
    assert ref.one(sensor, 1, 0) == 0 and ref.one(sensor, 2) == b"scan"
    builder = ref.one(ref.one(ref.one(options[0], 2), 1), 11)
    grid_options = ref.one(builder, 2)
    assert struct.unpack("<f", ref.one(grid_options, 2))[0] == pytest.approx(0.05)
    assert ref.one(grid_options, 1) == 1                              # PROBABILITY_GRID
    # A node: timestamp, identity gravity alignment, point cloud, local pose.
    node = ref.one(ref.one(records[3 + s], 4), 5)
    assert ref.as_double(ref.one(ref.one(node, 2), 4)) == 1.0
    cloud = ref.one(node, 3)
    assert ref.one(cloud, 1) == len(expected_hits(synthetic.node_ranges[0], LIDAR))
    assert_poses_close(ref.rigid2d(ref.one(node, 7)), synthetic.node_poses[0])
    # Trajectory data: gravity 9.8, identity IMU calibration.
    tdata = ref.one(records[-1], 5)
    assert ref.as_int32(ref.one(tdata, 1)) == 3
    assert ref.as_double(ref.one(tdata, 2)) == 9.8
    assert ref.as_double(ref.one(ref.one(tdata, 3), 4)) == 1.0
    # Every submap grid: min / max correspondence cost, a probability_grid_2d, a known box.
    for r in records[3:3 + s]:
        grid = ref.one(ref.one(ref.one(r, 3), 2), 4)
        assert struct.unpack("<f", ref.one(grid, 6))[0] == pytest.approx(0.1)
        assert struct.unpack("<f", ref.one(grid, 7))[0] == pytest.approx(0.9)
        assert ref.one(grid, 4) == b"" and ref.one(grid, 3) is not None


def test_cell_layout_follows_get_cell_index(tmp_path):
    """Two known cells at known map positions land where Cartographer's
    MapLimits::GetCellIndex puts them (formula implemented here, not in the module)."""
    res = 0.05
    h, w = 6, 9
    values = np.zeros((h, w), np.uint16)
    cells = {(1, 6): 123, (4, 0): 30000}               # (row, col) -> value; row 0 = lowest y
    for (r, c), v in cells.items():
        values[r, c] = v
    origin = np.array([-1.25, 2.5])
    submap = Submap(pose=[0.3, 2.7, 0.0], resolution=res, grid_origin=origin,
                    probability=pb.value_to_probability(values), num_range_data=3, finished=True)
    pgbm = PoseGraphMap(lidar=LIDAR, node_poses=np.zeros((1, 3)),
                        node_ranges=np.full((1, LIDAR.num_beams), 2.0, np.float32),
                        node_stamps=[0.0], node_trajectory=[0], submaps=(submap,),
                        constraint_submap=[0], constraint_node=[0],
                        constraint_pose=[se2.between(submap.pose, np.zeros(3))],
                        constraint_kind=[INTRA_SUBMAP], constraint_weight=[[1.0, 1.0]])
    path = pb.write_pbstream(pgbm, tmp_path / "one.pbstream")
    record = next(wire.Message(r) for r in pb.read_records(path)[1:] if wire.Message(r).has(3))
    grid = record.message(3).message(2).message(4)
    limits = grid.message(1)
    resolution = limits.double(1)
    max_x, max_y = limits.message(2).double(1), limits.message(2).double(2)
    nx, ny = limits.message(3).int32(1), limits.message(3).int32(2)
    raw = grid.repeated_varints(2)
    assert resolution == res and len(raw) == nx * ny == h * w
    got = {}
    for (r, c), v in cells.items():
        x = origin[0] + (c + 0.5) * res                  # cell centre in the map frame
        y = origin[1] + (r + 0.5) * res
        ix = lround((max_y - y) / res - 0.5)              # GetCellIndex
        iy = lround((max_x - x) / res - 0.5)
        assert 0 <= ix < nx and 0 <= iy < ny
        flat = nx * iy + ix                               # ToFlatIndex
        got[flat] = v
        # ... and GetCellCenter of that index is the centre again.
        assert max_x - res * (iy + 0.5) == pytest.approx(x, abs=1e-12)
        assert max_y - res * (ix + 0.5) == pytest.approx(y, abs=1e-12)
    assert {i: int(raw[i]) for i in np.flatnonzero(raw)} == got
    box = grid.message(3)
    ixs = [lround((max_y - (origin[1] + (r + 0.5) * res)) / res - 0.5) for r, _ in cells]
    iys = [lround((max_x - (origin[0] + (c + 0.5) * res)) / res - 0.5) for _, c in cells]
    assert (box.int32(3), box.int32(1)) == (min(ixs), max(ixs))      # min_x, max_x
    assert (box.int32(4), box.int32(2)) == (min(iys), max(iys))      # min_y, max_y
    back = pb.read_pbstream(path).submaps[0]
    assert back.equals(submap)


def test_known_cells_box_masks_on_read(tmp_path, synthetic):
    """Cells outside known_cells_box are unknown even where a value is stored."""
    records = pb.pbstream_records(synthetic)
    j = next(k for k, r in enumerate(records) if k and wire.Message(r).has(3))
    sub = wire.Message(records[j]).message(3)         # the first submap, (0, 0)
    s2d = sub.message(2)
    grid = s2d.message(4)
    original = synthetic.submaps[0]
    h, w = original.shape
    full = pb.probability_to_value(np.full((h, w), 0.5, np.float32))
    cells = full[::-1, ::-1].T.ravel()              # every cell known
    box = wire.MessageWriter().varint(1, 3).varint(2, 4).varint(3, 1).varint(4, 2)
    new_grid = (wire.MessageWriter().message(1, bytes(grid.message(1).data))
                .packed_varints(2, cells).message(3, box).message(4, wire.MessageWriter())
                .float(6, 0.1).float(7, 0.9))
    new_s2d = wire.MessageWriter().message(1, bytes(s2d.message(1).data)).message(4, new_grid)
    records[j] = wire.MessageWriter().message(3, wire.MessageWriter().message(
        1, bytes(sub.message(1).data)).message(2, new_s2d)).to_bytes()
    path = pb.write_records(tmp_path / "box.pbstream", records)
    back = pb.read_pbstream(path).submaps[0]
    # Cartographer x index 1..3 = rows H-2..H-4; y index 2..4 = columns W-3..W-5.
    expected = np.zeros((h, w), bool)
    expected[h - 4:h - 1, w - 5:w - 2] = True
    np.testing.assert_array_equal(back.known, expected)
    assert np.all(back.probability[expected] == pb.value_to_probability(full[0, 0]))


def test_submaps_to_grid_renders_known_cells(synthetic, written):
    data = pb.read_pbstream(written)
    grid = submaps_to_grid(data.submaps)
    assert grid.origin[2] == 0.0 and grid.resolution == 0.05
    s = data.submaps[0]
    rows, cols = np.nonzero(s.known)
    rr, cc = grid.world_to_cell(s.cell_centers_xy(rows, cols))
    got = grid.data[rr, cc]
    assert set(np.unique(got).tolist()) <= {-1, 0, 100}
    # Where only this submap knows a cell, the class follows its probability directly.
    centres = s.cell_centers_xy(rows, cols)
    alone = np.ones(len(rows), bool)
    for other in data.submaps[1:]:
        oc = np.floor((centres[:, 0] - other.grid_origin[0]) / other.resolution).astype(int)
        orow = np.floor((centres[:, 1] - other.grid_origin[1]) / other.resolution).astype(int)
        inside = (orow >= 0) & (orow < other.shape[0]) & (oc >= 0) & (oc < other.shape[1])
        alone[inside] &= ~other.known[orow[inside], oc[inside]]
    p = s.probability[rows, cols]
    expect = np.where(p > 0.65, 100, np.where(p < 0.196, 0, -1))
    assert alone.sum() > 10
    np.testing.assert_array_equal(got[alone], expect[alone])
    # to_grid: the same, as local and global poses coincide in files we write.
    assert data.to_grid() == grid
    with pytest.raises(ParameterError):
        submaps_to_grid([])


def test_submaps_to_grid_combines_log_odds():
    a = Submap([0, 0, 0], 0.1, [0.0, 0.0], np.full((2, 2), 0.9, np.float32), 1, True)
    b = Submap([0, 0, 0], 0.1, [0.1, 0.0], np.full((2, 2), 0.3, np.float32), 1, True)
    grid = submaps_to_grid([a, b])
    assert grid.shape == (2, 3) and grid.origin == (0.0, 0.0, 0.0)
    # Column 1 is known to both: logit mean of 0.9 and 0.3 -> p = 0.72 > 0.65.
    odds = math.sqrt(9.0 * 0.3 / 0.7)
    assert odds / (1 + odds) > 0.65
    np.testing.assert_array_equal(grid.data, [[100, 100, -1]] * 2)
    # A rotated, shifted submap frame (local_poses): the cell moves with it.
    c = Submap([1.0, 2.0, np.pi / 2], 0.1, [0.0, 0.0], np.full((1, 1), 0.9, np.float32), 1, True)
    g = submaps_to_grid([c], local_poses=[[0.0, 0.0, 0.0]])
    # Local cell centre (0.05, 0.05) -> (1 - 0.05, 2 + 0.05) in the map frame.
    rr, cc = g.world_to_cell(np.array([0.95, 2.05]))
    assert g.data[rr, cc] == 100


def test_determinism(synthetic, tmp_path):
    a = pb.write_pbstream(synthetic, tmp_path / "a.pbstream").read_bytes()
    b = pb.write_pbstream(synthetic, tmp_path / "b.pbstream").read_bytes()
    assert a == b
    assert a[:8] == struct.pack("<Q", 0x7B1D1F7B5BF501DB)


# --------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------
def _expect_map_error(path, match):
    with pytest.raises(MapError, match=match) as info:
        pb.read_pbstream(path)
    message = str(info.value)
    assert str(path) in message and "\n" not in message
    return message


def _stream(*payloads, compress=True) -> bytes:
    out = struct.pack("<Q", 0x7B1D1F7B5BF501DB)
    for p in payloads:
        blob = gzip.compress(p, mtime=0) if compress else p
        out += struct.pack("<Q", len(blob)) + blob
    return out


def test_not_a_pbstream(tmp_path):
    path = tmp_path / "map.pgm"
    path.write_bytes(b"P5\n2 2\n255\n\x00\x00\x00\x00 and more")
    _expect_map_error(path, "not a Cartographer pbstream")
    path.write_bytes(b"abc")
    _expect_map_error(path, "not a Cartographer pbstream")
    _expect_map_error(tmp_path / "missing.pbstream", "not found")
    _expect_map_error(tmp_path, "not a file")


def test_truncated_file(written, tmp_path):
    raw = written.read_bytes()
    for cut in (len(raw) - 1, len(raw) // 2, 12, 30):
        path = tmp_path / f"cut{cut}.pbstream"
        path.write_bytes(raw[:cut])
        _expect_map_error(path, "truncated")


def test_corrupt_gzip(tmp_path):
    path = tmp_path / "gz.pbstream"
    path.write_bytes(_stream(b"\x08\x02") + struct.pack("<Q", 10) + b"not gzip!!")
    _expect_map_error(path, "record 1 .*corrupt gzip")
    good = gzip.compress(b"\x08\x02", mtime=0)
    path.write_bytes(_stream(good[:-6] + b"\x00" * 6, compress=False))  # bad CRC / size
    _expect_map_error(path, "corrupt gzip")


@pytest.mark.parametrize("payloads, match", [
    ((b"\x0a\xff\xff\xff\xff\x0f\x01",), "header.*claims"),       # header: huge length
    ((b"\x08\x02", b"\x0a\x02\x12\x03"), r"record 1 \(pose_graph\).*claims"),
    ((b"\x08\x02", b"\x0b\x0c"), "wire type 3"),                   # groups
    ((b"\x08\x02", b"\x08\x01"), "wire type 0"),                   # pose_graph as a varint
    ((b"\x08\x02", b"\x22\x03\x0a\x01\x08"), "truncated"),         # node: NodeId cut short
    ((b"\x08\x01",), "format version 1.*migrate"),
    ((b"",), "format version 0"),
    ((b"\x08\x02",), "no pose graph"),
])
def test_garbage_protobuf(tmp_path, payloads, match):
    path = tmp_path / "garbage.pbstream"
    path.write_bytes(_stream(*payloads))
    _expect_map_error(path, match)


def test_unknown_records_and_fields_are_skipped(synthetic, tmp_path):
    records = pb.pbstream_records(synthetic)
    extra = wire.MessageWriter().message(15, wire.MessageWriter().varint(1, 3)).to_bytes()
    header = wire.MessageWriter().varint(1, 2).string(9, "future").to_bytes()
    path = pb.write_records(tmp_path / "extra.pbstream", [header, *records[1:3], extra,
                                                          *records[3:]])
    data = pb.read_pbstream(path)
    reference = pb.read_pbstream(pb.write_records(tmp_path / "plain.pbstream", records))
    assert data.num_nodes == reference.num_nodes and data.num_submaps == reference.num_submaps
    np.testing.assert_array_equal(data.constraint_pose, reference.constraint_pose)


def test_minimal_map(tmp_path):
    """One node, no submaps, no constraints: still a valid file."""
    pgbm = PoseGraphMap(lidar=LIDAR, node_poses=[[1.0, 2.0, 3.0]],
                        node_ranges=np.full((1, LIDAR.num_beams), 1.0, np.float32),
                        node_stamps=[0.5], node_trajectory=[2], submaps=(),
                        constraint_submap=[], constraint_node=[], constraint_pose=np.zeros((0, 3)),
                        constraint_kind=[], constraint_weight=np.zeros((0, 2)))
    data = pb.read_pbstream(pb.write_pbstream(pgbm, tmp_path / "min.pbstream"))
    assert data.trajectory_ids == [2] and data.num_nodes == 1 and data.num_submaps == 0
    assert data.num_constraints == 0 and len(data.node_points[0]) == LIDAR.num_beams
    assert_poses_close(data.node_global_poses, [[1.0, 2.0, 3.0]])


def test_inconsistent_content(synthetic, tmp_path):
    records = pb.pbstream_records(synthetic)
    path = tmp_path / "bad.pbstream"
    # Without its first node the constraints that use it refer to nothing.
    first_node = next(k for k, r in enumerate(records) if k and wire.Message(r).has(4))
    graph = wire.Message(records[1]).message(1)
    trajectories = graph.messages(4)
    t0 = trajectories[0]
    kept = wire.MessageWriter()
    for node in t0.messages(1)[1:]:
        kept.message(1, bytes(node.data))
    for sub in t0.messages(2):
        kept.message(2, bytes(sub.data))
    kept.varint(3, 0)
    new_graph = wire.MessageWriter()
    for c in graph.messages(2):
        new_graph.message(2, bytes(c.data))
    new_graph.message(4, kept).message(4, bytes(trajectories[1].data))
    bad = list(records)
    bad[1] = wire.MessageWriter().message(1, new_graph).to_bytes()
    del bad[first_node]
    pb.write_records(path, bad)
    if (synthetic.constraint_node == 0).any():
        _expect_map_error(path, r"constraint \d+ refers to node \(0, 0\)")
    # A grid whose cells do not fill its limits.
    j = next(k for k, r in enumerate(records) if k and wire.Message(r).has(3))
    bad = list(records)
    sub = wire.Message(records[j]).message(3)
    grid = sub.message(2).message(4)
    short = (wire.MessageWriter().message(1, bytes(grid.message(1).data))
             .packed_varints(2, grid.repeated_varints(2)[:-1]).message(4, wire.MessageWriter()))
    bad[j] = wire.MessageWriter().message(3, wire.MessageWriter().message(
        1, bytes(sub.message(1).data)).message(2, wire.MessageWriter().message(4, short))).to_bytes()
    pb.write_records(path, bad)
    _expect_map_error(path, r"submap \(0, 0\): grid has \d+ cells, cell limits say")


def test_mutated_records_raise_only_map_errors(synthetic, tmp_path):
    """Random byte changes inside the (uncompressed) messages: reading either works or
    raises MapError, never an IndexError / struct.error / numpy error."""
    records = pb.pbstream_records(synthetic)
    rng = np.random.default_rng(7)
    path = tmp_path / "mutated.pbstream"
    outcomes = {"ok": 0, "MapError": 0}
    for trial in range(150):
        bad = [bytearray(r) for r in records]
        k = int(rng.integers(0, len(bad)))
        for _ in range(int(rng.integers(1, 4))):
            if len(bad[k]):
                bad[k][int(rng.integers(0, len(bad[k])))] = int(rng.integers(0, 256))
        if trial % 10 == 0:
            bad[k] = bad[k][: int(rng.integers(0, len(bad[k]) + 1))]
        pb.write_records(path, [bytes(b) for b in bad])
        try:
            pb.read_pbstream(path)
            outcomes["ok"] += 1
        except MapError as exc:
            assert str(path) in str(exc)
            outcomes["MapError"] += 1
    assert outcomes["MapError"] > 10


# --------------------------------------------------------------------------------------
# Writing errors
# --------------------------------------------------------------------------------------
def test_unwritable_path_leaves_no_file(synthetic, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(ParameterError, match="not a directory") as info:
        pb.write_pbstream(synthetic, blocker / "out.pbstream")
    assert "out.pbstream" in str(info.value)
    # The target is a directory: the final rename fails, the temporary file is removed.
    target = tmp_path / "dir.pbstream"
    target.mkdir()
    with pytest.raises(ParameterError, match="cannot write"):
        pb.write_pbstream(synthetic, target)
    assert target.is_dir() and not any(target.iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "dir.pbstream"]


def test_failed_write_keeps_existing_file(synthetic, tmp_path):
    path = pb.write_pbstream(synthetic, tmp_path / "keep.pbstream")
    before = path.read_bytes()
    poses = synthetic.node_poses.copy()
    poses[2, 0] = np.nan
    broken = PoseGraphMap(**{**{f: getattr(synthetic, f) for f in (
        "lidar", "node_ranges", "node_stamps", "node_trajectory", "submaps", "constraint_submap",
        "constraint_node", "constraint_pose", "constraint_kind", "constraint_weight",
        "start_time")}, "node_poses": poses})
    with pytest.raises(ParameterError, match="finite"):
        pb.write_pbstream(broken, path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["keep.pbstream"]
    with pytest.raises(ParameterError):
        pb.write_pbstream("not a map", tmp_path / "x.pbstream")
    assert issubclass(MapError, Ogm2PgbmError)


# --------------------------------------------------------------------------------------
# The real Cartographer file
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def real():
    if not REAL.exists():
        pytest.skip("shared pbstream not present")
    t = time.perf_counter()
    data = pb.read_pbstream(REAL)
    return data, time.perf_counter() - t


@needs_real
def test_real_file_counts(real):
    data, seconds = real
    assert seconds < 5.0                      # ~0.5 s here; generous for slow machines
    assert data.format_version == 2
    assert data.trajectory_ids == [0]
    assert data.num_nodes == 1531
    assert data.num_submaps == 18
    # Cartographer stores the float option 0.05 as a double: 0.05000000074505806.
    assert all(s.resolution == pytest.approx(0.05, abs=1e-7) for s in data.submaps)
    assert data.num_constraints == 5384
    assert data.constraint_counts() == {"INTRA_SUBMAP": 2972, "INTER_SUBMAP": 2412}
    assert data.num_odometry == 9825 and data.num_imu == 0
    assert (pb.SENSOR_RANGE, "scan") in data.sensor_ids[0]
    assert np.all(np.diff(data.node_ticks) > 0)
    assert all(s.known.any() for s in data.submaps)
    assert [s.finished for s in data.submaps] == [True] * 16 + [False] * 2
    # Node points: a few hundred per scan, within the lidar's range.
    sizes = np.array([len(p) for p in data.node_points])
    assert sizes.min() > 50
    assert max(np.abs(p).max() for p in data.node_points) < 30


@needs_real
def test_real_file_agrees_with_reference_parser(real):
    data, _ = real
    records = ref.read_stream(REAL)
    assert len(records) == 1 + 1 + 1 + 18 + 1531 + 1 + 9825
    graph = next(ref.one(r, 1) for r in records[1:] if ref.parse(r)[0][0] == 1)
    constraints = ref.values(graph, 2)
    tags = np.array([ref.one(c, 5, 0) for c in constraints])
    np.testing.assert_array_equal(tags, data.constraint_kind)
    for k in (0, 1000, 5383):
        assert_poses_close(ref.rigid2d(ref.one(constraints[k], 3)), data.constraint_pose[k],
                           tol=1e-9)
    nodes = ref.values(ref.values(graph, 4)[0], 1)
    assert len(nodes) == 1531
    assert_poses_close(ref.rigid2d(ref.one(nodes[700], 5)), data.node_global_poses[700], tol=1e-9)


@needs_real
def test_real_file_constraints_are_consistent(real):
    """INTRA_SUBMAP relative poses are exactly the local poses' relation (Cartographer
    computes them from the local SLAM result) and, after optimisation, still close to the
    global one: within 4 cm / 0.4 deg here (asserted: 10 cm / 0.02 rad).  INTER_SUBMAP
    constraints come from scan matching and include outliers the optimiser down-weights
    (up to 9 m off), so only their median is checked."""
    data, _ = real
    intra = data.constraint_kind == INTRA_SUBMAP
    s, n = data.constraint_submap, data.constraint_node
    local = se2.between(data.submap_local_poses[s], data.node_local_poses[n])
    assert_poses_close(local[intra], data.constraint_pose[intra], tol=1e-9)
    glob = se2.between(np.array([sm.pose for sm in data.submaps])[s], data.node_global_poses[n])
    err = glob - data.constraint_pose
    trans = np.hypot(err[:, 0], err[:, 1])
    yaw = np.abs(wrapped(err[:, 2]))
    assert trans[intra].max() < 0.1 and yaw[intra].max() < 0.02
    inter = data.constraint_kind == INTER_SUBMAP
    assert np.median(trans[inter]) < 0.05 and np.median(yaw[inter]) < 0.01


@needs_real
def test_real_file_renders_the_building(real):
    data, _ = real
    grid = data.to_grid()
    occupied = grid.data == 100
    assert occupied.sum() > 2000 and (grid.data == 0).sum() > 5 * occupied.sum()
    # The scans, placed with their global poses, fall on the rendered walls.
    on_wall = total = 0
    for i in range(0, data.num_nodes, 10):
        pts = se2.transform_points(data.node_global_poses[i], data.node_points[i].astype(float))
        r, c = grid.world_to_cell(pts)
        ok = (r >= 0) & (r < grid.height) & (c >= 0) & (c < grid.width)
        on_wall += occupied[r[ok], c[ok]].sum()
        total += len(pts)
    assert on_wall / total > 0.9
    if not GAZEBO.exists():
        return
    # The robot started at the origin of the Gazebo world, so the map frame is the
    # ground-truth map's frame: every rendered wall cell is within 0.15 m of a wall there,
    # and most of its walls were seen.
    from scipy import ndimage

    truth = og.load_map(GAZEBO)
    to_wall = ndimage.distance_transform_edt(~truth.occupied) * truth.resolution
    r, c = np.nonzero(occupied)
    tr, tc = truth.world_to_cell(grid.cell_centers(r, c))
    assert truth.contains(grid.cell_centers(r, c)).all()
    assert (to_wall[tr, tc] < 0.15).mean() > 0.99
    ours = ndimage.distance_transform_edt(~occupied) * grid.resolution
    r, c = np.nonzero(truth.occupied)
    inside = grid.contains(truth.cell_centers(r, c))
    gr, gc = grid.world_to_cell(truth.cell_centers(r, c)[inside])
    assert (ours[gr, gc] < 0.15).sum() / len(r) > 0.5
