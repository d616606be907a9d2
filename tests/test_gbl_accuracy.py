"""Accuracy of the graph-based localizer on the simulator's six sequences of the paper's office
(``OGM_empty`` and its PGBM), the issue's targets:

* ``gbl`` from 30 starts perturbed by 0.3 m / 10 deg: median translational RMSE <= 3 / 5 / 20 cm
  and rotational <= 0.5 / 0.5 / 2 deg in empty / reality / disaster, no divergence (no error
  above 0.5 m after convergence, no failed start);
* in reality and disaster at least 3x lower RMSE than AMCL (``configs/amcl_paper.yaml``, pose
  tracking, 30 seeds);
* ``gmcl+gbl`` from an unknown start converges in empty and reality;
* a robot kidnapped 5 m mid-sequence is relocalized within 10 s in empty and reality.

Slow (tens of minutes on two cores) and needs ../shared/data: runs only with
``OGM2PGBM_ACCURACY=1``.  ``OGM2PGBM_GBL_SEQS=DIR`` reads the sequences from ``DIR/<name>/``
(as ``sim.run_suite`` writes them) instead of simulating them.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax
import numpy as np
import pytest
from conftest import ROOT, SHARED_DATA

import ogm2pgbm_jax as og
from ogm2pgbm_jax import filters, gbl, sim

OFFICE = SHARED_DATA / "maps" / "ogm2pgbm_office" / "OGM_empty.yaml"
pytestmark = [
    pytest.mark.skipif(not OFFICE.exists(), reason="../shared/data not present"),
    pytest.mark.skipif(os.environ.get("OGM2PGBM_ACCURACY") != "1",
                       reason="slow: set OGM2PGBM_ACCURACY=1"),
]
TARGETS = {"empty": (0.03, 0.5), "reality": (0.05, 0.5), "disaster": (0.20, 2.0)}
WORLD = {name: world for name, world, _ in sim.SUITE}


@pytest.fixture(scope="module")
def office():
    grid = og.load_map(OFFICE)
    return grid, og.ogm_to_pgbm(grid)


_SEQS: dict[str, object] = {}


def sequence(grid, name):
    if name not in _SEQS:
        cache = os.environ.get("OGM2PGBM_GBL_SEQS")
        if cache and (Path(cache) / name / "meta.yaml").is_file():
            _SEQS[name] = sim.load_sequence(Path(cache) / name)
        else:
            from ogm2pgbm_jax.sim.pipeline import suite_configs

            cfg = dict(suite_configs(sim.SimConfig(duration=120.0, seed=0)))[name]
            _SEQS[name] = sim.simulate(grid, cfg, map_name="OGM_empty", name=name).sequence
    return _SEQS[name]


def after_convergence_errors(res):
    e = np.linalg.norm(res.poses[..., :2] - res.ground_truth[None, :, :2], axis=-1)
    conv = np.argmax(e < 0.5, axis=1)
    return [e[i, conv[i]:] for i in range(len(e))]


def gbl_meets_the_targets(pgbm, seq, grid, name):
    """30 perturbed starts: no failure, the world's median targets, no divergence."""
    res = gbl.run_gbl(jax.random.key(0), pgbm, seq, num_starts=30, grid=grid)
    s = res.metrics()["summary"]
    t_max, r_max = TARGETS[WORLD[name]]
    assert s["num_failed"] == 0
    assert s["trans_rmse_m"]["median"] <= t_max
    assert s["rot_rmse_deg"]["median"] <= r_max
    assert max(e.max() for e in after_convergence_errors(res)) <= 0.5   # no divergence
    return s


@pytest.mark.parametrize("name", [n for n, _, _ in sim.SUITE])
def test_gbl_meets_the_targets_and_beats_amcl(office, name):
    grid, pgbm = office
    seq = sequence(grid, name)
    # One default config for every world (the local map of the window's scans, the tight
    # odometry model and 0.2 m nodes carry the cluttered and crowded ones).
    s = gbl_meets_the_targets(pgbm, seq, grid, name)
    if WORLD[name] != "empty":
        amcl = filters.amcl(ROOT / "configs" / "amcl_paper.yaml")
        a = filters.run_filter(jax.random.key(0), amcl, grid, seq, 30).metrics()["summary"]
        assert a["trans_rmse_m"]["median"] >= 3 * s["trans_rmse_m"]["median"]


@pytest.mark.parametrize("name", ["1-1", "2-1"])
def test_gmcl_gbl_converges_from_an_unknown_start(office, name):
    grid, pgbm = office
    seq = sequence(grid, name)
    res = gbl.run_gmcl_gbl(jax.random.key(0), pgbm, grid, seq, num_seeds=30)
    s = res.metrics()["summary"]
    assert res.global_localization and s["failed_fraction"] <= 0.1
    # Handed off, then tracking as well as gbl.
    assert (res.info.handoff_index >= 0).mean() >= 0.9
    t_max, _ = TARGETS[WORLD[name]]
    assert s["trans_rmse_m"]["median"] <= 2 * t_max


@pytest.mark.parametrize("name", ["1-1", "2-1"])
def test_kidnapped_robot_is_relocalized_within_10_s(office, name):
    from ogm2pgbm_jax.filters.synthetic import kidnapped_sequence

    grid, pgbm = office
    kseq, k, jump = kidnapped_sequence(sequence(grid, name), 60.0, 5.0)
    assert jump >= 5.0
    res = gbl.run_gbl(jax.random.key(0), pgbm, kseq, num_starts=5, grid=grid)
    e = np.linalg.norm(res.poses[..., :2] - kseq.ground_truth[None, :, :2], axis=-1)
    t = kseq.stamps - kseq.stamps[k]
    assert (e[:, t < 0] < 0.5).all()                                  # tracked before
    reloc = res.info.relocalized & (t >= 0)[None]
    assert not (res.info.relocalized & (t < 0)[None]).any()           # no false alarm
    for i in range(res.num_seeds):
        assert reloc[i].any()
        back = np.flatnonzero((t >= 0) & (e[i] < 0.3))
        assert len(back) and t[back[0]] <= 10.0                        # within 10 s
        assert e[i, back[0]:].max() < 0.5                              # and tracked after


@pytest.mark.parametrize("name", [n for n, _, _ in sim.SUITE])
def test_gbl_meets_the_targets_on_the_builtin_building_too(name):
    # The same defaults on the package's built-in synthetic building (what ``reproduce``
    # runs): its sequences are read from OGM2PGBM_GBL_BUILTIN_SEQS=DIR (DIR/<name>/, as
    # ``reproduce`` writes them; DIR/../map.pgbm is used when present).
    root = os.environ.get("OGM2PGBM_GBL_BUILTIN_SEQS")
    if not root or not (Path(root) / name / "meta.yaml").is_file():
        pytest.skip("set OGM2PGBM_GBL_BUILTIN_SEQS to the built-in building's sequences")
    seq = sim.load_sequence(Path(root) / name)
    grid = og.load_map(Path(root) / name / "map.yaml")
    pg_path = Path(root).parent / "map.pgbm"
    pgbm = og.load_pgbm(pg_path) if pg_path.is_file() else og.ogm_to_pgbm(grid)
    s = gbl_meets_the_targets(pgbm, seq, grid, name)
