"""The Scan-vs-BIM deviation map of the simulator's ``reality`` world against its BIM map.

Source: the world's LiDAR layer (``World.lidar``: walls as built, furniture legs and bodies at
the scan plane, glass left out), rasterised, as a SLAM map would be, on an axis-aligned grid of
its own frame F, which lies at a known offset ``T_bim_F`` (0.7 m, -0.4 m, 12 deg) from the BIM
map: a cell of F is occupied when any of 3 x 3 sub-samples of it falls in an occupied world
cell.  :func:`align_maps` recovers the offset from the identity guess, then the deviation map is
read on the BIM grid.

Cell sets, on the BIM lattice (the world's layers live on it):

* **furniture cells**: occupied in ``World.lidar``, not occupied in the BIM map, and farther
  than the deviation tolerance (0.1 m, centre to centre) from every occupied BIM cell -- the
  objects the world generator added (cabinets, shelves, desks, table and chair legs, boxes,
  bins, plants, added partitions) and wall shifts beyond the tolerance.  Cells within the
  tolerance of a BIM wall cannot be told from the wall at that tolerance and are left out.
* **wall cells**: occupied in the BIM map.

flagged = ``DeviationMap.data != 0`` (a source obstacle the BIM does not explain, or a BIM wall
face the source does not show).  Targets (issue 9): at least 80 % of the furniture cells
flagged, at most 5 % of the wall cells.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from conftest import SHARED_DATA

import ogm2pgbm_jax as og
from ogm2pgbm_jax import se2
from ogm2pgbm_jax.align import align_maps
from ogm2pgbm_jax.maps import OccupancyGrid

OGM_EMPTY = SHARED_DATA / "maps" / "ogm2pgbm_office" / "OGM_empty.yaml"
TOL = 0.1
T_BIM_F = np.array([0.7, -0.4, math.radians(12.0)])


def raster_in_frame(grid: OccupancyGrid, T: np.ndarray, k: int = 3) -> OccupancyGrid:
    """``grid``'s world on an axis-aligned grid of a frame F with ``T_grid_F = T`` (same
    resolution, large enough to hold the whole of ``grid``): each cell takes the highest of the
    values (occupied > free > unknown) at k x k sub-samples of it."""
    res = grid.resolution
    corners = grid.cell_centers(np.array([0, 0, 1, 1]) * (grid.height - 1),
                                np.array([0, 1, 0, 1]) * (grid.width - 1))
    corners_f = se2.transform_points(se2.inverse(T), corners)
    origin_f = np.r_[corners_f.min(0) - res, 0.0]
    w, h = np.ceil((corners_f.max(0) - corners_f.min(0)) / res).astype(int) + 2
    rows, cols = np.mgrid[0:h, 0:w]
    rank = np.zeros((h, w), np.int8)           # 0 unknown, 1 free, 2 occupied
    for a in range(k):
        for b in range(k):
            xy = np.stack([origin_f[0] + (cols + (b + 0.5) / k) * res,
                           origin_f[1] + (rows + (a + 0.5) / k) * res], -1)
            r, c = grid.world_to_cell(se2.transform_points(T, xy.reshape(-1, 2)).reshape(h, w, 2))
            ok = (r >= 0) & (r < grid.height) & (c >= 0) & (c < grid.width)
            v = np.zeros((h, w), np.int8)
            v[ok] = np.where(grid.occupied[r[ok], c[ok]], 2, np.where(grid.free[r[ok], c[ok]], 1, 0))
            rank = np.maximum(rank, v)
    data = np.select([rank == 2, rank == 1], [100, 0], -1).astype(np.int8)
    return OccupancyGrid(data, res, tuple(origin_f))


def check_reality(bim: OccupancyGrid, seed: int):
    world = og.sim.make_world(bim, "reality", seed)
    source = raster_in_frame(world.lidar, T_BIM_F)
    m = align_maps(source, bim, deviation_tol=TOL)
    e = se2.between(T_BIM_F, m.pose)
    # The alignment accuracy holds on the furnished world too (face cells are aligned,
    # so cabinets against walls do not drag the fit).
    assert math.hypot(e[0], e[1]) <= 0.02 and abs(math.degrees(e[2])) <= 0.2, m.pose

    dist_bim = og.distance_field(bim)
    furniture = world.lidar.occupied & ~bim.occupied & (dist_bim > TOL)
    walls = bim.occupied
    dev = m.deviation
    flagged = dev.data != 0
    furn_pct = 100 * flagged[furniture].mean()
    wall_pct = 100 * flagged[walls].mean()
    print(f"seed {seed}: {furniture.sum()} furniture cells, {furn_pct:.1f} % flagged; "
          f"{walls.sum()} wall cells, {wall_pct:.2f} % flagged; pose {m.pose}")
    assert furniture.sum() > 1000          # the world is furnished
    assert furn_pct >= 80.0
    assert wall_pct <= 5.0
    # The flags are where the world differs from the BIM: every source obstacle flagged lies
    # near a world obstacle (alignment error and the 3 x 3 rasterisation: 0.15 m) ...
    seen = OccupancyGrid(np.where(world.lidar.occupied, 100, 0).astype(np.int8),
                         bim.resolution, bim.origin)
    dist_world = og.distance_field(seen)
    assert (dist_world[dev.unexplained] <= 0.15).mean() >= 0.99
    # ... and the flagged walls are BIM walls the world lacks (glass, removed partitions, walls
    # shifted by more than the tolerance): no world obstacle within half the tolerance.
    assert (dist_world[flagged & walls] > TOL / 2).mean() >= 0.95
    return furn_pct, wall_pct


@pytest.mark.parametrize("seed", [0, 1])
def test_reality_deviation_marks_furniture_on_the_builtin_map(seed):
    check_reality(og.builtin_map(), seed)


@pytest.mark.skipif(not OGM_EMPTY.exists(), reason="../shared/data not present")
def test_reality_deviation_marks_furniture_on_ogm_empty():
    check_reality(og.load_map(OGM_EMPTY), 0)


def scan_built_map(result, T: np.ndarray, bim: OccupancyGrid, scan_step: int = 2,
                   beam_step: int = 2) -> OccupancyGrid:
    """An occupancy grid built from the simulated scans at the ground-truth poses, in the frame
    F with ``T_bim_F = T`` (a mapping run that started somewhere else): cells holding a beam
    endpoint are occupied, cells crossed by a beam (sampled every half cell) are free, the rest
    unknown."""
    seq = result.sequence
    res = bim.resolution
    steps = result.scan_steps[::scan_step]
    laser = se2.compose(se2.compose(se2.inverse(T)[None], seq.gt_poses[steps]),
                        np.asarray(seq.T_base_laser)[None])
    ranges = seq.ranges[::scan_step, ::beam_step].astype(np.float64)
    angles = seq.lidar.angles[::beam_step]
    corners = bim.cell_centers(np.array([0, 0, 1, 1]) * (bim.height - 1),
                               np.array([0, 1, 0, 1]) * (bim.width - 1))
    corners_f = se2.transform_points(se2.inverse(T), corners)
    origin_f = np.r_[corners_f.min(0) - res, 0.0]
    w, h = np.ceil((corners_f.max(0) - corners_f.min(0)) / res).astype(int) + 2
    grid = OccupancyGrid(np.full((h, w), -1, np.int8), res, tuple(origin_f))
    data = grid.data.copy()
    hit = np.isfinite(ranges)
    reach = np.where(hit, ranges, seq.lidar.range_max)
    a = laser[:, 2:3] + angles[None]
    dirs = np.stack([np.cos(a), np.sin(a)], -1)                       # (S, B, 2)
    for f in np.arange(0.0, 1.0, 0.5 * res / seq.lidar.range_max):
        pts = laser[:, None, :2] + dirs * (f * reach)[..., None]
        keep = (f * reach) < reach - res
        r, c = grid.world_to_cell(pts[keep])
        ok = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        data[r[ok], c[ok]] = 0
    ends = laser[:, None, :2] + dirs * reach[..., None]
    r, c = grid.world_to_cell(ends[hit])
    ok = (r >= 0) & (r < h) & (c >= 0) & (c < w)
    data[r[ok], c[ok]] = 100
    return grid.replace(data=data)


@pytest.mark.skipif(os.environ.get("OGM2PGBM_ACCURACY") != "1",
                    reason="simulates a sequence (about a minute); set OGM2PGBM_ACCURACY=1")
def test_reality_deviation_of_a_scan_built_map_marks_the_furniture_it_saw():
    """Source: a map built from 20 s of simulated scans of the reality world (no humans), in a
    frame moved by ``T_BIM_F``.  Furniture cells as above, restricted to those *observed*: a
    beam endpoint (at the true pose) falls in them; wall cells: occupied BIM cells holding a
    beam endpoint.  flagged as above.  The partial map (mostly the corridor) constrains the
    alignment along the corridor less than a whole map: it must be within the deviation
    tolerance for the deviation map to mean anything."""
    bim = og.builtin_map()
    res = og.simulate(bim, og.SimConfig(world="reality", duration=20.0, seed=2))
    source = scan_built_map(res, T_BIM_F, bim)
    m = align_maps(source, bim, deviation_tol=TOL)
    e = se2.between(T_BIM_F, m.pose)
    print(f"scan-built alignment error {100 * math.hypot(e[0], e[1]):.1f} cm, "
          f"{abs(math.degrees(e[2])):.3f} deg")
    assert math.hypot(e[0], e[1]) < TOL and abs(math.degrees(e[2])) <= 0.5, m.pose
    # Observed cells: the endpoints in the BIM frame (true poses).
    seq = res.sequence
    laser = se2.compose(seq.gt_poses[res.scan_steps], np.asarray(seq.T_base_laser)[None])
    a = laser[:, 2:3] + seq.lidar.angles[None]
    rng_ = seq.ranges.astype(np.float64)
    hit = np.isfinite(rng_)
    ends = np.stack([laser[:, :1] + rng_ * np.cos(a), laser[:, 1:2] + rng_ * np.sin(a)], -1)[hit]
    r, c = bim.world_to_cell(ends)
    ok = (r >= 0) & (r < bim.height) & (c >= 0) & (c < bim.width)
    observed = np.zeros(bim.shape, bool)
    observed[r[ok], c[ok]] = True
    furniture = res.world.lidar.occupied & ~bim.occupied & (og.distance_field(bim) > TOL) & observed
    walls = bim.occupied & observed
    flagged = m.deviation.data != 0
    furn_pct = 100 * flagged[furniture].mean()
    wall_pct = 100 * flagged[walls].mean()
    print(f"scan-built: {furniture.sum()} observed furniture cells, {furn_pct:.1f} % flagged; "
          f"{walls.sum()} observed wall cells, {wall_pct:.2f} % flagged; pose {m.pose}")
    assert furniture.sum() > 100
    assert furn_pct >= 80.0
    assert wall_pct <= 5.0
