"""Accuracy on simulated sequences of the paper's office (world ``empty``), reduced: 60 s,
10 seeds.  The full evaluation (six sequences, 30 seeds, 120 s) is
``python benchmarks/bench_filters.py --accuracy OUTDIR``.

Needs ../shared/data (skips without it) and takes about two minutes on two cores, so it
runs only with ``OGM2PGBM_ACCURACY=1``.
"""

import os

import jax
import numpy as np
import pytest
from conftest import SHARED_DATA

import ogm2pgbm_jax as og
from ogm2pgbm_jax import filters

OFFICE = SHARED_DATA / "maps" / "ogm2pgbm_office" / "OGM_empty.yaml"
pytestmark = [
    pytest.mark.skipif(not OFFICE.exists(), reason="../shared/data not present"),
    pytest.mark.skipif(os.environ.get("OGM2PGBM_ACCURACY") != "1",
                       reason="slow: set OGM2PGBM_ACCURACY=1"),
]
CONFIGS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs")


@pytest.fixture(scope="module")
def empty():
    from ogm2pgbm_jax.sim.pipeline import SimConfig, simulate

    grid = og.load_map(OFFICE)
    sim = simulate(grid, SimConfig(world="empty", duration=60.0, seed=0), map_name="OGM_empty")
    return grid, filters.sequence_arrays(sim.sequence)


def test_amcl_pose_tracking_within_10_cm(empty):
    grid, seq = empty
    res = filters.run_filter(jax.random.key(0), filters.amcl(f"{CONFIGS}/amcl_paper.yaml"), grid,
                             seq, 10)
    s = res.metrics()["summary"]
    assert s["num_failed"] == 0
    assert s["trans_rmse_m"]["median"] <= 0.10


def test_gmcl_global_localization_converges_and_beats_amcl(empty):
    grid, seq = empty
    g = filters.run_filter(jax.random.key(0), filters.gmcl(f"{CONFIGS}/gmcl_recovery.yaml"), grid,
                           seq, 10, global_localization=True).metrics()["summary"]
    a = filters.run_filter(jax.random.key(0), filters.amcl(f"{CONFIGS}/amcl_recovery.yaml"), grid,
                           seq, 10, global_localization=True).metrics()["summary"]
    assert 1 - g["failed_fraction"] >= 0.9
    assert g["convergence_time_s_median_all"] < a["convergence_time_s_median_all"]


def test_kidnapped_robot_is_recovered_within_30_s(empty):
    from ogm2pgbm_jax.filters.synthetic import kidnapped_sequence

    grid, seq = empty
    kseq, k, jump = kidnapped_sequence(seq, 20.0, 5.0)
    assert jump >= 5.0
    f = filters.amcl(f"{CONFIGS}/amcl_recovery.yaml")
    res = filters.run_filter(jax.random.key(0), f, grid, kseq, 10)
    err = np.linalg.norm(res.poses[:, :, :2] - kseq.ground_truth[None, :, :2], axis=-1)
    t = kseq.stamps - kseq.stamps[k]
    back = ((err < 0.5) & (t >= 0) & (t <= 30.0)).any(axis=1)
    assert back.mean() >= 0.7
