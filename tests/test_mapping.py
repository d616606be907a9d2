"""Mapping with known poses: the JAX beam traversal against an independent numpy traversal,
a room recovered from its own simulated scans, and the ``mapping`` command."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from reference.mapping_ref import reference_counts

import ogm2pgbm_jax as og
from ogm2pgbm_jax.errors import Ogm2PgbmError
from ogm2pgbm_jax.mapping import beam_counts, endpoint_alignment, map_from_scans
from ogm2pgbm_jax.mapping.kernel import occupancy_from_counts
from ogm2pgbm_jax.sensors.lidar import LidarSpec
from ogm2pgbm_jax.sim import Sequence
from ogm2pgbm_jax.sim.sequence import format_tum

CARMEN = Path(__file__).resolve().parents[2] / "shared" / "data" / "lidar" / "carmen_corrected"


def test_traversal_matches_the_numpy_reference_cell_for_cell():
    rng = np.random.default_rng(7)
    res, shape, origin, max_range = 0.05, (180, 200), (-5.0, -4.5), 6.0
    poses = np.column_stack([rng.uniform(-3, 3, 40), rng.uniform(-3, 3, 40),
                             rng.uniform(-np.pi, np.pi, 40)])
    angles = np.linspace(-2.2, 2.2, 45) + rng.uniform(-1e-3, 1e-3, 45)
    ranges = rng.uniform(0.2, 7.5, (40, 45))            # some beyond max_range: no return
    ranges[rng.random((40, 45)) < 0.1] = np.inf
    want_h, want_m, keep = reference_counts(poses, angles, ranges, origin, res, shape, max_range)
    assert keep.mean() > 0.9                            # the few ambiguous beams left out
    # The kernel on the unambiguous beams only.
    got_h = np.zeros(shape, np.int64)
    got_m = np.zeros(shape, np.int64)
    for s in range(len(poses)):
        ok = keep[s]
        h, m = beam_counts(poses[s:s + 1], angles[ok], ranges[s:s + 1, ok], origin=origin,
                           resolution=res, shape=shape, max_range=max_range, chunk=64)
        got_h += h
        got_m += m
    np.testing.assert_array_equal(got_h, want_h)
    np.testing.assert_array_equal(got_m, want_m)
    assert want_h.sum() > 500 and want_m.sum() > 50_000    # the test saw real work


def test_counts_do_not_depend_on_the_order_of_the_scans_or_the_chunk():
    rng = np.random.default_rng(2)
    poses = np.column_stack([rng.uniform(-2, 2, 30), rng.uniform(-2, 2, 30),
                             rng.uniform(-3, 3, 30)])
    angles = np.linspace(-1.5, 1.5, 31)
    ranges = rng.uniform(0.3, 4.0, (30, 31))
    kw = dict(origin=(-6.0, -6.0), resolution=0.05, shape=(240, 240), max_range=5.0)
    a = beam_counts(poses, angles, ranges, **kw)
    perm = rng.permutation(30)
    b = beam_counts(poses[perm], angles, ranges[perm], chunk=100, **kw)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_no_return_beams_are_free_to_max_range_and_hit_nothing():
    angles = np.array([0.0])
    h, m = beam_counts(np.array([[0.525, 0.525, 0.0]]), angles, np.array([[np.inf]]),
                       origin=(0.0, 0.0), resolution=0.05, shape=(40, 40), max_range=1.0)
    # Along row 10 from column 10: 1 m = 20 cells, the last entered at 20.5 cells - 0.5.
    assert h.sum() == 0 and m.sum() == 21 and m[10, 10:31].all()
    h, m = beam_counts(np.array([[0.525, 0.525, 0.0]]), angles, np.array([[0.5]]),
                       origin=(0.0, 0.0), resolution=0.05, shape=(40, 40), max_range=1.0)
    assert h[10, 20] == 1 and h.sum() == 1 and m[10, 10:20].all() and m.sum() == 10


def test_log_odds_thresholds():
    hits = np.array([[0, 1, 1, 0, 0]])
    misses = np.array([[0, 0, 12, 8, 2]])
    out = occupancy_from_counts(hits, misses, p_hit=0.8, p_miss=0.45)
    # 1 hit: logit 1.386 > logit(0.65) = 0.619 -> occupied; 1 hit + 12 misses: 1.386 - 2.41
    # = -1.02 (unknown, above logit(0.196) = -1.41); 8 misses: -1.61 -> free; 2: unknown.
    np.testing.assert_array_equal(out, [[-1, 100, -1, 0, -1]])
    with pytest.raises(Ogm2PgbmError, match="p_hit must be > 0.5 > p_miss"):
        occupancy_from_counts(hits, misses, p_hit=0.4)


# --------------------------------------------------------------------------------------
# A room recovered from its own scans
# --------------------------------------------------------------------------------------
def _room_sequence(n=40, seed=0):
    """A 6 m x 4 m room with a pillar (0.05 m cells), scans cast in it at known poses."""
    data = np.zeros((100, 140), np.int8)
    data[10, 10:131] = data[90, 10:131] = 100
    data[10:91, 10] = data[10:91, 130] = 100
    data[45:55, 60:70] = 100
    grid = og.OccupancyGrid(data, 0.05, (0.0, 0.0, 0.0))
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n)
    poses = np.column_stack([1.2 + 4.2 * t, 1.5 + 1.2 * np.sin(6 * t), 0.3 + 2 * t])
    poses[:, 1] += rng.normal(0, 0.01, n)
    lidar = LidarSpec.from_fov(181, 270.0, 8.0)
    ranges = np.asarray(og.cast_rays(grid, poses, lidar.angles, 8.0), np.float32)
    ranges = np.where(ranges >= 8.0 - 1e-3, np.inf, ranges).astype(np.float32)
    stamps = 0.1 * np.arange(n)
    seq = Sequence(lidar=lidar, scan_stamps=stamps, ranges=ranges, odom_stamps=stamps,
                   odom_poses=poses, gt_stamps=stamps, gt_poses=poses, name="room")
    return grid, seq


def test_a_room_is_recovered_from_its_own_scans():
    truth, seq = _room_sequence()
    built = map_from_scans(seq, "log", 0.05)
    grid = built.grid
    occ = np.argwhere(grid.occupied)
    xy = grid.cell_centers(occ[:, 0], occ[:, 1])
    # Every occupied cell of the built map is a wall cell of the room (or its neighbour).
    rows, cols = truth.world_to_cell(xy)
    near = np.zeros(len(xy), bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            r, c = np.clip(rows + dr, 0, 99), np.clip(cols + dc, 0, 139)
            near |= truth.data[r, c] == 100
    assert near.all() and len(occ) > 300
    assert endpoint_alignment(grid, seq, built.laser_poses, built.scan_indices) > 0.99
    # Points of the room's interior (away from the walls and the pillar) are free.
    rows, cols = truth.world_to_cell(np.array([[2.0, 1.5], [5.0, 3.5], [1.0, 4.0]]))
    assert (truth.data[rows, cols] == 0).all()
    r2, c2 = grid.world_to_cell(np.array([[2.0, 1.5], [5.0, 3.5], [1.0, 4.0]]))
    assert (grid.data[r2, c2] == 0).all()


def test_time_range_and_max_scans_select_the_scans():
    _, seq = _room_sequence()
    part = map_from_scans(seq, "log", 0.05, time_range=(1.0, 2.0))
    np.testing.assert_array_equal(part.scan_indices, np.arange(10, 21))
    part = map_from_scans(seq, "log", 0.05, time_range=(1.0, 2.0), max_scans=3)
    np.testing.assert_array_equal(part.scan_indices, [10, 11, 12])
    with pytest.raises(Ogm2PgbmError, match="time_range 10..20 s holds no scan"):
        map_from_scans(seq, "log", 0.05, time_range=(10, 20))
    with pytest.raises(Ogm2PgbmError, match="resolution must be a number > 0 m"):
        map_from_scans(seq, "log", 0.0)


def test_poses_from_a_tum_file_must_cover_the_scans(tmp_path):
    _, seq = _room_sequence()
    good = tmp_path / "good.tum"
    good.write_text(format_tum(seq.gt_stamps, seq.gt_poses))
    a = map_from_scans(seq, good, 0.05)
    b = map_from_scans(seq, "log", 0.05)
    np.testing.assert_array_equal(a.grid.data, b.grid.data)
    short = tmp_path / "short.tum"
    short.write_text(format_tum(seq.gt_stamps[:20], seq.gt_poses[:20]))
    with pytest.raises(Ogm2PgbmError, match="short.tum: its stamps 0.000..1.900 s do not cover "
                                            "the scans"):
        map_from_scans(seq, short, 0.05)


# --------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------
def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "ogm2pgbm_jax", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_mapping_command_writes_the_map_and_refuses_bad_input(tmp_path):
    from ogm2pgbm_jax.sim.sequence import save_sequence

    _, seq = _room_sequence()
    save_sequence(seq, tmp_path / "room")
    run = _cli("mapping", "room", "-o", "out/room.yaml", "--no-progress", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert {p.name for p in (tmp_path / "out").iterdir()} == {"room.yaml", "room.pgm",
                                                             "room_preview.png"}
    grid = og.load_map(tmp_path / "out" / "room.yaml")
    assert grid.occupied.sum() > 300 and "alignment" in run.stdout
    short = tmp_path / "short.tum"
    short.write_text(format_tum(seq.gt_stamps[:20], seq.gt_poses[:20]))
    bad_log = tmp_path / "nolaser.log"
    bad_log.write_text("ODOM 0 0 0 0 0 0 1.0 host 1.0\n")
    for args, msg in [(("room", "-o", "bad/a.yaml", "--resolution", "0"),
                       "--resolution must be > 0 m"),
                      (("room", "-o", "bad/a.yaml", "--poses", "short.tum"),
                       "do not cover the scans"),
                      (("nolaser.log", "-o", "bad/a.yaml"), "no laser scan in the log"),
                      (("room", "-o", "bad/a.pgm"), "must end in .yaml")]:
        run = _cli("mapping", *args, "--no-progress", cwd=tmp_path)
        assert run.returncode == 1 and msg in run.stderr, (args, run.stderr)
        assert "Traceback" not in run.stderr and run.stderr.strip().count("\n") == 0
        assert not (tmp_path / "bad").exists() or not any((tmp_path / "bad").iterdir())


@pytest.mark.skipif(not CARMEN.is_dir(), reason="shared CARMEN logs absent")
@pytest.mark.parametrize("name", ["intel", "aces"])
def test_maps_of_the_real_logs_line_up_with_their_scans(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seq = og.load_sequence(CARMEN / f"{name}-corrected.log.gz")
    built = map_from_scans(seq)
    share = endpoint_alignment(built.grid, seq, built.laser_poses, built.scan_indices)
    assert share > 0.95
    # A map from the first half explains the second half's scans far better at the log's
    # poses than at poses shifted by 0.5 m (the map is in the log's frame).
    half = seq.scan_stamps[seq.num_scans // 2]
    first = map_from_scans(seq, time_range=(0.0, half))
    idx = np.arange(seq.num_scans // 2 + 1, seq.num_scans)
    laser = np.asarray(og.se2.compose(seq.scan_groundtruth()[idx], seq.T_base_laser))
    right = endpoint_alignment(first.grid, seq, laser, idx)
    wrong = endpoint_alignment(first.grid, seq, laser + np.array([0.5, 0.0, 0.0]), idx)
    assert right > 0.5 and right > 2 * wrong
