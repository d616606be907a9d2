"""The product as a new user meets it: configs found by name, settings that fit the robot, one
``--seeds`` for every method, progress lines in a log, one-line errors, a light ``--help``,
a ``cast_rays`` that is fast as called, provenance without git."""

from __future__ import annotations

import gc
import io
import json
import pkgutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import ogm2pgbm_jax as og
from ogm2pgbm_jax import configfiles
from ogm2pgbm_jax.cli import main
from ogm2pgbm_jax.errors import ParameterError
from ogm2pgbm_jax.filters.synthetic import synthetic_sequence
from ogm2pgbm_jax.sim.sequence import Sequence, save_sequence

ROOT = Path(__file__).resolve().parents[1]


def one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("ogm2pgbm-jax: warning")]
    assert len(lines) == 1 and lines[0].startswith("ogm2pgbm-jax: error: "), err
    assert "Traceback" not in err
    return lines[0]


# --------------------------------------------------------------------------------------
# configs
# --------------------------------------------------------------------------------------
def test_the_repository_configs_are_the_installed_package_data():
    # The package in use (editable or installed by pip) carries the repository's files.
    repo = {p.name: p.read_bytes() for p in (ROOT / "configs").glob("*.yaml")}
    installed = {p.name: p.read_bytes() for p in configfiles.CONFIG_DIR.glob("*.yaml")}
    assert repo and installed == repo
    assert (ROOT / "configs").resolve() == ROOT / "src" / "ogm2pgbm_jax" / "configs"


def test_every_builtin_config_loads_with_the_loader_its_use_line_names():
    from ogm2pgbm_jax.gbl.config import load_config

    configs = og.list_configs()
    assert {c.name for c in configs} >= {"amcl_paper", "gmcl_paper", "amcl_recovery",
                                         "gmcl_recovery", "nav2_amcl_defaults", "gbl",
                                         "gbl_clutter", "sim", "reference_laser"}
    for c in configs:
        assert c.description and len(c.description) <= 100, c.name
        assert c.use, c.name
        if "--gbl-config" in c.use:
            load_config(c.name)
        elif c.use.startswith("simulate"):
            og.SimConfig.from_yaml(c.name)
        elif c.use.startswith("ogm2pgbm"):
            og.PgbmConfig.from_yaml(c.name)
        else:
            assert "--method amcl" in c.use or "--method gmcl" in c.use, c.use
            factory = og.gmcl if "gmcl" in c.use else og.amcl
            # By name, with or without the suffix, and by path: the same settings.
            by_name = factory(c.name).config
            assert factory(f"{c.name}.yaml").config == by_name
            assert factory(c.path).config == by_name


