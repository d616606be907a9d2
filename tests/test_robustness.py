"""The world-seed benchmark: its summary on hand-made runs, a tiny real run, and the bad
inputs of ``reproduce --world-seeds``."""

from __future__ import annotations

import json

import pytest

import ogm2pgbm_jax as og
from ogm2pgbm_jax.cli import main
from ogm2pgbm_jax.errors import ParameterError
from ogm2pgbm_jax.eval.robustness import (
    figure,
    lost_where_gmcl_converged,
    markdown,
    summarize_runs,
    world_seed_benchmark,
)


def _run(method, world, seed, start, success, rmse, final=0.1):
    return {"method": method, "world": world, "seed": seed, "humans": 0, "start": start,
            "success": success, "trans_rmse_m": rmse, "max_error_m": 0.2 if success else None,
            "time_lost_fraction": 0.0 if success else 0.5, "relocalizations": 0,
            "final_error_m": final}


def test_summary_counts_failed_runs_and_keeps_them_in_the_median_of_all():
    runs = [_run("gbl", "empty", 1, 0, True, 0.02), _run("gbl", "empty", 1, 1, True, 0.04),
            _run("gbl", "empty", 2, 0, False, 3.0), _run("gbl", "disaster", 1, 0, True, 0.1)]
    s = summarize_runs(runs, ["empty", "disaster"])
    assert s["empty"]["runs"] == 3 and s["empty"]["success_rate"] == pytest.approx(2 / 3)
    assert s["empty"]["trans_rmse_m_median"] == pytest.approx(0.03)
    assert s["empty"]["trans_rmse_m_median_all"] == pytest.approx(0.04)
    assert s["empty"]["max_error_m_successful"] == 0.2
    assert s["disaster"]["success_rate"] == 1.0


def test_gmcl_gbl_lost_where_gmcl_converged():
    runs = [_run("gmcl", "empty", 1, 0, True, 0.05), _run("gmcl+gbl", "empty", 1, 0, False, 4.0,
                                                             final=6.0),
            _run("gmcl", "empty", 1, 1, False, 3.0), _run("gmcl+gbl", "empty", 1, 1, False, 3.0,
                                                             final=6.0),
            _run("gmcl", "empty", 2, 0, True, 0.05), _run("gmcl+gbl", "empty", 2, 0, True, 0.03)]
    res = {"runs": runs}
    lost = lost_where_gmcl_converged(res)
    assert [(r["seed"], r["start"]) for r in lost] == [(1, 0)]


def test_tiny_benchmark_on_the_builtin_map(tmp_path):
    grid = og.builtin_map()
    pgbm = og.ogm_to_pgbm(grid)
    res = world_seed_benchmark(grid, pgbm, [5, 6], worlds=["empty"], duration=6.0, starts=2)
    assert res["methods"] == ["gbl"] and len(res["runs"]) == 4
    assert {(r["seed"], r["humans"]) for r in res["runs"]} == {(5, 3), (6, 0)}
    # The summary is the one of the runs it lists.
    again = summarize_runs(res["runs"], ["empty"])
    assert res["summary"]["gbl"] == again
    assert "| GBL | empty | 4 |" in markdown(res)
    figure(res, tmp_path / "r.png")
    assert (tmp_path / "r.png").read_bytes()[:4] == b"\x89PNG"
    # The same seed gives the same sequence whatever else is in the list.
    one = world_seed_benchmark(grid, pgbm, [6], worlds=["empty"], duration=6.0, starts=2)
    assert [r["trans_rmse_m"] for r in one["runs"]] == \
        [r["trans_rmse_m"] for r in res["runs"] if r["seed"] == 6]
    json.dumps(res)


@pytest.mark.parametrize("argv, needle", [
    (["--world-seeds", "0"], "--world-seeds"),
    (["--world-seeds", "-3"], "--world-seeds"),
    (["--world-seeds", "2", "--worlds", "moon"], "moon"),
    (["--world-seeds", "2", "--methods", "amcl"], "amcl"),
    (["--world-seeds", "2", "--world-seed-start", "-1"], "--world-seed-start"),
])
def test_bad_world_seed_options_are_one_line_errors(tmp_path, capsys, argv, needle):
    capsys.readouterr()
    assert main(["reproduce", "-o", str(tmp_path / "o"), *argv]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("ogm2pgbm-jax: error:"), err
    assert needle in err
    assert not (tmp_path / "o").exists()


def test_library_call_checks_its_arguments():
    grid = og.builtin_map()
    for kw, needle in (({"worlds": ["moon"]}, "moon"), ({"starts": 0}, "starts"),
                       ({"duration": -1.0}, "duration"), ({"methods": ["amcl"]}, "amcl")):
        with pytest.raises(ParameterError, match=needle):
            world_seed_benchmark(grid, None, [1], **kw)
    with pytest.raises(ParameterError, match="at least one"):
        world_seed_benchmark(grid, None, [])
    with pytest.raises(ParameterError, match=">= 0"):
        world_seed_benchmark(grid, None, [-2])
