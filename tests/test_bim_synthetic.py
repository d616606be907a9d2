"""The built-in synthetic office: the IFC it writes and the maps made from it.

Expectations come from the plan the building is made of (``synthetic_office_plan``: plain
rectangles), rasterised here with shapely, and from the model's geometry cut independently
(``reference.bim_checks``), never from the package's own intermediate results.
"""

import functools
import json

import cv2
import numpy as np
import pytest
import shapely
from reference import bim_checks as chk
from reference.bim_section_ref import cell_centres, cells_inside, write_synthetic

import ogm2pgbm_jax as og
from ogm2pgbm_jax.bim import ifc_to_maps, synthetic_office, synthetic_office_plan
from ogm2pgbm_jax.cli import main

PLAN = synthetic_office_plan()
STOREYS = [name for name, _ in PLAN.storeys]


@functools.lru_cache(maxsize=4)
def maps_of(**kw):
    return ifc_to_maps(write_synthetic(), **kw)


@functools.lru_cache(maxsize=4)
def reference(storey):
    sm = maps_of(merge=True)[storey]
    return chk.storey_reference(write_synthetic(), sm.storey.entity_id, sm.cut_z)


def plan_structure(storey_index, cut_z, *, walls_only=False):
    """Plan sections at world height cut_z: walls minus the openings they have at that height,
    plus columns and slabs (none of which reach the cut) when not walls_only."""
    polys = []
    elev = PLAN.storeys[storey_index][1]
    for w in PLAN.walls:
        if w.slope:
            continue  # the ramp's side walls are checked in the ramp test
        if not (w.z0 <= cut_z < w.z1):
            continue
        p = shapely.box(w.x0, w.y0, w.x1, w.y1)
        for op in w.openings:
            if w.z0 + op.z0 <= cut_z < w.z0 + op.z1:
                if w.along_x:
                    p = p.difference(shapely.box(w.x0 + op.s0, w.y0 - 1, w.x0 + op.s1, w.y1 + 1))
                else:
                    p = p.difference(shapely.box(w.x0 - 1, w.y0 + op.s0, w.x1 + 1, w.y0 + op.s1))
        polys.append(p)
    if not walls_only:
        for x0, y0, x1, y1, s in PLAN.columns:
            if PLAN.storeys[s][1] <= cut_z < PLAN.storeys[s][1] + PLAN.wall_height:
                polys.append(shapely.box(x0, y0, x1, y1))
    del elev
    return shapely.union_all(polys)


def ramp_cells(grid):
    x0, x1, y0, y1, *_ = PLAN.ramp
    c = cell_centres(grid.origin[:2], grid.resolution, grid.shape)
    return (c[..., 0] > x0) & (c[..., 0] < x1) & (c[..., 1] > y0) & (c[..., 1] < y1)


# --------------------------------------------------------------------------------------
# The IFC file
# --------------------------------------------------------------------------------------
def test_synthetic_office_is_a_valid_ifc4_with_what_the_issue_asks(tmp_path):
    import ifcopenshell
    import ifcopenshell.util.element as ue
    import ifcopenshell.validate

    path = synthetic_office(tmp_path / "office.ifc")
    model = ifcopenshell.open(str(path))
    log = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(model, log)
    assert model.schema == "IFC4" and log.statements == []
    storeys = model.by_type("IfcBuildingStorey")
    assert sorted(s.Name for s in storeys) == sorted(STOREYS)
    spaces = model.by_type("IfcSpace")
    rooms = [s for s in spaces if "corridor" not in s.Name and "passage" not in s.Name]
    assert len(rooms) >= 8 and any("corridor" in s.Name for s in spaces)
    assert all(ue.get_aggregate(s) in storeys for s in spaces)
    # Every room has a door: a door opening in a wall that bounds the room.
    for room in (r for r in PLAN.rooms if "corridor" not in r.name and "passage" not in r.name):
        ring = shapely.box(room.x0, room.y0, room.x1, room.y1).buffer(0.2)
        doors = [op for w in PLAN.walls for op in w.openings if op.kind == "door"
                 and ring.intersects(door_box(w, op)) and ring.contains(door_box(w, op).centroid)]
        assert doors, room.name
    doors, windows = model.by_type("IfcDoor"), model.by_type("IfcWindow")
    assert len(doors) >= 13 and len(windows) >= 10
    assert all(d.FillsVoids for d in doors + windows)
    thick = {round(w.thickness, 3) for w in PLAN.walls}
    assert len(thick) >= 4
    ramp = model.by_type("IfcRamp")
    assert len(ramp) == 1 and model.by_type("IfcRampFlight")
    # The ramp joins the two floor levels.
    _, _, _, _, z_low, z_high, _ = PLAN.ramp
    assert (z_low, z_high) == (PLAN.storeys[0][1], PLAN.storeys[1][1])