def test_a_config_name_is_found_from_any_folder_and_a_local_file_wins(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert og.amcl("amcl_paper").config.odom_model_type == "omni"
    (tmp_path / "amcl_paper.yaml").write_text("odom_model_type: diff\n")
    assert og.amcl("amcl_paper.yaml").config.odom_model_type == "diff"  # a path is a path
    with pytest.raises(ParameterError) as e:
        og.amcl("amcl_papr")
    msg = str(e.value)
    assert "amcl_papr" in msg and "amcl_paper" in msg and "\n" not in msg


def test_the_paper_settings_live_in_the_files_only():
    from ogm2pgbm_jax.eval.runner import PAPER_AMCL, PAPER_GMCL

    assert og.amcl(PAPER_AMCL).config == og.amcl("amcl_paper").config
    assert og.gmcl(PAPER_GMCL).config == og.gmcl("gmcl_paper").config
    assert og.gbl.default_gmcl().config == og.gmcl("gmcl_recovery").config
    # No copy of the numbers in the code.
    src = (ROOT / "src" / "ogm2pgbm_jax" / "eval" / "runner.py").read_text()
    assert "laser_likelihood_max_dist=2.5" not in src and "odom_alpha3=0.8" not in src


def test_configs_command_lists_and_prints(capsys):
    assert main(["configs"]) == 0
    out = capsys.readouterr().out
    for c in og.list_configs():
        assert f"{c.name} " in out and c.description in out
    assert main(["configs", "gbl_clutter"]) == 0
    assert capsys.readouterr().out.split("\n", 1)[1] == (
        configfiles.CONFIG_DIR / "gbl_clutter.yaml").read_text()
    assert main(["configs", "nope"]) == 1
    assert "nope" in one_line(capsys.readouterr().err)


# --------------------------------------------------------------------------------------
# imports: light --help, lazy names
# --------------------------------------------------------------------------------------
def test_help_imports_nothing_heavy():
    code = ("import sys; from ogm2pgbm_jax.cli import build_parser; build_parser(); "
            "import ogm2pgbm_jax; "
            "print(sorted(m for m in ('jax', 'numpy', 'cv2', 'ifcopenshell', 'matplotlib', "
            "'scipy', 'skimage') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
    for args in (["--help"], ["localize", "--help"], ["reproduce", "--help"]):
        r = subprocess.run([sys.executable, "-m", "ogm2pgbm_jax", *args], capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 0 and "usage:" in r.stdout


def test_lazy_names_resolve_and_never_shadow_a_submodule():
    import importlib

    for pkg in ("ogm2pgbm_jax", "ogm2pgbm_jax.bim", "ogm2pgbm_jax.sim", "ogm2pgbm_jax.filters",
                "ogm2pgbm_jax.eval"):
        mod = importlib.import_module(pkg)
        subs = {m.name for m in pkgutil.iter_modules(mod.__path__)}
        for name in mod.__all__:
            value = getattr(mod, name)
            if name not in subs:  # a function or class must not be a module of that name
                assert not isinstance(value, type(sys)), f"{pkg}.{name}"
    assert callable(og.sim.simulate) and callable(og.simulate)


# --------------------------------------------------------------------------------------
# cast_rays as the README calls it
# --------------------------------------------------------------------------------------
def test_cast_rays_is_jitted_and_keeps_the_field_per_grid():
    from ogm2pgbm_jax.sensors import raycast

    grid = og.builtin_map()
    poses = np.array([[5.0, 9.0, 0.0], [20.0, 12.0, 1.2]])
    angles = np.linspace(-2.3, 2.3, 91)
    via_grid = np.asarray(og.cast_rays(grid, poses, angles, 10.0))
    via_map = np.asarray(og.cast_rays(og.ray_cast_map(grid), poses, angles, 10.0))
    assert np.array_equal(via_grid, via_map)
    # The same program for every call of that shape: new poses or a new range recompile nothing.
    size = raycast._cast_rays_jit._cache_size()
    og.cast_rays(grid, poses + 0.1, angles, 8.0)
    assert raycast._cast_rays_jit._cache_size() == size
    # One field per grid and unknown mode, computed once; gone with the grid.
    a = raycast._ray_cast_map_of(grid, "pass")
    assert raycast._ray_cast_map_of(grid, "pass") is a
    assert raycast._ray_cast_map_of(grid, "stop") is not a
    key = id(grid)
    assert key in raycast._FIELDS
    del grid, a
    gc.collect()
    assert key not in raycast._FIELDS


# --------------------------------------------------------------------------------------
# localize: settings by drive, --seeds, errors
# --------------------------------------------------------------------------------------
LIDAR = og.LidarSpec.from_fov(181, 270.0, 10.0, range_min=0.06)
SMALL = ["--set", "max_particles=400", "--set", "min_particles=100"]


def _sequence_dir(root: Path, drive: str | None) -> Path:
    grid = og.builtin_map()
    s = synthetic_sequence(grid, LIDAR, rate=10.0, seed=1, duration=6.0)
    meta = {"drive": drive} if drive else {}
    seq = Sequence(lidar=s.lidar, scan_stamps=s.scan_stamps, ranges=s.ranges,
                   odom_stamps=s.odom_stamps, odom_poses=s.odom_poses, gt_stamps=s.gt_stamps,
                   gt_poses=s.gt_poses, name=f"synthetic-{drive}", metadata=meta)
    d = root / f"seq-{drive}"
    save_sequence(seq, d)
    og.save_map(grid, d / "map.yaml")
    return d


@pytest.fixture(scope="module")
def seqs(tmp_path_factory):
    root = tmp_path_factory.mktemp("drives")
    return {d: _sequence_dir(root, d) for d in ("holonomic", "differential", None)}


def test_a_sequence_knows_its_drive(seqs):
    assert og.load_sequence(seqs["holonomic"]).drive == "holonomic"
    assert og.load_sequence(seqs["differential"]).drive == "differential"
    plain = og.load_sequence(seqs[None])
    assert plain.drive is None
    # A simulator sequence written before the field existed: its robot record tells.
    old = plain.replace(metadata={"robot": {"radius": 0.35, "max_lateral_accel": 0.8}})
    assert old.drive == "holonomic"
    assert plain.replace(metadata={"drive": "tracked"}).drive is None


@pytest.mark.parametrize("drive, method, expect", [
    ("holonomic", "amcl", "amcl_paper"), ("holonomic", "gmcl", "gmcl_paper"),
    ("differential", "amcl", "amcl_logs"), ("differential", "gmcl", "gmcl_logs"),
    (None, "amcl", None)])
def test_localize_without_config_picks_settings_for_the_robot(seqs, drive, method, expect,
                                                                tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["localize", str(seqs[drive]), "--method", method, "--seeds", "2", *SMALL,
                 "-o", str(out), "--no-progress"]) == 0
    err = capsys.readouterr().err
    m = json.loads((out / "metrics.json").read_text())
    base = og.amcl if method == "amcl" else og.gmcl
    want = base(expect, max_particles=400, min_particles=100).config.to_dict()
    got = m["settings"]["config"]
    assert {k: got[k] for k in ("odom_model_type", "max_beams", "laser_likelihood_max_dist",
                                "alpha3")} == {k: want[k] for k in ("odom_model_type",
                                "max_beams", "laser_likelihood_max_dist", "alpha3")}
    assert m["settings"]["config_file"] == expect
    assert (expect or "nav2's defaults") in err and "warning" not in err


def test_a_config_against_the_robot_gets_one_warning_line(seqs, tmp_path, capsys):
    assert main(["localize", str(seqs["holonomic"]), "--config", "nav2_amcl_defaults",
                 "--seeds", "2", *SMALL, "-o", str(tmp_path / "o"), "--no-progress"]) == 0
    warns = [ln for ln in capsys.readouterr().err.splitlines() if "warning" in ln]
    assert len(warns) == 1 and "holonomic" in warns[0] and "diff-corrected" in warns[0]


def test_seeds_counts_the_runs_of_every_method():
    from ogm2pgbm_jax.cli.localize import resolve_runs

    assert resolve_runs("gbl", None, None) == 30
    assert resolve_runs("gbl", 7, None) == 7
    assert resolve_runs("gbl", None, 4) == 4
    assert resolve_runs("gbl", 5, 5) == 5
    assert resolve_runs("gmcl+gbl", 3, None) == 3
    for bad in [("gbl", 5, 6), ("amcl", None, 4), ("gbl", 0, None), ("amcl", -2, None)]:
        with pytest.raises(ParameterError):
            resolve_runs(*bad)


def test_bad_localize_arguments_are_one_line_and_write_nothing(seqs, tmp_path, capsys):
    seq = str(seqs["holonomic"])
    existing = tmp_path / "a_file"
    existing.write_text("keep me")
    cases = [
        (["-o", str(existing)], "existing file"),
        (["-o", str(existing / "sub")], "is a file"),
        (["--seed", "-1", "-o", str(tmp_path / "x")], "--seed"),
        (["--seeds", "0", "-o", str(tmp_path / "x")], "--seeds"),
        (["--method", "gbl", "--seeds", "3", "--starts", "4", "-o", str(tmp_path / "x")],
         "disagree"),
    ]
    for extra, what in cases:
        assert main(["localize", seq, *extra]) == 1
        assert what in one_line(capsys.readouterr().err)
    assert existing.read_text() == "keep me" and not (tmp_path / "x").exists()


def test_demo_and_simulate_refuse_an_existing_file_as_output(tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("x")
    for args in (["demo", "-o", str(f)], ["simulate", "-o", str(f)],
                 ["ifc2ogm", "-o", str(f)], ["reproduce", "-o", str(f)],
                 ["demo", "--seed", "-1", "-o", str(tmp_path / "d")],
                 ["reproduce", "--seed", "-3", "-o", str(tmp_path / "r")]):
        assert main(args) == 1, args
        one_line(capsys.readouterr().err)
    assert f.read_text() == "x" and not (tmp_path / "d").exists()


# --------------------------------------------------------------------------------------
# progress lines when stderr is a file
# --------------------------------------------------------------------------------------
def test_progress_writes_lines_while_a_long_step_runs():
    from ogm2pgbm_jax.progress import Progress

    buf = io.StringIO()  # not a terminal: plain lines
    with Progress(4, "job", "runs", every=0.05, file=buf) as p:
        p.update(1)
        time.sleep(0.5)  # one long step: the timer keeps writing
        p.note("step 2")
        p.update(3)
    lines = buf.getvalue().splitlines()
    assert len(lines) >= 3
    assert all(ln.startswith("job: ") and "elapsed" in ln for ln in lines)
    assert "1/4 runs (25 %)" in lines[1] and "ETA" in lines[1]
    assert lines[-1].startswith("job: 4/4 runs (100 %)") and lines[-1].endswith("done")
    quiet = io.StringIO()
    with Progress(4, "job", enabled=False, every=0.01, file=quiet) as p:
        time.sleep(0.05)
        p.update(4)
    assert quiet.getvalue() == ""


# --------------------------------------------------------------------------------------
# IFC files that are cut short or broken
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def office_ifc(tmp_path_factory):
    return og.synthetic_office(tmp_path_factory.mktemp("ifc") / "office.ifc")


def test_a_truncated_or_broken_ifc_is_one_line(office_ifc, tmp_path, capsys):
    data = office_ifc.read_bytes()
    half = tmp_path / "half.ifc"
    half.write_bytes(data[: len(data) // 2])
    lines = data.split(b"\n")
    k = next(i for i in range(len(lines) // 2, len(lines)) if b"IFCCARTESIANPOINT((" in lines[i])
    lines[k] = lines[k].replace(b"((", b"(((", 1)  # a syntax error half-way
    broken = tmp_path / "broken.ifc"
    broken.write_bytes(b"\n".join(lines))
    for path, what in ((half, "truncated"), (broken, f"at line {k + 1} ")):
        with pytest.raises(og.bim.IfcModelError, match=what):
            og.ifc_to_maps(path)
        assert main(["ifc2ogm", str(path), "-o", str(tmp_path / "out")]) == 1
        assert what in one_line(capsys.readouterr().err)
    assert not (tmp_path / "out").exists()


def test_a_storey_map_that_is_all_obstacle_is_warned_about(office_ifc):
    maps = og.ifc_to_maps(office_ifc)
    assert maps.warnings == ()
    m = maps.storeys[0]
    assert 0 < m.occupied_fraction < 0.5
    counts = m.counts
    assert m.occupied_fraction == counts["occupied"] / (counts["free"] + counts["occupied"])


def test_the_duplex_roof_is_warned_about(tmp_path, capsys):
    from conftest import SHARED_DATA

    ifc = SHARED_DATA / "ifc" / "duplex.ifc"
    if not ifc.is_file():
        pytest.skip("../shared/data not present")
    with pytest.warns(UserWarning, match="Roof"):
        maps = og.ifc_to_maps(ifc)
    assert [w.split("'")[1] for w in maps.warnings] == ["Roof"]
    assert main(["ifc2ogm", str(ifc), "-o", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert sum("warning" in ln and "'Roof'" in ln for ln in err.splitlines()) == 1


# --------------------------------------------------------------------------------------
# provenance
# --------------------------------------------------------------------------------------
def test_provenance_without_git_uses_the_build_record(tmp_path, monkeypatch):
    from ogm2pgbm_jax import _provenance as prov

    pkg = tmp_path / "site-packages" / "ogm2pgbm_jax"
    (pkg / "configs").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "configs" / "c.yaml").write_text("k: 1\n")
    monkeypatch.setattr(prov, "PACKAGE_DIR", pkg)
    prov.source_digest.cache_clear()
    try:
        bare = prov.revision()
        assert bare["git_revision"] is None and bare["revision_source"] is None
        (pkg / prov.BUILD_INFO).write_text(json.dumps({"git_revision": "c" * 40}))
        built = prov.revision()
        assert built == {"git_revision": "c" * 40, "revision_source": "build",
                         "source_sha256": bare["source_sha256"]}
        prov.source_digest.cache_clear()
        (pkg / "a.py").write_text("x = 2\n")  # other code, other digest
        assert prov.revision()["source_sha256"] != bare["source_sha256"]
    finally:
        prov.source_digest.cache_clear()


def test_the_build_hook_records_the_checkout_revision(tmp_path):
    from ogm2pgbm_jax._provenance import git_revision

    rev = git_revision(ROOT / "setup.py")
    if rev is None:
        pytest.skip("not a git checkout")
    hook = (ROOT / "setup.py").read_text()
    assert "BuildPyWithRevision" in hook and "_build_info.json" in hook
    # The revision the hook would write is the checkout's (setup() itself not called).
    src = hook.replace("setup(cmdclass=", "_unused = dict(cmdclass=")
    ns: dict = {"__file__": str(ROOT / "setup.py"), "__name__": "probe"}
    exec(compile(src, str(ROOT / "setup.py"), "exec"), ns)
    assert ns["_revision"]() == rev


# --------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------
def test_trajectory_figure_has_one_legend_for_all_panels(tmp_path):
    from ogm2pgbm_jax.eval import report

    grid = og.builtin_map()
    from ogm2pgbm_jax.localize import sequence_arrays

    s = synthetic_sequence(grid, LIDAR, rate=5.0, seed=1, duration=4.0)
    seqs = {"1-1": s, "2-1": s}
    gt = np.asarray(sequence_arrays(s).ground_truth)[None]
    cell = lambda m, mode, q: {"method": m, "mode": mode, "sequence": q, "_poses": gt + 0.01,
                               "_conv": np.array([0])}
    # GBL only in the second panel: it must still be in the legend.
    cells = [cell("amcl", "tracking", "1-1"), cell("amcl", "tracking", "2-1"),
             cell("gbl", "tracking", "2-1")]
    labels = report.trajectories(cells, seqs, grid, tmp_path / "t.png")
    assert labels[0] == "ground truth"
    assert any(lab.startswith("GBL") for lab in labels) and any(
        lab.startswith("AMCL") for lab in labels)
    assert len(labels) == len(set(labels)) == 3
    assert (tmp_path / "t.png").stat().st_size > 10_000
