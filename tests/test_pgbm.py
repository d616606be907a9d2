"""OGM -> PGBM: regions, skeleton and coverage walk, motion filter, submaps, constraints,
the native file and the CLI."""

from __future__ import annotations

import math
import zipfile

import numpy as np
import pytest
from conftest import SHARED_DATA

import ogm2pgbm_jax as og
from ogm2pgbm_jax import se2
from ogm2pgbm_jax.cli import main
from ogm2pgbm_jax.errors import MapError, ParameterError
from ogm2pgbm_jax.maps import OccupancyGrid, builtin_map, distance_field, save_map
from ogm2pgbm_jax.pgbm import builder, coverage, probability
from ogm2pgbm_jax.pgbm.builder import PgbmConfig, ogm_to_pgbm
from ogm2pgbm_jax.pgbm.io import load_pgbm, save_pgbm
from ogm2pgbm_jax.pgbm.model import INTER_SUBMAP, INTRA_SUBMAP
from ogm2pgbm_jax.sensors.lidar import LidarSpec

OFFICE = SHARED_DATA / "maps" / "ogm2pgbm_office"


def grid_from(data: np.ndarray, resolution: float = 0.05, origin=(0.0, 0.0, 0.0)) -> OccupancyGrid:
    return OccupancyGrid(np.asarray(data, np.int8), resolution, origin)


def box_room(h: int, w: int, outside: int = -1, pad: int = 3) -> np.ndarray:
    """A room of h x w free cells with one-cell walls, ``pad`` cells of ``outside`` around."""
    data = np.full((h + 2 + 2 * pad, w + 2 + 2 * pad), outside, np.int8)
    data[pad:pad + h + 2, pad:pad + w + 2] = 100
    data[pad + 1:pad + 1 + h, pad + 1:pad + 1 + w] = 0
    return data


