"""``ogm2pgbm-jax localize``: a sequence directory in, TUM trajectories and metrics.json out."""

import json

import numpy as np
import pytest

import ogm2pgbm_jax as og
from ogm2pgbm_jax.cli import main
from ogm2pgbm_jax.filters.synthetic import synthetic_sequence
from ogm2pgbm_jax.sim.sequence import Sequence, read_tum, save_sequence

# The settings of tests/test_filters_run.py's small filter: the compiled program is shared.
LIDAR = og.LidarSpec.from_fov(181, 270.0, 10.0, range_min=0.06)
SETS = ["max_particles=400", "min_particles=100", "odom_model_type=omni", "alpha3=0.8",
        "alpha5=0.1", "max_beams=30", "laser_likelihood_max_dist=2.5", "pf_err=0.01",
        "update_min_d=0.2", "update_min_a=0.5"]


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory):
    grid = og.builtin_map()
    s = synthetic_sequence(grid, LIDAR, rate=10.0, seed=1)
    seq = Sequence(lidar=s.lidar, scan_stamps=s.scan_stamps, ranges=s.ranges,
                   odom_stamps=s.odom_stamps, odom_poses=s.odom_poses, gt_stamps=s.gt_stamps,
                   gt_poses=s.gt_poses, name="office-synthetic")
    d = tmp_path_factory.mktemp("seq")
    save_sequence(seq, d)
    og.save_map(grid, d / "map.yaml")
    return d


def test_localize_writes_trajectories_and_metrics(seq_dir, tmp_path, capsys):
    out = tmp_path / "out"
    args = ["localize", str(seq_dir), "--method", "amcl", "--seeds", "10", "-o", str(out)]
    for s in SETS:
        args += ["--set", s]
    assert main(args) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert (m["method"], m["sequence"], m["num_seeds"]) == ("amcl", "office-synthetic", 10)
    assert len(m["seeds"]) == 10
    assert set(m["seeds"][0]) == {"seed", "success", "failed", "converged",
                                  "convergence_time_s", "trans_rmse_m", "rot_rmse_deg",
                                  "max_error_m", "final_error_m", "time_lost_s",
                                  "time_lost_fraction", "relocalizations", "paper"}
    assert m["rule"] == "robust" and m["summary"]["success_rate"] == 1.0
    for key in ("trans_rmse_m", "rot_rmse_deg", "convergence_time_s"):
        assert {"mean", "median", "std"} <= set(m["summary"][key])
    assert m["summary"]["trans_rmse_m"]["median"] < 0.08
    assert m["settings"]["config"]["max_particles"] == 400
    t, poses = read_tum(out / "trajectory_seed03.tum")
    gt_t, gt = read_tum(seq_dir / "groundtruth.tum")
    np.testing.assert_allclose(t, gt_t)
    assert np.median(np.linalg.norm(poses[:, :2] - gt[:, :2], axis=1)) < 0.1
    assert "RMSE" in capsys.readouterr().out


def test_localize_errors_are_one_line(seq_dir, tmp_path, capsys):
    assert main(["localize", str(seq_dir), "--set", "z_hitt=0.4", "-o", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "did you mean 'z_hit'" in err
    assert main(["localize", str(tmp_path / "nope"), "-o", str(tmp_path)]) == 1
    assert "nope: no such sequence, bag or log" in capsys.readouterr().err


def test_localize_help(capsys):
    with pytest.raises(SystemExit) as e:
        main(["localize", "--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    assert "--method" in text and "metrics.json" in text and "--global" in text


# --- the graph-based localizer -----------------------------------------------------------

GBL_SETS = ["--gbl-set", "window=5", "--gbl-set", "points=120"]


@pytest.fixture(scope="module")
def pgbm_file(tmp_path_factory):
    """The built-in map's PGBM, built with the default lidar (the Hokuyo, not LIDAR)."""
    d = tmp_path_factory.mktemp("pgbm")
    return og.save_pgbm(og.ogm_to_pgbm(og.builtin_map()), d / "office.pgbm")


def test_localize_gbl_writes_trajectories_and_metrics(seq_dir, pgbm_file, tmp_path, capsys):
    out = tmp_path / "gbl"
    args = ["localize", str(seq_dir), "--method", "gbl", "--pgbm", str(pgbm_file), "--starts",
            "3", "-o", str(out), *GBL_SETS]
    # The sequence's 181-beam lidar is not the PGBM's: an error, or a conversion when asked.
    assert main(args) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "num_beams is 181 but the PGBM was built with 1081" in err
    assert main(args + ["--convert-lidar"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert (m["method"], m["num_seeds"], m["global_localization"]) == ("gbl", 3, False)
    assert m["settings"]["gbl_config"]["window"] == 5
    assert m["settings"]["perturbation"] == [0.3, 10.0]
    assert m["summary"]["num_failed"] == 0 and m["summary"]["trans_rmse_m"]["median"] < 0.05
    t, poses = read_tum(out / "trajectory_seed02.tum")
    gt_t, gt = read_tum(seq_dir / "groundtruth.tum")
    np.testing.assert_allclose(t, gt_t)
    assert np.median(np.linalg.norm(poses[:, :2] - gt[:, :2], axis=1)) < 0.05
    assert "RMSE" in capsys.readouterr().out


def test_localize_gbl_bad_inputs_are_one_line_errors(seq_dir, pgbm_file, tmp_path, capsys):
    import zipfile

    def fails(args, *needles):
        assert main(["localize", str(seq_dir), "-o", str(tmp_path / "o"), *args]) == 1
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0, err
        for n in needles:
            assert n in err, err

    fails(["--method", "gbl"], "needs the pose-graph map: --pgbm MAP.pgbm")
    fails(["--method", "gbl", "--pgbm", str(pgbm_file), "--gbl-set", "window=0"],
          "window must be an integer >= 1 node, got 0")
    fails(["--method", "gbl", "--pgbm", str(pgbm_file), "--gbl-set", "windw=5"],
          "unknown GBL parameter 'windw'; did you mean 'window'")
    # A PGBM file of a future version.
    future = tmp_path / "future.pgbm"
    with zipfile.ZipFile(pgbm_file) as src, zipfile.ZipFile(future, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "header.json":
                header = json.loads(data)
                header["version"] = 99
                data = json.dumps(header).encode()
            dst.writestr(item, data)
    fails(["--method", "gbl", "--pgbm", str(future)], "version 99 is not supported")
    # A map whose frame is not the PGBM's.
    grid = og.builtin_map()
    moved = og.OccupancyGrid(grid.data, grid.resolution,
                             (grid.origin[0] + 1.0, grid.origin[1], 0.0))
    og.save_map(moved, tmp_path / "moved.yaml")
    fails(["--method", "gbl", "--pgbm", str(pgbm_file), "--map", str(tmp_path / "moved.yaml"),
           "--convert-lidar"], "differs from the PGBM's map frame")
    fails(["--method", "gbl", "--pgbm", str(pgbm_file), "--starts", "0"], "--starts")
