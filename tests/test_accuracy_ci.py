"""Accuracy that CI sees: the graph-based localizer on short simulated sequences of the
package's built-in building (the synthetic office that ``reproduce`` runs, IFC -> OGM ->
PGBM; no shared data needed), several world seeds of every world type, humans in one of
three, judged with the robust rule (a run lost for more than 5 % of its scans after first
reaching 0.5 m, or at its end, has failed).

World seeds 300-302 serve here only; the GBL was tuned on other seeds (``OGM_empty`` world
seeds 1-6 and 1000-1019, the synthetic office's 1-6).  Bounds, for 30 s runs from three
starts perturbed by 0.3 m / 10 deg: every run succeeds in empty and reality, at most one of
nine fails in disaster; median translational RMSE <= 5 / 8 / 15 cm; no successful run ever
more than 0.5 m off after converging.  A kidnapped robot (a 5 m jump) is found again within
10 s, without a false alarm before the jump.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

import ogm2pgbm_jax as og
from ogm2pgbm_jax import gbl, sim
from ogm2pgbm_jax.filters.synthetic import kidnapped_sequence
from ogm2pgbm_jax.sim.simulate import SUITE_AGENTS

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


@pytest.mark.parametrize("world", ["empty", "disaster"])
def test_kidnapped_robot_is_found_again(office, world):
    grid, pgbm = office
    seq = sequence(grid, world, SEEDS[0], False, 40.0)
    kseq, k, jump = kidnapped_sequence(seq, 20.0, 5.0)
    assert jump >= 5.0
    res = gbl.run_gbl(jax.random.key(0), pgbm, kseq, num_starts=3, grid=grid)
    e = np.linalg.norm(res.poses[..., :2] - kseq.ground_truth[None, :, :2], axis=-1)
    t = kseq.stamps - kseq.stamps[k]
    assert (e[:, t < 0] < 0.5).all()                                  # tracked before
    assert not res.info.relocalized[:, t < 0].any()                   # no false alarm
    for i in range(res.num_seeds):
        back = np.flatnonzero((t >= 0) & (e[i] < 0.3))
        assert len(back) and t[back[0]] <= 10.0                        # within 10 s
        assert e[i, back[0]:].max() < 0.5                              # and tracked after