def door_box(w, op):
    if w.along_x:
        return shapely.box(w.x0 + op.s0, w.y0, w.x0 + op.s1, w.y1)
    return shapely.box(w.x0, w.y0 + op.s0, w.x1, w.y0 + op.s1)


def test_synthetic_office_is_deterministic(tmp_path):
    a = synthetic_office(tmp_path / "a" / "office.ifc").read_bytes()
    b = synthetic_office(tmp_path / "b" / "office.ifc").read_bytes()
    assert a == b


def test_two_geometry_threads_give_the_same_maps():
    two = ifc_to_maps(write_synthetic(), num_threads=2)
    for a, b in zip(maps_of(merge=True).storeys, two.storeys):
        assert a.grid == b.grid


def test_millimetre_version_gives_the_same_maps_in_metres():
    metres = maps_of(merge=True)
    mm = ifc_to_maps(write_synthetic("mm"), merge=True)
    assert mm.unit_scale == pytest.approx(0.001) and metres.unit_scale == 1.0
    for a, b in zip(metres.storeys, mm.storeys):
        assert a.grid == b.grid
    assert metres.merged == mm.merged


# --------------------------------------------------------------------------------------
# The maps
# --------------------------------------------------------------------------------------
def test_storey_maps_share_one_frame():
    maps = maps_of(merge=True)
    assert [m.name for m in maps.storeys] == STOREYS
    g0, g1 = (m.grid for m in maps.storeys)
    assert g0.origin == g1.origin and g0.shape == g1.shape and g0.resolution == 0.05
    assert maps.merged.origin == g0.origin and maps.merged.shape == g0.shape
    # The frame is the building (44 x 14 m) plus 1 m, snapped to the resolution.
    assert g0.origin[:2] == (-1.0, -1.0) and g0.size_m == pytest.approx((46.0, 16.0))
    # Overlay: the walls both storeys cut (the west wing's) are the same cells in both maps.
    west = np.zeros(g0.shape, bool)
    west[:, : int(19.5 / 0.05)] = True
    assert np.array_equal(g0.occupied & west & g1.occupied, g0.occupied & west & ~(
        cells_inside(shapely.union_all([door_box(w, op) for w in PLAN.walls for op in w.openings
                                        if op.kind == "window"]), g0.origin[:2], 0.05, g0.shape)))


@pytest.mark.parametrize("storey", STOREYS)
def test_rooms_are_free_and_joined_through_their_doors(storey):
    grid = maps_of(merge=True)[storey].grid
    ref = reference(storey)
    labels = chk.free_labels(grid)
    cells = chk.space_cells(grid, ref)
    assert len(cells) == sum(r.storey == STOREYS.index(storey) for r in PLAN.rooms)
    for name, rc in cells.items():
        assert grid.data[rc] == 0, name
    joins = chk.door_joins(ref)
    assert len(joins) >= 6
    for door, spaces in joins:
        # (Doors of the other wing join no space of this storey.)
        assert len({labels[cells[s]] for s in spaces}) <= 1, door
    assert sum(len(s) == 2 for _, s in joins) >= 5
    # Every room has a door: the storey's indoor free space is one region.
    assert labels.max() == 1
    # The plan's room rectangles, shrunk by a cell, are free except at the columns.
    cols = shapely.union_all([shapely.box(*c[:4]).buffer(0.06) for c in PLAN.columns])
    for room in PLAN.rooms:
        if room.storey != STOREYS.index(storey) or room.slope:
            continue
        inner = shapely.box(room.x0, room.y0, room.x1, room.y1).buffer(-0.06).difference(cols)
        cells_in = cells_inside(inner, grid.origin[:2], grid.resolution, grid.shape)
        assert grid.free[cells_in].all(), room.name


@pytest.mark.parametrize("storey", STOREYS)
def test_no_free_cell_outside_the_building_and_windows_closed(storey):
    grid = maps_of(merge=True)[storey].grid
    outline = shapely.Polygon(PLAN.outline)
    assert chk.free_outside(grid, outline) == 0
    ref = reference(storey)
    assert chk.free_outside(grid, chk.envelope(ref)) == 0
    assert chk.window_cells_free(grid, ref) == 0 and chk.leaks_to_outside(grid, ref) == 0
    # The floor-to-ceiling windows are cut at this height, so the check is not vacuous.
    assert ref.window_openings.area > 1.0
    # Every exterior door lets the free space reach the building's outline.
    rows, cols = np.nonzero(grid.free)
    c = cell_centres(grid.origin[:2], grid.resolution, grid.shape)[rows, cols]
    d = shapely.distance(outline.exterior, shapely.points(c))
    assert (d < 0.06).sum() > 0


