"""Odometry synthesized from reference poses, and the real-log benchmark (``reproduce --log``)
on a log written here (and, gated, on the shared Intel / ACES logs)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import ogm2pgbm_jax as og
from ogm2pgbm_jax.errors import Ogm2PgbmError
from ogm2pgbm_jax.eval.logbench import log_benchmark, odometry_drift
from ogm2pgbm_jax.sensors.lidar import LidarSpec
from ogm2pgbm_jax.sim import Sequence
from ogm2pgbm_jax.sim.odometry import StepNoise, noisy_steps, with_synthetic_odometry

CARMEN = Path(__file__).resolve().parents[2] / "shared" / "data" / "lidar" / "carmen_corrected"


def _path(n=60, seed=0):
    rng = np.random.default_rng(seed)
    steps = np.column_stack([rng.uniform(0.2, 1.0, n - 1), rng.uniform(-0.1, 0.1, n - 1),
                             rng.uniform(-0.5, 0.5, n - 1)])
    poses = np.zeros((n, 3))
    poses[0] = [1.0, -2.0, 0.7]
    for k in range(1, n):
        poses[k] = og.se2.compose(poses[k - 1], steps[k - 1])
    return poses


# --------------------------------------------------------------------------------------
# The motion model
# --------------------------------------------------------------------------------------
def test_without_noise_the_steps_are_the_reference_steps():
    poses = _path()
    odom = noisy_steps(poses, StepNoise(0, 0, 0, 0), seed=3)
    np.testing.assert_array_equal(odom[0], [0.0, 0.0, 0.0])
    want = np.asarray(og.se2.between(poses[:-1], poses[1:]))
    got = np.asarray(og.se2.between(odom[:-1], odom[1:]))
    np.testing.assert_allclose(got, want, atol=1e-12)
    # Driving backwards stays backwards (no half turn), standing still stays still.
    back = np.array([[0, 0, 0], [-0.5, 0.0, 0.0], [-0.5, 0.0, 0.0], [-0.5, 0.0, 0.3]])
    np.testing.assert_allclose(noisy_steps(back, StepNoise(0, 0, 0, 0), 0), back, atol=1e-12)


def test_the_noise_has_the_model_standard_deviations():
    # One straight metre, 20000 times: translation sd sqrt(alpha3) m, heading sd
    # sqrt(2 alpha2) rad (two rotations of sd sqrt(alpha2) each), lateral sd ~ sqrt(alpha2) m.
    noise = StepNoise(alpha1=0.0, alpha2=0.0009, alpha3=0.0016, alpha4=0.0)
    n = 20000
    poses = np.zeros((n + 1, 3))
    poses[:, 0] = np.arange(n + 1.0)
    odom = noisy_steps(poses, noise, seed=11)
    d = np.asarray(og.se2.between(odom[:-1], odom[1:]))
    assert np.std(np.hypot(d[:, 0], d[:, 1])) == pytest.approx(0.04, rel=0.03)
    assert np.std(d[:, 2]) == pytest.approx(np.sqrt(2 * 0.0009), rel=0.03)
    assert np.std(d[:, 1]) == pytest.approx(0.03, rel=0.03)
    assert abs(np.mean(d[:, 0]) - 1.0) < 0.002        # unbiased


def test_synthetic_odometry_is_seeded_and_recorded():
    poses = _path(30)
    a = noisy_steps(poses, StepNoise(), 5)
    np.testing.assert_array_equal(a, noisy_steps(poses, StepNoise(), 5))
    assert np.abs(a - noisy_steps(poses, StepNoise(), 6)).max() > 1e-3
    lidar = LidarSpec.from_fov(5, 90.0, 8.0)
    t = np.arange(30.0)
    seq = Sequence(lidar=lidar, scan_stamps=t, ranges=np.full((30, 5), 2.0, np.float32),
                   odom_stamps=t, odom_poses=poses, gt_stamps=t, gt_poses=poses, name="p")
    s2 = with_synthetic_odometry(seq, seed=5)
    np.testing.assert_array_equal(s2.odom_poses, noisy_steps(seq.scan_groundtruth(),
                                                             StepNoise(), 5))
    np.testing.assert_allclose(s2.odom_poses, a, atol=1e-9)
    np.testing.assert_array_equal(s2.odom_stamps, seq.scan_stamps)
    assert s2.metadata["odometry"]["seed"] == 5 and s2.metadata["odometry"]["alpha3"] == 0.0025
    # The corrected log's odometry (the reference itself) does not drift; the synthetic does.
    assert odometry_drift(seq) < 1e-9 and odometry_drift(s2) > 0.05
    with pytest.raises(Ogm2PgbmError, match="odometry noise alpha2 must be a finite number >= 0"):
        StepNoise(alpha2=-1.0)
    with pytest.raises(Ogm2PgbmError, match="has no reference poses"):
        with_synthetic_odometry(seq.replace(gt_stamps=np.zeros(0), gt_poses=np.zeros((0, 3))))


# --------------------------------------------------------------------------------------
# The benchmark on a CARMEN log written here: a corridor loop with rooms, scanned in
# simulation at known poses and written as FLASER lines (as a corrected log is).
# --------------------------------------------------------------------------------------
def _building():
    """A 10 m x 6 m corridor loop around a block, with wall stubs and a pillar that make its
    sides tell apart (0.05 m cells)."""
    data = np.full((160, 240), -1, np.int8)
    data[20:141, 20:221] = 0
    data[20:141, 20] = data[20:141, 220] = 100
    data[20, 20:221] = data[140, 20:221] = 100
    data[60:101, 60:181] = 100                       # the block the corridor loops around
    data[20:28, 80] = 100                            # stubs 0.4 m into the corridor
    data[132:141, 160] = 100
    data[100:108, 120] = 100
    data[40:48, 206:221] = 100
    data[75:85, 22:30] = 100                         # a pillar beside the path
    return og.OccupancyGrid(data, 0.05, (0.0, 0.0, 0.0))


def _loop_poses(n):
    """Around the block, 0.45 m per scan on average, turning at the corners."""
    corners = np.array([[2.0, 2.0], [10.0, 2.0], [10.0, 6.0], [2.0, 6.0], [2.0, 2.0]])
    seg = np.linalg.norm(np.diff(corners, axis=0), axis=1)
    s = np.linspace(0, seg.sum() * 1.6, n) % seg.sum()
    idx = np.searchsorted(np.cumsum(seg), s, side="right")
    start = np.concatenate([[0], np.cumsum(seg)])[idx]
    d = (corners[idx + 1] - corners[idx]) / seg[idx, None]
    xy = corners[idx] + d * (s - start)[:, None]
    yaw = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    return np.column_stack([xy, yaw])


def _write_log(path, n=90):
    grid = _building()
    poses = _loop_poses(n)
    n_beams = 181
    start, inc = -np.pi / 2, np.pi / 180
    angles = start + inc * np.arange(n_beams)
    r = np.asarray(og.cast_rays(grid, poses, angles, 12.0), np.float64)
    r = np.where(r >= 12.0 - 1e-3, 81.83, np.round(r, 3))    # CARMEN's "no return" value
    lines = ["PARAM robot_frontlaser_offset 0.0 nohost 0"]
    for k, (p, rr) in enumerate(zip(poses, r)):
        t = 1_100_000_000.0 + 1.5 * k
        pose = " ".join(f"{v:.6f}" for v in p)
        lines.append(f"FLASER {n_beams} " + " ".join(f"{v:.3f}" for v in rr)
                     + f" {pose} {pose} {t:.6f} host {t - 1.1e9:.6f}")
    path.write_text("\n".join(lines) + "\n")
    return grid


def test_log_benchmark_on_a_written_log(tmp_path):
    _write_log(tmp_path / "loop.log")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # the no-return readings are reported
        seq = og.load_sequence(tmp_path / "loop.log")
    res = log_benchmark(seq, seeds=2, methods=("amcl", "gbl"), odom_seed=1)
    # The log's odometry is its reference (a corrected log): synthesized instead.
    assert res["odometry"]["source"] == "synthesized from the reference poses"
    assert res["odometry"]["log_odometry_drift_m"] < 1e-6
    assert res["settings"] == {"amcl": "amcl_logs", "gmcl": "gmcl_logs", "gbl": "gbl_logs"}
    assert {r["method"] for r in res["runs"]} == {"amcl", "gbl"} and len(res["runs"]) == 4
    for name in ("amcl", "gbl"):
        row = res["summary"][name]
        assert row["success_rate"] == 1.0, (name, res["runs"])
        assert row["trans_rmse_m_median"] < 0.15, (name, row)
    # The map was built from the log and lines up with its walls.
    assert res["map"]["source"] == "built from the log at its reference poses"


def _reproduce(*args, cwd):
    return subprocess.run([sys.executable, "-m", "ogm2pgbm_jax", "reproduce", *map(str, args)],
                          cwd=cwd, capture_output=True, text=True, timeout=600)


def test_reproduce_log_refuses_bad_options_in_one_line(tmp_path):
    _write_log(tmp_path / "loop.log", n=20)
    for args, msg in [(("--log", "loop.log", "--methods", "amcl,ekf"),
                       "--methods with --log: unknown method 'ekf'"),
                      (("--log", "loop.log", "--seeds", "0"), "--seeds must be an integer >= 1"),
                      (("--log", "loop.log", "--world-seeds", "2"),
                       "--log and --world-seeds are two benchmarks"),
                      (("--log", "none.log"), "none.log: no such sequence, bag or log")]:
        run = _reproduce(*args, "-o", "out", cwd=tmp_path)
        assert run.returncode == 1, (args, run.stderr)
        assert msg in run.stderr and "Traceback" not in run.stderr, (args, run.stderr)
        assert not (tmp_path / "out").exists()


@pytest.mark.skipif(os.environ.get("OGM2PGBM_ACCURACY") != "1",
                    reason="minutes per log: set OGM2PGBM_ACCURACY=1")
@pytest.mark.skipif(not CARMEN.is_dir(), reason="shared CARMEN logs absent")
@pytest.mark.parametrize("name", ["intel", "aces"])
def test_real_logs_are_tracked(name, tmp_path):
    # With synthesized odometry (the acceptance of the real-log work; ACES's own odometry is
    # reported in the README).
    run = _reproduce("--log", CARMEN / f"{name}-corrected.log.gz", "--no-figures",
                     "--odometry", "synthetic", "--methods", "gbl,gmcl,gmcl+gbl", "-o", "out",
                     cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    res = json.loads((tmp_path / "out" / "log_benchmark.json").read_text())
    for m in ("gbl", "gmcl+gbl"):
        assert res["summary"][m]["success_rate"] >= 0.95, (m, res["summary"][m])
