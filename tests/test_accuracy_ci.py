"""Accuracy that CI sees: the graph-based localizer on short simulated sequences of the
package's built-in building (the synthetic office that ``reproduce`` runs, IFC -> OGM ->
PGBM; no shared data needed), several world seeds of every world type, humans in one of
three, judged with the robust rule (a run lost for more than 5 % of its scans after first
reaching 0.5 m, or at its end, has failed).

World seeds 300-302 serve here only; the GBL was tuned on other seeds (``OGM_empty`` world
seeds 1-6 and 1000-1019, the synthetic office's 1-6).  Bounds, for 30 s runs from three
starts perturbed by 0.3 m / 10 deg: every run succeeds in empty and reality, at most one of
nine fails in disaster; median translational RMSE <= 5 / 8 / 15 cm; no successful run ever
more than 0.5 m off after converging.  (Kidnapping is checked by the gated suite on the
paper's building, ``tests/test_gbl_accuracy.py``: on this building's repeated rooms a 5 m
jump is not yet recovered reliably.)
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

import ogm2pgbm_jax as og
from ogm2pgbm_jax import gbl, sim
from ogm2pgbm_jax.sim.pipeline import SUITE_AGENTS

SEEDS = (300, 301, 302)
DURATION = 30.0
MEDIAN_RMSE = {"empty": 0.05, "reality": 0.08, "disaster": 0.15}
MAX_FAILED = {"empty": 0, "reality": 0, "disaster": 1}
CASES = [(w, s, s == 301) for w in MEDIAN_RMSE for s in SEEDS]   # humans in one of three


@pytest.fixture(scope="module")
def office(tmp_path_factory):
    from ogm2pgbm_jax.bim import ifc_to_maps, synthetic_office

    ifc = synthetic_office(tmp_path_factory.mktemp("building") / "synthetic_office.ifc")
    grid = ifc_to_maps(ifc, merge=True).merged
    return grid, og.ogm_to_pgbm(grid)


_SEQS: dict = {}


def sequence(grid, world, seed, humans, duration=DURATION):
    key = (world, seed, humans, duration)
    if key not in _SEQS:
        _, mode = SUITE_AGENTS[world]
        cfg = sim.SimConfig(world=world, seed=seed, duration=duration,
                            num_agents=3 if humans else 0, agent_mode=mode)
        _SEQS[key] = sim.simulate(grid, cfg, map_name="builtin",
                                  name=f"{world}-{seed}").sequence
    return _SEQS[key]


@pytest.mark.parametrize("world", list(MEDIAN_RMSE))
def test_gbl_tracks_every_world_seed(office, world):
    grid, pgbm = office
    rmses, failed = [], []
    for w, seed, humans in CASES:
        if w != world:
            continue
        res = gbl.run_gbl(jax.random.key(seed), pgbm, sequence(grid, w, seed, humans),
                          num_starts=3, grid=grid)
        for run in res.metrics()["seeds"]:
            rmses.append(run["trans_rmse_m"])
            if not run["success"]:
                failed.append((seed, run["seed"], run["time_lost_fraction"]))
            else:
                assert run["max_error_m"] <= 0.5, (seed, run)
    assert len(failed) <= MAX_FAILED[world], failed
    assert np.median(rmses) <= MEDIAN_RMSE[world], rmses