@pytest.mark.parametrize("storey", STOREYS)
def test_walls_appear_where_the_plan_has_walls(storey):
    sm = maps_of(merge=True)[storey]
    grid = sm.grid
    ramp = ramp_cells(grid)
    walls = plan_structure(STOREYS.index(storey), sm.cut_z, walls_only=True)
    fp = cells_inside(walls, grid.origin[:2], grid.resolution, grid.shape) & ~ramp
    assert grid.occupied[fp].mean() >= 0.95
    # Obstacles lie within one cell of the plan's structure (walls of both storeys that reach
    # the cut, columns), outside the ramp region.
    structure = shapely.union_all([plan_structure(i, sm.cut_z) for i in range(2)])
    rows, cols = np.nonzero(grid.occupied & ~ramp)
    c = cell_centres(grid.origin[:2], grid.resolution, grid.shape)[rows, cols]
    assert np.mean(shapely.distance(structure, shapely.points(c)) > grid.resolution) <= 0.02
    # The same against the model's own geometry.
    ref = reference(storey)
    assert chk.wall_coverage(grid, ref, ignore=ramp) >= 0.95
    assert chk.far_obstacle_fraction(grid, ref, ignore=ramp) <= 0.02


def ramp_profile(grid):
    """Along the ramp (x in 20.1 .. 29.9 m): obstacle share of the side walls' cells and
    free share of the ramp's surface between them, per metre of ramp."""
    x0, x1, *_ = PLAN.ramp
    sides = [w for w in PLAN.walls if w.slope]
    c = cell_centres(grid.origin[:2], grid.resolution, grid.shape)
    walls_ok, surface_free = [], []
    for a in np.arange(x0 + 0.1, x1 - 0.1, 1.0):
        band = (c[..., 0] > a) & (c[..., 0] < min(a + 1.0, x1 - 0.1))
        wall = np.zeros(grid.shape, bool)
        for w in sides:
            wall |= band & (c[..., 1] > w.y0) & (c[..., 1] < w.y1)
        surface = band & (c[..., 1] > 6.0 + 0.06) & (c[..., 1] < 8.0 - 0.06)
        walls_ok.append(grid.occupied[wall].mean())
        surface_free.append(grid.free[surface].mean())
    return np.array(walls_ok), np.array(surface_free)


@pytest.mark.parametrize("storey", STOREYS)
def test_ramp_is_cut_parallel_to_its_surface(storey):
    sm = maps_of(merge=True)[storey]
    assert len(sm.ramps) == 1
    ramp = sm.ramps[0]
    assert ramp.ifc_class == "IfcRampFlight"
    assert ramp.slope_deg == pytest.approx(np.degrees(np.arctan(0.08)), abs=1e-6)
    walls, surface = ramp_profile(sm.grid)
    assert (walls >= 0.95).all(), walls  # the side walls over the whole length
    assert (surface == 1.0).all(), surface  # and the ramp's surface free, not its slab


def test_horizontal_cut_would_show_the_ramp_slab():
    # The contrast that makes the test above meaningful: forcing a horizontal floor, the cut
    # at 0.35 m runs into the ramp wherever its surface is higher (x > 24.4 m).
    sm = ifc_to_maps(write_synthetic(), floor_normal=(0, 0, 1))["Ground floor"]
    assert sm.ramps == () and sm.floor_normal == (0.0, 0.0, 1.0)
    _, surface = ramp_profile(sm.grid)
    x = np.arange(PLAN.ramp[0] + 0.1, PLAN.ramp[1] - 0.1, 1.0)
    assert (surface[x + 1.0 < 24.4] == 1.0).all() and (surface[x > 24.5] == 0.0).all()


def test_merge_takes_each_storey_in_its_own_footprint():
    maps = maps_of(merge=True)
    merged, g0, g1 = maps.merged, maps.storeys[0].grid, maps.storeys[1].grid
    assert maps.merged_from == tuple(STOREYS)
    c = cell_centres(merged.origin[:2], merged.resolution, merged.shape)
    west = c[..., 0] < 20.0
    east = c[..., 0] > 30.05
    assert np.array_equal(merged.data[west], g0.data[west])
    assert np.array_equal(merged.data[east], g1.data[east])
    # In the west wing the upper level's cut (1.15 m) runs through the windows (sills 0.9 m):
    # the merged map has the ground floor's closed walls there, not the upper level's gaps.
    windows = shapely.union_all([door_box(w, op) for w in PLAN.walls for op in w.openings
                                 if op.kind == "window" and op.z0 == 0.9 and w.storey == 0])
    wcells = cells_inside(windows, merged.origin[:2], merged.resolution, merged.shape)
    assert (merged.data[wcells] == 100).all() and (g1.data[wcells] == -1).all()
    # One free region through the ramp; every room of both storeys is free.
    labels = chk.free_labels(merged)
    assert labels.max() == 1
    for storey in STOREYS:
        for rc in chk.space_cells(merged, reference(storey)).values():
            assert merged.data[rc] == 0


