"""Bad input to IFC -> OGM: one clear line, exit 1 from the CLI, nothing written or lost."""

import subprocess
import sys

import numpy as np
import pytest
from reference.bim_section_ref import write_synthetic

from ogm2pgbm_jax.bim import IfcModelError, ifc_to_maps
from ogm2pgbm_jax.cli import main
from ogm2pgbm_jax.errors import Ogm2PgbmError, ParameterError


def small_model(path, storeys=(("Ground", 0.0, True),)):
    """An IFC4 file with the given storeys (name, elevation, with a wall?) and one building;
    ``storeys=()`` gives a model without any storey (the wall sits in the building)."""
    import ifcopenshell
    import ifcopenshell.api.aggregate
    import ifcopenshell.api.context
    import ifcopenshell.api.geometry
    import ifcopenshell.api.root
    import ifcopenshell.api.spatial
    import ifcopenshell.api.unit

    api = ifcopenshell.api
    f = ifcopenshell.file(schema="IFC4")
    project = api.root.create_entity(f, ifc_class="IfcProject", name="p")
    api.unit.assign_unit(f, units=[api.unit.add_si_unit(f, unit_type="LENGTHUNIT")])
    ctx = api.context.add_context(f, context_type="Model")
    body = api.context.add_context(f, context_type="Model", context_identifier="Body",
                                   target_view="MODEL_VIEW", parent=ctx)
    building = api.root.create_entity(f, ifc_class="IfcBuilding", name="b")
    api.aggregate.assign_object(f, products=[building], relating_object=project)
    api.geometry.edit_object_placement(f, product=building, matrix=np.eye(4))
    holders = []
    for name, z, with_wall in storeys:
        st = api.root.create_entity(f, ifc_class="IfcBuildingStorey", name=name)
        m = np.eye(4)
        m[2, 3] = z
        api.geometry.edit_object_placement(f, product=st, matrix=m)
        api.aggregate.assign_object(f, products=[st], relating_object=building)
        if with_wall:
            holders.append((st, z))
    if not storeys:
        holders.append((building, 0.0))
    for holder, z in holders:
        wall = api.root.create_entity(f, ifc_class="IfcWall", name="w")
        rep = api.geometry.add_wall_representation(f, context=body, length=4, height=3,
                                                   thickness=0.2)
        api.geometry.assign_representation(f, product=wall, representation=rep)
        m = np.eye(4)
        m[2, 3] = z
        api.geometry.edit_object_placement(f, product=wall, matrix=m)
        api.spatial.assign_container(f, products=[wall], relating_structure=holder)
    f.write(str(path))
    return path