# --------------------------------------------------------------------------------------
# coverage walk
# --------------------------------------------------------------------------------------
def chebyshev_covered(band: np.ndarray, walk: np.ndarray) -> np.ndarray:
    seen = np.zeros((band.shape[0] + 2, band.shape[1] + 2), bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            seen[walk[:, 0] + 1 + dr, walk[:, 1] + 1 + dc] = True
    return seen[1:-1, 1:-1] & band


@pytest.mark.parametrize("seed", range(5))
def test_coverage_walk_is_8_connected_and_covers_every_band_cell(seed):
    rng = np.random.default_rng(seed)
    # A random tree of corridors: random axis-aligned segments joined to a spine.
    band = np.zeros((60, 80), bool)
    band[30, 5:75] = True
    for _ in range(8):
        c = rng.integers(6, 74)
        r0, r1 = sorted(rng.integers(3, 57, 2))
        band[r0:r1 + 1, c] = True
        band[min(r0, 30):max(r1, 30) + 1, c] = True
    walk = coverage.coverage_path(band)
    steps = np.abs(np.diff(walk, axis=0))
    assert steps.max() <= 1 and (steps.sum(1) > 0).all(), "consecutive cells are 8-neighbours"
    assert band[walk[:, 0], walk[:, 1]].all(), "the walk stays on the band"
    assert (chebyshev_covered(band, walk) == band).all()


def test_coverage_walk_on_a_line_runs_end_to_end_without_backtracking():
    band = np.zeros((5, 40), bool)
    band[2, 3:37] = True
    walk = coverage.coverage_path(band)
    ends = [(2, 3), (2, 36)]
    assert tuple(walk[0]) in ends
    other = np.array(ends[1 - ends.index(tuple(walk[0]))])
    assert np.abs(walk[-1] - other).max() <= 1   # the last cell is covered from its neighbour
    assert len({tuple(c) for c in walk}) == len(walk), "no cell visited twice"


def test_prune_spurs_removes_short_branches_only():
    skel = np.zeros((30, 60), bool)
    skel[15, 5:55] = True   # main line
    skel[16:19, 20] = True  # spur of 3 cells
    skel[16:28, 40] = True  # branch of 12 cells
    pruned = coverage.prune_spurs(skel, 5)
    assert not pruned[16:19, 20].any()
    assert pruned[16:28, 40].all() and pruned[15, 5:55].all()


# --------------------------------------------------------------------------------------
# regions
# --------------------------------------------------------------------------------------
def test_outside_painted_free_is_detected_and_only_the_building_is_covered():
    data = box_room(40, 60, outside=0, pad=30)   # the outside is free, like gazeboMap
    data[30 + 20:30 + 26, 30] = 0                 # a 6-cell (0.3 m) doorway in the west wall
    grid = grid_from(data)
    regions = coverage.find_regions(grid, robot_radius=0.05, max_gap=1.0)
    assert regions.leaked and "building only" in regions.message
    inside = np.zeros(data.shape, bool)
    inside[31:71, 31:91] = True
    inside[50:56, 30] = True   # the doorway itself belongs to the building
    assert len(regions.masks) == 1
    assert not (regions.masks[0] & ~inside).any()
    assert regions.masks[0].sum() > 0.5 * inside.sum()
    kept = coverage.find_regions(grid, robot_radius=0.05, leak="keep")
    assert kept.masks[0].sum() > 2 * regions.masks[0].sum()


def test_closed_building_with_unknown_outside_does_not_leak():
    regions = coverage.find_regions(grid_from(box_room(40, 60)), robot_radius=0.1)
    assert not regions.leaked and len(regions.masks) == 1


def test_disconnected_rooms_give_one_region_each_or_only_the_largest():
    data = np.concatenate([box_room(40, 40, pad=0), box_room(40, 60, pad=0)], axis=1)
    grid = grid_from(data)
    regions = coverage.find_regions(grid, robot_radius=0.1)
    assert [int(m.sum()) for m in regions.masks] == sorted((int(m.sum()) for m in regions.masks),
                                                           reverse=True)
    assert len(regions.masks) == 2
    assert len(coverage.find_regions(grid, robot_radius=0.1, regions="largest").masks) == 1
    pgbm = ogm_to_pgbm(grid, config=PgbmConfig(robot_radius=0.1, lidar=LidarSpec.from_fov(90, 270, 5.0)))
    assert pgbm.num_trajectories == 2
    # Submaps and constraints never mix trajectories.
    traj_of_sub = np.array([s.trajectory for s in pgbm.submaps])
    intra = pgbm.constraint_kind == INTRA_SUBMAP
    assert (traj_of_sub[pgbm.constraint_submap[intra]]
            == pgbm.node_trajectory[pgbm.constraint_node[intra]]).all()
    assert (np.diff(pgbm.node_stamps) > 0).all()


def test_no_free_space_and_too_narrow_free_space_are_errors():
    with pytest.raises(ParameterError, match="no free cell"):
        coverage.find_regions(grid_from(np.full((20, 20), 100)), where="m.yaml")
    narrow = box_room(3, 60)   # 0.15 m wide corridor
    with pytest.raises(ParameterError, match="wide enough for the robot"):
        coverage.find_regions(grid_from(narrow), robot_radius=0.2)


# --------------------------------------------------------------------------------------
# poses, stamps, motion filter
# --------------------------------------------------------------------------------------
def test_motion_filter_keeps_exactly_the_poses_that_moved_enough():
    rng = np.random.default_rng(3)
    steps = np.c_[rng.normal(0, 0.03, (400, 2)), rng.normal(0, 0.01, 400)]
    poses = np.cumsum(steps, axis=0)
    stamps = np.arange(400) * 0.1
    keep = builder.motion_filter(poses, stamps, 0.2, math.radians(1.0), 5.0)
    assert keep[0] == 0 and keep[-1] == 399
    last = 0
    for i in range(1, 400):
        moved = (np.hypot(*(poses[i, :2] - poses[last, :2])) > 0.2
                 or abs(se2.wrap_angle(poses[i, 2] - poses[last, 2])) > math.radians(1.0)
                 or stamps[i] - stamps[last] > 5.0)
        assert (i in keep) == (moved or i == 399)
        if moved:
            last = i


def test_path_yaw_follows_the_direction_of_travel():
    grid = grid_from(np.zeros((20, 60)))
    cells = np.c_[np.full(50, 10), np.arange(5, 55)]          # driving along +x
    poses = builder.path_poses(cells, grid, 0.3)
    np.testing.assert_allclose(poses[:, 2], 0.0, atol=1e-12)
    poses = builder.path_poses(cells[::-1], grid, 0.3)         # along -x
    np.testing.assert_allclose(np.abs(poses[:, 2]), math.pi, atol=1e-12)
    diag = np.c_[np.arange(5, 15), np.arange(5, 15)]            # along +x +y
    np.testing.assert_allclose(builder.path_poses(diag, grid, 0.3)[:, 2], math.pi / 4, atol=1e-12)


# --------------------------------------------------------------------------------------
# probability grid arithmetic
# --------------------------------------------------------------------------------------
def test_value_probability_round_trip_for_every_value():
    v = np.arange(1, probability.MAX_VALUE + 1)
    assert (probability.probability_to_value(probability.value_to_probability(v)) == v).all()
    assert np.isnan(probability.value_to_probability(np.array([0]))).all()


def test_update_tables_follow_the_odds_rule():
    hit = probability.update_table(0.55)
    miss = probability.update_table(0.49)
    p_of = probability.value_to_probability
    assert p_of(hit[:1])[0] == pytest.approx(0.55, abs=1e-4)
    assert p_of(miss[:1])[0] == pytest.approx(0.49, abs=1e-4)
    # Independent: odds(p') = odds(p) * odds(hit), clamped to [0.1, 0.9].
    for p in (0.1, 0.3, 0.5, 0.7, 0.85, 0.9):
        v = probability.probability_to_value(np.array([p]))
        odds = p / (1 - p) * 0.55 / 0.45
        expect = min(0.9, max(0.1, odds / (1 + odds)))
        assert p_of(hit[v])[0] == pytest.approx(expect, abs=3e-5)


def test_single_scan_in_an_empty_room_marks_endpoints_hit_and_rays_miss():
    grid = grid_from(box_room(80, 80, pad=0))  # 4 m x 4 m room
    lidar = LidarSpec.from_fov(360, 360.0, 10.0)
    pose = np.array([[2.05, 2.05, 0.3]])
    ranges = builder.simulate_scans(grid, pose, lidar)
    cfg = PgbmConfig(lidar=lidar, num_range_data=1)
    subs, members = builder.build_submaps(pose, ranges, np.zeros(1, np.int32), cfg)
    (sm,) = subs
    assert members == [[0]]
    a = pose[0, 2] + lidar.angles
    end = pose[0, :2] + ranges[0, :, None] * np.c_[np.cos(a), np.sin(a)]
    col = np.floor((end[:, 0] - sm.grid_origin[0]) / sm.resolution).astype(int)
    row = np.floor((end[:, 1] - sm.grid_origin[1]) / sm.resolution).astype(int)
    np.testing.assert_allclose(sm.probability[row, col], 0.55, atol=1e-4)
    # Cells on the rays, well before the walls, were missed once.
    mid = pose[0, :2] + 0.5 * ranges[0, :, None] * np.c_[np.cos(a), np.sin(a)]
    col = np.floor((mid[:, 0] - sm.grid_origin[0]) / sm.resolution).astype(int)
    row = np.floor((mid[:, 1] - sm.grid_origin[1]) / sm.resolution).astype(int)
    np.testing.assert_allclose(sm.probability[row, col], 0.49, atol=1e-4)
    # Nothing beyond the walls is known.
    xy = sm.cell_centers_xy(*np.nonzero(sm.known))
    assert (np.abs(xy - 2.05).max(axis=1) < 2.1).all()


# --------------------------------------------------------------------------------------
# the whole build on the built-in map
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def office():
    grid = builtin_map()
    return grid, ogm_to_pgbm(grid, config=PgbmConfig(num_range_data=60))


def submap_agreement(grid: OccupancyGrid, sm) -> float:
    """Fraction of the submap's occupied cells within one (submap) cell of an OGM obstacle."""
    dist = distance_field(grid)
    rows, cols = np.nonzero(sm.occupied(0.5))
    rr, cc = grid.world_to_cell(sm.cell_centers_xy(rows, cols))
    inside = (rr >= 0) & (rr < grid.height) & (cc >= 0) & (cc < grid.width)
    d = np.full(len(rows), np.inf)
    d[inside] = dist[rr[inside], cc[inside]]
    # centre-to-centre distance; "within one cell": one submap cell plus half a map cell
    # diagonal for the two lattices' offset.
    return float(np.mean(d <= sm.resolution + grid.resolution * math.sqrt(0.5)))


def test_office_build_covers_the_free_space(office):
    grid, pgbm = office
    seen = builder.seen_cells(grid, pgbm.node_poses, pgbm.node_ranges, pgbm.lidar)
    # Independent check of the reported figure: free cells seen / free cells reachable.
    assert (seen & grid.free).sum() / grid.free.sum() >= 0.99
    assert pgbm.source["coverage"] >= 0.99


def test_office_nodes_stand_in_free_space_with_the_robot_clearance(office):
    grid, pgbm = office
    rows, cols = grid.world_to_cell(pgbm.node_poses[:, :2])
    assert grid.free[rows, cols].all()
    dist = distance_field(grid)
    assert dist[rows, cols].min() >= 0.2


def test_office_scans_are_the_ray_casters_ranges(office):
    grid, pgbm = office
    idx = np.arange(0, pgbm.num_nodes, 97)
    ranges = np.asarray(og.cast_rays(grid, pgbm.node_poses[idx], pgbm.lidar.angles,
                                     pgbm.lidar.range_max))
    # Same kernel, other batch shape: float32 rounding may differ in the last bits.
    np.testing.assert_allclose(pgbm.node_ranges[idx], ranges, rtol=0, atol=2e-5)


def test_office_submaps_agree_with_the_map(office):
    grid, pgbm = office
    for sm in pgbm.submaps:
        assert sm.occupied(0.5).sum() > 50
        assert submap_agreement(grid, sm) >= 0.95


def test_office_submap_layout_is_cartographers(office):
    _, pgbm = office
    n = 60
    num = pgbm.num_nodes
    intra = pgbm.constraint_kind == INTRA_SUBMAP
    for j, sm in enumerate(pgbm.submaps):
        nodes = np.sort(pgbm.constraint_node[intra & (pgbm.constraint_submap == j)])
        np.testing.assert_array_equal(nodes, np.arange(j * n, min(j * n + 2 * n, num)))
        assert sm.num_range_data == len(nodes)
        np.testing.assert_array_equal(sm.pose, [*pgbm.node_poses[j * n, :2], 0.0])


def test_office_constraints_hold_the_exact_relative_poses(office):
    _, pgbm = office
    sub_pose = np.array([s.pose for s in pgbm.submaps])
    composed = se2.compose(sub_pose[pgbm.constraint_submap], pgbm.constraint_pose)
    np.testing.assert_allclose(composed[:, :2], pgbm.node_poses[pgbm.constraint_node, :2],
                               atol=1e-9)
    np.testing.assert_allclose(se2.wrap_angle(composed[:, 2]
                                              - pgbm.node_poses[pgbm.constraint_node, 2]),
                               0, atol=1e-9)
    inter = pgbm.constraint_kind == INTER_SUBMAP
    assert inter.sum() > 0
    # An INTER constraint never repeats an INTRA pair.
    pairs = set(zip(pgbm.constraint_submap[~inter].tolist(), pgbm.constraint_node[~inter].tolist()))
    assert not pairs & set(zip(pgbm.constraint_submap[inter].tolist(),
                               pgbm.constraint_node[inter].tolist()))


def test_office_inter_constraints_are_to_submaps_that_explain_the_scan(office):
    _, pgbm = office
    inter = np.flatnonzero(pgbm.constraint_kind == INTER_SUBMAP)[::50]
    for k in inter:
        sm = pgbm.submaps[pgbm.constraint_submap[k]]
        i = pgbm.constraint_node[k]
        r = pgbm.node_ranges[i]
        hit = r < pgbm.lidar.range_max
        a = pgbm.node_poses[i, 2] + pgbm.lidar.angles[hit]
        end = pgbm.node_poses[i, :2] + r[hit, None] * np.c_[np.cos(a), np.sin(a)]
        col = np.floor((end[:, 0] - sm.grid_origin[0]) / sm.resolution).astype(int)
        row = np.floor((end[:, 1] - sm.grid_origin[1]) / sm.resolution).astype(int)
        ok = (row >= 0) & (row < sm.shape[0]) & (col >= 0) & (col < sm.shape[1])
        p = np.full(len(end), 0.1)
        p[ok] = np.nan_to_num(sm.probability[row[ok], col[ok]], nan=0.1)
        assert p.mean() >= 0.5   # all beams; the builder samples 200 of them


def test_build_is_deterministic(office):
    grid, pgbm = office
    again = ogm_to_pgbm(grid, config=PgbmConfig(num_range_data=60))
    object.__setattr__(again, "source", {**again.source, "timings": pgbm.source["timings"]})
    assert again.equals(pgbm)


# --------------------------------------------------------------------------------------
# the .pgbm file
# --------------------------------------------------------------------------------------
def test_pgbm_save_load_is_exact(office, tmp_path):
    _, pgbm = office
    path = save_pgbm(pgbm, tmp_path / "office.pgbm")
    back = load_pgbm(path)
    assert back.equals(pgbm)
    assert any(np.isnan(s.probability).any() for s in back.submaps)
    # Same map, same bytes.
    assert save_pgbm(pgbm, tmp_path / "again.pgbm").read_bytes() == path.read_bytes()


@pytest.mark.parametrize("damage", ["not_zip", "truncated", "no_header", "wrong_format",
                                    "future_version", "missing_array"])
def test_pgbm_bad_files_raise_map_error_naming_the_file(office, tmp_path, damage):
    _, pgbm = office
    good = save_pgbm(pgbm, tmp_path / "good.pgbm")
    bad = tmp_path / "bad.pgbm"
    raw = good.read_bytes()
    if damage == "not_zip":
        bad.write_bytes(b"P5\n1 1\n255\n\x00")
    elif damage == "truncated":
        bad.write_bytes(raw[: len(raw) // 2])
    else:
        with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
            for name in src.namelist():
                data = src.read(name)
                if name == "header.json":
                    if damage == "no_header":
                        continue
                    if damage == "wrong_format":
                        data = data.replace(b'"ogm2pgbm_jax.pgbm"', b'"something.else"')
                    if damage == "future_version":
                        data = data.replace(b'"version": 1', b'"version": 99')
                if damage == "missing_array" and name == "node_poses.npy":
                    continue
                dst.writestr(name, data)
    with pytest.raises(MapError, match="bad.pgbm"):
        load_pgbm(bad)


def test_pgbm_failed_save_leaves_no_file(office, tmp_path, monkeypatch):
    _, pgbm = office
    target = tmp_path / "m.pgbm"
    target.write_bytes(b"old")

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "save", boom)
    with pytest.raises(og.Ogm2PgbmError, match="m.pgbm"):
        save_pgbm(pgbm, target)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["m.pgbm"]


# --------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------
def write_map(tmp_path, data, name="m") -> str:
    path = tmp_path / f"{name}.yaml"
    save_map(grid_from(data), path)
    return str(path)


def test_cli_ogm2pgbm_writes_the_files_and_a_summary(tmp_path, capsys):
    data = box_room(60, 100, pad=2)
    data[30:32, 30:90] = 100   # an inner wall
    yaml = write_map(tmp_path, data)
    out = tmp_path / "o" / "m.pgbm"
    rc = main(["ogm2pgbm", yaml, "-o", str(out), "--preview", str(tmp_path / "p.png"),
               "--beams", "181", "--fov", "270"])
    assert rc == 0
    text = capsys.readouterr().out
    for word in ("nodes", "submaps", "INTRA_SUBMAP", "INTER_SUBMAP", "path", "coverage", "time"):
        assert word in text
    pgbm = load_pgbm(out)
    assert pgbm.lidar.num_beams == 181
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("case", ["no_free", "too_narrow", "zero_beams", "zero_range",
                                  "unwritable", "bad_config"])
def test_cli_ogm2pgbm_bad_input_is_one_line_and_exit_1(tmp_path, capsys, case):
    data = box_room(40, 40)
    args = []
    if case == "no_free":
        data = np.full((30, 30), 100)
    if case == "too_narrow":
        data = box_room(3, 60)
    if case == "zero_beams":
        args = ["--beams", "0"]
    if case == "zero_range":
        args = ["--max-range", "0"]
    out = tmp_path / "m.pgbm"
    if case == "unwritable":
        (tmp_path / "file").write_text("x")
        out = tmp_path / "file" / "m.pgbm"
    if case == "bad_config":
        (tmp_path / "c.yaml").write_text("robot_radius: -1\n")
        args = ["--config", str(tmp_path / "c.yaml")]
    yaml = write_map(tmp_path, data)
    rc = main(["ogm2pgbm", yaml, "-o", str(out), *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1
    # Progress lines may come first; the error is one line, and the last.
    assert err[-1].startswith("ogm2pgbm-jax: error:")
    assert sum("error" in line for line in err) == 1 and not any("Traceback" in e for e in err)
    assert not out.exists()


# --------------------------------------------------------------------------------------
# the paper's maps (skipped without ../shared/data)
# --------------------------------------------------------------------------------------
needs_office = pytest.mark.skipif(not OFFICE.exists(), reason="../shared/data not present")


@needs_office
def test_ogm_empty_coverage_and_submaps():
    grid = og.load_map(OFFICE / "OGM_empty.yaml")
    pgbm = ogm_to_pgbm(grid)
    seen = builder.seen_cells(grid, pgbm.node_poses, pgbm.node_ranges, pgbm.lidar)
    assert (seen & grid.free).sum() / grid.free.sum() >= 0.99
    for sm in pgbm.submaps:
        assert submap_agreement(grid, sm) >= 0.95


@needs_office
def test_gazebo_map_with_free_outside_covers_the_building_not_the_outside():
    grid = og.load_map(OFFICE / "gazeboMap.yaml")
    pgbm = ogm_to_pgbm(grid)
    assert pgbm.source["leaked"]
    # The building: the bounding box of its walls; the free outside reaches the map border.
    rows, cols = np.nonzero(grid.occupied)
    lo = grid.cell_centers(rows.min(), cols.min())
    hi = grid.cell_centers(rows.max(), cols.max())
    xy = pgbm.node_poses[:, :2]
    assert ((xy >= lo) & (xy <= hi)).all()
    assert pgbm.source["coverage"] >= 0.99
    # Every ray hits the building from inside: nothing escapes to max range through a wall.
    assert (pgbm.node_ranges < pgbm.lidar.range_max).mean() > 0.9


def test_polygon_insertion_matches_walking_every_ray():
    """The builder rasterises a scan's polygon; walking every beam must give (almost) the same
    miss cells and exactly the same hit cells."""
    from reference.submap_ref import scan_cells_ref

    grid = builtin_map()
    lidar = LidarSpec()
    poses = np.array([[5.0, 8.8, 0.3], [12.0, 2.0, 2.0], [20.0, 4.0, -2.5], [26.0, 15.5, -1.0]])
    ranges = builder.simulate_scans(grid, poses, lidar)
    for pose, r in zip(poses, ranges):
        ras = builder._raster_scan(pose, r, lidar.angles, lidar, 0.05, 5.0)
        hits = set(map(tuple, ras.hits.tolist()))
        ys, xs = np.nonzero(ras.miss)
        misses = set(zip((xs + ras.x0).tolist(), (ys + ras.y0).tolist()))
        ref_hits, ref_misses = scan_cells_ref(pose, r.astype(np.float64), lidar.angles,
                                              lidar.range_max, 0.05, 5.0)
        assert hits == ref_hits
        both = len(misses & ref_misses)
        assert both / len(ref_misses) >= 0.97      # the rays' cells are in the polygon
        assert both / len(misses) >= 0.97          # and the polygon adds only slivers


# --------------------------------------------------------------------------------------
# exports of a built map
# --------------------------------------------------------------------------------------
def test_built_map_through_pbstream_reads_back_and_renders_the_walls(office, tmp_path):
    from ogm2pgbm_jax.pgbm.pbstream import read_pbstream, write_pbstream
    from ogm2pgbm_jax.pgbm.render import submaps_to_grid

    grid, pgbm = office
    data = read_pbstream(write_pbstream(pgbm, tmp_path / "office.pbstream"))
    assert len(data.submaps) == len(pgbm.submaps)
    assert all(a.equals(b) for a, b in zip(data.submaps, pgbm.submaps))
    np.testing.assert_allclose(data.node_global_poses, pgbm.node_poses, atol=1e-12)
    np.testing.assert_array_equal(data.constraint_kind, pgbm.constraint_kind)
    np.testing.assert_array_equal(data.constraint_node, pgbm.constraint_node)
    np.testing.assert_allclose(data.constraint_pose, pgbm.constraint_pose, atol=1e-12)
    # Rendered into a ROS map, the submaps show the OGM's walls: every rendered obstacle is
    # at a wall, and the walls the robot could see are rendered.
    rendered = submaps_to_grid(data.submaps)
    dist_ogm = distance_field(grid)
    rows, cols = np.nonzero(rendered.occupied)
    rr, cc = grid.world_to_cell(rendered.cell_centers(rows, cols))
    assert np.mean(dist_ogm[rr, cc] <= 0.05 + 0.05 * math.sqrt(0.5)) >= 0.95
    import cv2

    faces = grid.occupied & (cv2.dilate(grid.free.astype(np.uint8), np.ones((3, 3))) > 0)
    dist_rendered = distance_field(rendered)
    fr, fc = np.nonzero(faces)
    rr, cc = rendered.world_to_cell(grid.cell_centers(fr, fc))
    ok = (rr >= 0) & (rr < rendered.height) & (cc >= 0) & (cc < rendered.width)
    near = np.zeros(len(fr), bool)
    near[ok] = dist_rendered[rr[ok], cc[ok]] <= 0.05 * (1 + math.sqrt(0.5))
    assert near.mean() >= 0.9


def test_built_map_through_ros_bags_has_one_scan_per_node(office, tmp_path):
    from ogm2pgbm_jax.pgbm.rosbag import read_bag_scans, write_bag

    _, pgbm = office
    for name in ("office.bag", "office_ros2"):
        back = read_bag_scans(write_bag(pgbm, tmp_path / name))
        assert len(back["ranges"]) == pgbm.num_nodes
        r = np.asarray(back["ranges"])
        expect = np.where(pgbm.node_ranges >= pgbm.lidar.range_max, np.inf, pgbm.node_ranges)
        np.testing.assert_array_equal(r, expect)
        np.testing.assert_allclose(back["odom_poses"][:, :2], pgbm.node_poses[:, :2], atol=1e-9)
        np.testing.assert_allclose(se2.wrap_angle(back["odom_poses"][:, 2] - pgbm.node_poses[:, 2]),
                                   0, atol=1e-9)
        assert back["scan_info"]["angle_increment"] == pytest.approx(pgbm.lidar.angle_increment)