def test_include_and_exclude_change_the_obstacle_layer():
    base = maps_of(merge=True)["Ground floor"].grid
    columns = shapely.union_all([shapely.box(*c[:4]) for c in PLAN.columns])
    cells = cells_inside(columns, base.origin[:2], base.resolution, base.shape)
    assert base.occupied[cells].all()
    without = ifc_to_maps(write_synthetic(), exclude=["IfcColumn"])["Ground floor"].grid
    assert without.free[cells].all()
    assert np.array_equal(without.occupied, base.occupied & ~cv2.dilate(
        cells.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool))
    # Doors as obstacles (closed doors): the rooms are cut off from the corridor.
    closed = ifc_to_maps(write_synthetic(), include=["IfcDoor"])["Ground floor"].grid
    assert chk.free_labels(closed).max() >= 9


def test_cli_writes_maps_summary_and_previews_deterministically(tmp_path, capsys):
    outs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        assert main(["ifc2ogm", "-o", str(out), "--merge", "--preview"]) == 0
        outs.append(out)
    text = capsys.readouterr().out
    assert "'Ground floor' -> ground-floor.yaml" in text and "merged.yaml" in text
    names = sorted(p.name for p in outs[0].iterdir())
    assert names == sorted(["synthetic_office.ifc", "storeys.json", "merged.pgm", "merged.yaml",
                            "merged.png"] + [f"{s}.{e}" for s in ("ground-floor", "upper-level")
                                             for e in ("pgm", "yaml", "png")])
    for n in names:
        assert (outs[0] / n).read_bytes() == (outs[1] / n).read_bytes(), n
    summary = json.loads((outs[0] / "storeys.json").read_text())
    maps = maps_of(merge=True)
    assert [s["name"] for s in summary["storeys"]] == STOREYS
    for s, m in zip(summary["storeys"], maps.storeys):
        assert s["elevation_m"] == pytest.approx(m.elevation)
        assert s["cut_height_m"] == 0.35 and s["cut_z_m"] == pytest.approx(m.elevation + 0.35)
        assert s["counts"] == m.counts and s["files"]["yaml"] == f"{m.slug}.yaml"
        assert len(s["slanted_regions"]) == 1
        assert og.load_map(outs[0] / s["files"]["yaml"]) == m.grid
        img = cv2.imread(str(outs[0] / s["files"]["png"]))
        assert img is not None and img.shape[0] > 100
    assert summary["merged"]["storeys"] == STOREYS
    assert og.load_map(outs[0] / "merged.yaml") == maps.merged
    assert summary["skipped"] == [] and summary["resolution"] == 0.05
    assert summary["origin"] == [-1.0, -1.0, 0.0]


def test_cli_storey_selection_and_options(tmp_path, capsys):
    out = tmp_path / "one"
    model = write_synthetic()
    assert main(["ifc2ogm", str(model), "-o", str(out), "--storey", "upper-level",
                 "--resolution", "0.1", "--cut-height", "0.5"]) == 0
    summary = json.loads((out / "storeys.json").read_text())
    assert [s["name"] for s in summary["storeys"]] == ["Upper level"]
    assert summary["resolution"] == 0.1 and summary["storeys"][0]["cut_z_m"] == pytest.approx(1.3)
    grid = og.load_map(out / "upper-level.yaml")
    assert grid.resolution == 0.1 and grid.shape == (160, 460)
    assert not (out / "ground-floor.yaml").exists() and model.exists()


@pytest.mark.parametrize("storey", STOREYS)
def test_cut_elements_are_those_the_plan_puts_at_the_cut(storey):
    sm = maps_of(merge=True)[storey]
    z = sm.cut_z
    walls = sum(1 for w in PLAN.walls if w.slope or w.z0 <= z < w.z1)  # side walls: parallel cut
    columns = sum(1 for c in PLAN.columns if PLAN.storeys[c[4]][1] <= z < PLAN.wall_height
                  + PLAN.storeys[c[4]][1])
    assert sm.cut_elements == {"IfcColumn": columns, "IfcWall": walls}