def cli_error(capsys, argv):
    """Run the CLI in-process; return its stderr, asserting exit 1 and a single error line."""
    assert main(argv) == 1
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("ogm2pgbm-jax: error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture
def untouched(tmp_path):
    """An output folder holding one file; the test checks it is left exactly as it was."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    yield out
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    assert (out / "keep.txt").read_text() == "mine"


def test_missing_file(capsys, tmp_path, untouched):
    with pytest.raises(IfcModelError, match="file not found"):
        ifc_to_maps(tmp_path / "nope.ifc")
    line = cli_error(capsys, ["ifc2ogm", str(tmp_path / "nope.ifc"), "-o", str(untouched)])
    assert "nope.ifc: file not found" in line


@pytest.mark.parametrize("content", [b"hello, this is a text file\n", bytes(range(256)) * 4,
                                     b"ISO-10303-21;\nHEADER;\nENDSEC;\n"])
def test_not_an_ifc_file(capsys, tmp_path, untouched, content):
    bad = tmp_path / "model.ifc"
    bad.write_bytes(content)
    with pytest.raises(IfcModelError, match="not .*IFC file"):
        ifc_to_maps(bad)
    line = cli_error(capsys, ["ifc2ogm", str(bad), "-o", str(untouched)])
    assert str(bad) in line and "IFC" in line
    assert bad.read_bytes() == content


def test_folder_instead_of_file(capsys, tmp_path, untouched):
    line = cli_error(capsys, ["ifc2ogm", str(tmp_path), "-o", str(untouched)])
    assert "is a folder" in line


def test_ifc_without_storeys(capsys, tmp_path, untouched):
    model = small_model(tmp_path / "nostorey.ifc", storeys=())
    with pytest.raises(IfcModelError, match="no IfcBuildingStorey"):
        ifc_to_maps(model)
    line = cli_error(capsys, ["ifc2ogm", str(model), "-o", str(untouched)])
    assert "nostorey.ifc" in line and "no IfcBuildingStorey" in line


def test_requested_storey_with_nothing_cut(capsys, tmp_path, untouched):
    model = small_model(tmp_path / "two.ifc", (("Ground", 0.0, True), ("Attic", 3.0, False)))
    with pytest.raises(IfcModelError, match="no element of the obstacle classes is cut"):
        ifc_to_maps(model, storeys=["Attic"])
    line = cli_error(capsys, ["ifc2ogm", str(model), "-o", str(untouched), "--storey", "Attic"])
    assert "'Attic'" in line and "z = 3.350 m" in line
    # With all storeys requested, the empty one is skipped and listed.
    maps = ifc_to_maps(model)
    assert [m.name for m in maps.storeys] == ["Ground"]
    assert [s.storey.name for s in maps.skipped] == ["Attic"]
    assert "no element of the obstacle classes is cut" in maps.skipped[0].reason


@pytest.mark.parametrize("value", ["0", "-0.05", "nan", "inf"])
def test_resolution_must_be_positive(capsys, untouched, value):
    model = write_synthetic()
    with pytest.raises(ParameterError, match="resolution must be a finite number > 0"):
        ifc_to_maps(model, resolution=float(value))
    line = cli_error(capsys, ["ifc2ogm", str(model), "-o", str(untouched), "--resolution", value])
    assert "resolution" in line and "m/cell" in line


def test_cut_height_above_the_storey(capsys, untouched):
    model = write_synthetic()  # the ground floor is 0.8 m high (the upper level's elevation)
    with pytest.raises(ParameterError, match="cut height 1 m is above storey 'Ground floor'"):
        ifc_to_maps(model, cut_height=1.0, storeys=["Ground floor"])
    line = cli_error(capsys, ["ifc2ogm", str(model), "-o", str(untouched), "--cut-height", "1",
                              "--storey", "Ground floor"])
    assert "'Ground floor' (0.800 m high" in line
    # All storeys: the ground floor is skipped with its reason, the upper level is mapped.
    maps = ifc_to_maps(model, cut_height=1.0)
    assert [m.name for m in maps.storeys] == ["Upper level"]
    assert "above storey 'Ground floor'" in maps.skipped[0].reason
    # Above every storey: nothing to map.
    with pytest.raises(IfcModelError, match="no storey could be mapped"):
        ifc_to_maps(model, cut_height=50.0)
    for bad in ("0", "-1"):
        cli_error(capsys, ["ifc2ogm", str(model), "-o", str(untouched), "--cut-height", bad])


def test_unknown_storey_lists_the_valid_ones(capsys, untouched):
    model = write_synthetic()
    with pytest.raises(IfcModelError, match="unknown storey 'Level 9'"):
        ifc_to_maps(model, storeys=["Level 9"])
    line = cli_error(capsys, ["ifc2ogm", str(model), "-o", str(untouched), "--storey", "Level 9"])
    assert "the model's storeys are 'Ground floor', 'Upper level'" in line


def test_bad_classes_normals_and_outputs(capsys, tmp_path, untouched):
    model = write_synthetic()
    line = cli_error(capsys, ["ifc2ogm", str(model), "-o", str(untouched), "--include", "IfcWal"])
    assert "'IfcWal' is not an entity of schema IFC4" in line
    line = cli_error(capsys, ["ifc2ogm", str(model), "-o", str(untouched), "--exclude",
                              "IfcPropertySet"])
    assert "not a subtype of IfcProduct" in line
    line = cli_error(capsys, ["ifc2ogm", str(model), "-o", str(untouched), "--floor-normal",
                              "1", "0", "0"])
    assert "must point upwards" in line
    line = cli_error(capsys, ["ifc2ogm", str(model), "-o", str(untouched), "--floor-normal",
                              "0", "0", "0"])
    assert "must point upwards" in line
    line = cli_error(capsys, ["ifc2ogm", str(model), "-o", str(untouched / "keep.txt")])
    assert "keep.txt is an existing file" in line


def test_merge_of_overlapping_storeys_is_refused(capsys, untouched):
    from conftest import SHARED_DATA

    duplex = SHARED_DATA / "ifc" / "duplex.ifc"
    if not duplex.exists():
        pytest.skip("../shared/data not present")
    line = cli_error(capsys, ["ifc2ogm", str(duplex), "-o", str(untouched), "--merge",
                              "--storey", "Level 1", "Level 2"])
    assert "cannot merge storeys 'Level 1' and 'Level 2'" in line


def test_no_output_overwrites_the_model(capsys, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    model = out / "storeys.json"
    model.write_bytes(write_synthetic().read_bytes())
    before = model.read_bytes()
    line = cli_error(capsys, ["ifc2ogm", str(model), "-o", str(out)])
    assert "would overwrite the input model" in line
    assert model.read_bytes() == before and sorted(p.name for p in out.iterdir()) == [
        "storeys.json"]


def test_errors_are_library_errors():
    # Everything above is an Ogm2PgbmError, so the CLI prints it as one line.
    assert issubclass(IfcModelError, Ogm2PgbmError) and issubclass(ParameterError, Ogm2PgbmError)


def test_process_exit_code_and_no_traceback(tmp_path):
    bad = tmp_path / "x.ifc"
    bad.write_text("not ifc")
    proc = subprocess.run([sys.executable, "-m", "ogm2pgbm_jax", "ifc2ogm", str(bad), "-o",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert proc.stderr.strip().count("\n") == 0, proc.stderr
    assert proc.stderr.startswith("ogm2pgbm-jax: error:") and "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()
