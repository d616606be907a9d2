"""IFC -> OGM on the public models in ../shared/data/ifc (skipped without them).

duplex.ifc (IFC2X3, 4 storeys), AC20-FZK-Haus.ifc (IFC4), IfcOpenHouse_IFC4.ifc (millimetres):
each storey map is checked against the model's own geometry, cut independently with
IfcOpenShell's 3D opening booleans (``reference.bim_checks``).
"""

import functools

import numpy as np
import pytest
from conftest import SHARED_DATA
from reference import bim_checks as chk
from reference.bim_section_ref import model_meshes

from ogm2pgbm_jax.bim import ifc_to_maps

IFC = SHARED_DATA / "ifc"
MODELS = ["duplex.ifc", "AC20-FZK-Haus.ifc", "IfcOpenHouse_IFC4.ifc"]

#: Spaces whose interior point is not free at the cut, with the reason.
SPACE_EXCEPTIONS = {
    ("duplex.ifc", "R301"): "the roof 'space' begins at 6.00 m, inside the 0.46 m roof slab that "
                            "the cut at 6.35 m crosses: the slab's section fills it",
}
#: Storeys whose indoor free space is more than one region although every room has a door.
REGION_EXCEPTIONS = {
    ("duplex.ifc", "Level 1"): (2, ("two dwellings (spaces A*, B*) behind a party wall, no "
                                    "door between them: one region per dwelling")),
    ("duplex.ifc", "Level 2"): (2, "two dwellings (spaces A*, B*), as on Level 1"),
    ("duplex.ifc", "T/FDN"): (2, ("foundation level: the crawl spaces under the two dwellings, "
                                  "no rooms or doors")),
}


def params():
    if not IFC.exists():
        return [pytest.param(None, marks=pytest.mark.skip(reason="../shared/data not present"))]
    return [pytest.param(m, id=m) for m in MODELS]


@functools.lru_cache(maxsize=4)
def maps_of(name):
    return ifc_to_maps(IFC / name)


@functools.lru_cache(maxsize=16)
def reference(name, storey_name):
    sm = maps_of(name)[storey_name]
    return chk.storey_reference(IFC / name, sm.storey.entity_id, sm.cut_z)


def storeys_of(name):
    return [m.name for m in maps_of(name).storeys]


@pytest.mark.parametrize("name", params())
def test_every_storey_is_mapped_in_one_frame(name):
    maps = maps_of(name)
    import ifcopenshell

    expected = len(ifcopenshell.open(str(IFC / name)).by_type("IfcBuildingStorey"))
    assert len(maps.storeys) == expected and not maps.skipped
    first = maps.storeys[0].grid
    for m in maps.storeys:
        assert m.grid.origin == first.origin and m.grid.shape == first.shape
        assert m.grid.resolution == 0.05
    # The frame covers the model's elements (metres, whatever the model's unit).
    xy = np.concatenate([v[:, :2] for _, (_, _, v, _) in model_meshes(str(IFC / name)).items()])
    lo = np.array(first.origin[:2])
    hi = lo + np.array(first.size_m)
    assert (xy.min(0) >= lo).all() and (xy.max(0) <= hi).all()
    assert (xy.min(0) - lo).max() < 1.5 and (hi - xy.max(0)).max() < 1.5  # 1 m margin


@pytest.mark.parametrize("name", params())
def test_spaces_are_free_and_doors_join_them(name):
    checked = 0
    for storey in storeys_of(name):
        grid = maps_of(name)[storey].grid
        ref = reference(name, storey)
        labels = chk.free_labels(grid)
        cells = chk.space_cells(grid, ref)
        for space, (r, c) in cells.items():
            if (name, space) in SPACE_EXCEPTIONS:
                assert grid.data[r, c] != 0, f"exception {space} no longer needed"
                continue
            assert grid.data[r, c] == 0, f"{name} {storey}: space {space} is not free"
            checked += 1
        for door, spaces in chk.door_joins(ref):
            comps = {labels[cells[s]] for s in spaces if (name, s) not in SPACE_EXCEPTIONS}
            assert len(comps) <= 1 and 0 not in comps, f"{door} joins {spaces} in {comps}"
    if name != "IfcOpenHouse_IFC4.ifc":  # the only model without any IfcSpace
        assert checked >= 6


@pytest.mark.parametrize("name", params())
def test_indoor_free_space_is_one_region_per_storey(name):
    for storey in storeys_of(name):
        grid = maps_of(name)[storey].grid
        if not grid.free.any() or storey == "Roof":
            continue  # the duplex roof: only the two skylight holes of its slab are free
        labels = chk.free_labels(grid)
        expected, _reason = REGION_EXCEPTIONS.get((name, storey), (1, ""))
        assert labels.max() == expected, f"{name} {storey}: {labels.max()} free regions"
        if expected == 2 and storey.startswith("Level"):
            cells = chk.space_cells(grid, reference(name, storey))
            for dwelling in "AB":
                comps = {labels[rc] for s, rc in cells.items() if s.startswith(dwelling)}
                assert len(comps) == 1


@pytest.mark.parametrize("name", params())
def test_no_free_cell_outside_the_envelope_and_windows_stay_closed(name):
    for storey in storeys_of(name):
        grid = maps_of(name)[storey].grid
        ref = reference(name, storey)
        assert chk.free_outside(grid, chk.envelope(ref)) == 0, storey
        assert chk.free_off_slabs(grid, ref) == 0, storey
        assert chk.window_cells_free(grid, ref) == 0, storey
        assert chk.leaks_to_outside(grid, ref) == 0, storey


@pytest.mark.parametrize("name", params())
def test_walls_appear_where_the_model_has_walls(name):
    for storey in storeys_of(name):
        grid = maps_of(name)[storey].grid
        ref = reference(name, storey)
        assert chk.wall_coverage(grid, ref) >= 0.95, storey
        assert chk.far_obstacle_fraction(grid, ref) <= 0.02, storey


def test_windows_are_cut_in_the_duplex():
    # Level 1's floor-to-ceiling windows (sills 0.1 m) and Level 2's (0.1 m above 3.1 m) are
    # cut at 0.35 m: the window checks above are not vacuous there.
    if not IFC.exists():
        pytest.skip("../shared/data not present")
    for storey in ("Level 1", "Level 2"):
        ref = reference("duplex.ifc", storey)
        assert ref.window_openings.area > 1.0
        assert len(chk.door_joins(ref)) >= 6


def test_millimetre_model_gives_metres():
    if not IFC.exists():
        pytest.skip("../shared/data not present")
    maps = maps_of("IfcOpenHouse_IFC4.ifc")
    assert maps.unit_scale == pytest.approx(0.001)
    grid = maps.storeys[0].grid
    rows, cols = np.nonzero(grid.occupied)
    x = grid.origin[0] + (np.array([cols.min(), cols.max() + 1])) * grid.resolution
    y = grid.origin[1] + (np.array([rows.min(), rows.max() + 1])) * grid.resolution
    # The walls enclose x -5.0 .. 5.0, y -0.18 .. 5.18 m (the walls' own coordinates).
    walls = [v for _, (c, _, v, _) in model_meshes(str(IFC / "IfcOpenHouse_IFC4.ifc")).items()
             if c == "IfcWallStandardCase"]
    w = np.concatenate(walls)
    assert x == pytest.approx([w[:, 0].min(), w[:, 0].max()], abs=0.051)
    assert y == pytest.approx([w[:, 1].min(), w[:, 1].max()], abs=0.051)
    assert 9.9 < x[1] - x[0] < 10.2
