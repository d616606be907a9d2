"""APE, the paper's convergence rule and the robust rule on hand-computed cases."""

import math

import numpy as np
import pytest

from ogm2pgbm_jax.errors import ParameterError
from ogm2pgbm_jax.eval import (
    ape_errors,
    convergence,
    localization_metrics,
    paper_convergence,
    rmse,
    summary,
)


def test_ape_translation_and_rotation():
    ref = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, math.pi - 0.01], [2.0, 2.0, -1.0]])
    est = np.array([[3.0, 4.0, 0.1], [1.0, 0.0, -math.pi + 0.01], [2.0, 2.0, -1.0]])
    t, r = ape_errors(est, ref)
    np.testing.assert_allclose(t, [5.0, 0.0, 0.0])
    np.testing.assert_allclose(r, [math.degrees(0.1), math.degrees(0.02), 0.0], atol=1e-9)
    # Leading seed axes broadcast against one reference.
    t2, _ = ape_errors(np.stack([est, ref]), ref)
    np.testing.assert_allclose(t2, [[5.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    with pytest.raises(ParameterError):
        ape_errors(est[:2], ref)


def test_rmse_with_mask():
    e = np.array([[3.0, 4.0, 100.0], [1.0, 1.0, 1.0]])
    np.testing.assert_allclose(rmse(e, [[True, True, False], [True, True, True]]),
                               [math.sqrt(12.5), 1.0])
    assert np.isnan(rmse(e, np.zeros((2, 3), bool))).all()


def test_paper_convergence_rule():
    stamps = np.arange(0.0, 10.5, 1.0)  # 0 .. 10 s, 95 % = 9.5 s
    err = np.array([
        [3, 2, 1, 0.4, 0.6, 0.3, 0.2, 0.2, 0.2, 0.2, 0.2],  # converges at 3 s
        [0.1] * 11,                                          # at once
        [5] * 9 + [0.2, 0.1],                                # at 9 s: in time
        [5] * 10 + [0.1],                                    # at 10 s: too late, failed
        [5] * 11,                                            # never
    ], float)
    c = paper_convergence(err, stamps, 0.5, 0.95)
    np.testing.assert_array_equal(c["index"], [3, 0, 9, 10, -1])
    np.testing.assert_array_equal(c["converged"], [True, True, True, True, False])
    np.testing.assert_allclose(c["convergence_time_s"], [3, 0, 9, 10, np.nan])
    np.testing.assert_array_equal(c["failed"], [False, False, False, True, True])
    # Exactly at the threshold counts (within 0.5 m).
    assert paper_convergence(np.array([[0.5]]), np.array([0.0]))["converged"][0]


def test_robust_rule_sees_a_lost_run():
    t = np.arange(0.0, 30.0, 0.5)                        # 60 scans, 0.5 s apart
    T = len(t)
    runs = np.full((6, T), 0.1)
    runs[0, :10] = 3.0                                   # converges at 5 s and stays
    runs[1, 20:22] = 2.0                                 # 1 s excursion (< 2 s): converged at 0
    runs[2, :4] = 3.0                                    # reaches 0.5 m at 2 s, then lost at
    runs[2, 5:] = 4.0                                    # 2.5 s for good: the paper calls it
    runs[3, 30:40] = 2.0                                 # converged; 5 s lost mid-run (10/60)
    runs[4, -1] = 0.9                                    # ends lost (one scan)
    runs[5, :] = np.nan                                  # no estimate at all
    c = convergence(runs, t)
    np.testing.assert_array_equal(c["index"], [10, 0, -1, 40, 0, -1])
    np.testing.assert_array_equal(c["first_index"], [10, 0, 4, 0, 0, -1])
    np.testing.assert_array_equal(c["converged"], [True, True, False, True, True, False])
    np.testing.assert_allclose(c["convergence_time_s"], [5.0, 0.0, np.nan, 20.0, 0.0, np.nan])
    np.testing.assert_array_equal(c["failed"], [False, False, True, True, True, True])
    np.testing.assert_allclose(c["lost_fraction"], [0, 2 / 60, 55 / 56, 10 / 60, 1 / 60, 1])
    np.testing.assert_allclose(c["time_lost_s"], [0, 1.0, 27.5, 5.0, 0.5, 30.0])
    np.testing.assert_array_equal(c["ends_lost"], [False, False, True, False, True, True])
    # The paper's rule on the same runs: only the one without any estimate fails.
    np.testing.assert_array_equal(paper_convergence(runs, t)["failed"],
                                  [False, False, False, False, False, True])


def test_robust_rule_limits():
    t = np.arange(0.0, 10.0, 1.0)
    e = np.full(10, 0.1)
    e[3:5] = 1.0                                          # a 2 s excursion: long, exactly
    c = convergence(e[None], t, max_excursion_s=2.0, max_lost_fraction=0.5)
    assert c["index"][0] == 5 and not c["failed"][0]
    c = convergence(e[None], t, max_excursion_s=2.5, max_lost_fraction=0.5)
    assert c["index"][0] == 0 and not c["failed"][0]
    assert convergence(e[None], t, max_lost_fraction=0.19)["failed"][0]     # 2/10 lost
    assert not convergence(e[None], t, max_lost_fraction=0.2)["failed"][0]
    late = np.full(10, 5.0)
    late[-1] = 0.1                                        # converges at 9 s of 9: after 95 %
    assert convergence(late[None], t)["failed"][0]
    for bad in ({"max_excursion_s": -1.0}, {"max_lost_fraction": 1.5}):
        with pytest.raises(ParameterError, match=next(iter(bad))):
            convergence(e[None], t, **bad)


def test_localization_metrics_layout_and_values():
    stamps = np.arange(5.0)
    gt = np.zeros((5, 3))
    est = np.zeros((2, 5, 3))
    est[0, :, 0] = [2.0, 0.3, 0.4, 0.0, 0.0]  # converges at 1 s; RMSE over stamps 1..4
    est[0, :, 2] = math.radians(2.0)
    est[1, :, 0] = 9.0                        # never
    m = localization_metrics(stamps, est, gt, relocalizations=np.array([[0, 1, 0, 0, 1],
                                                                         [0] * 5], bool))
    assert m["rule"] == "robust"
    s0, s1 = m["seeds"]
    assert s0["seed"] == 0 and s0["converged"] and not s0["failed"] and s0["success"]
    assert s0["convergence_time_s"] == 1.0
    assert s0["trans_rmse_m"] == pytest.approx(math.sqrt((0.09 + 0.16) / 4))
    assert s0["rot_rmse_deg"] == pytest.approx(2.0)
    assert s0["max_error_m"] == pytest.approx(0.4) and s0["final_error_m"] == 0.0
    assert s0["time_lost_s"] == 0.0 and s0["relocalizations"] == 2
    assert s0["paper"] == {"converged": True, "convergence_time_s": 1.0, "failed": False,
                           "trans_rmse_m": s0["trans_rmse_m"],
                           "rot_rmse_deg": pytest.approx(2.0)}
    # A run that never converges keeps its RMSE over the whole run (it is not hidden).
    assert s1["failed"] and not s1["success"] and not s1["converged"]
    assert s1["trans_rmse_m"] == pytest.approx(9.0) and s1["max_error_m"] is None
    assert s1["time_lost_fraction"] == 1.0 and s1["relocalizations"] == 0
    assert s1["paper"]["trans_rmse_m"] is None and s1["paper"]["failed"]
    summ = m["summary"]
    assert summ["success_rate"] == 0.5 and summ["num_failed"] == 1
    assert summ["trans_rmse_m"]["median"] == pytest.approx(s0["trans_rmse_m"])
    assert summ["trans_rmse_m"]["count"] == 1
    assert summ["trans_rmse_m_all"]["count"] == 2
    assert summ["trans_rmse_m_all"]["max"] == pytest.approx(9.0)
    assert summ["converged_fraction"] == 0.5 and summ["failed_fraction"] == 0.5
    assert summ["convergence_time_s_median_all"] is None  # half failed: the median is "never"
    assert summ["paper"]["num_failed"] == 1 and summ["paper"]["trans_rmse_m"]["count"] == 1
    three = np.concatenate([est, est[:1]])
    assert localization_metrics(stamps, three, gt)["summary"]["convergence_time_s_median_all"] == 1.0
    assert localization_metrics(stamps, three, gt)["seeds"][0]["relocalizations"] is None


def test_a_run_lost_after_touching_the_threshold_fails_only_under_the_robust_rule():
    stamps = np.arange(0.0, 20.0, 0.1)
    gt = np.zeros((200, 3))
    est = np.zeros((1, 200, 3))
    est[0, :, 0] = np.where(np.arange(200) < 20, 0.1, 4.0)  # tracked 2 s, then 4 m off
    m = localization_metrics(stamps, est, gt)
    s = m["seeds"][0]
    assert s["failed"] and not s["paper"]["failed"]
    assert s["trans_rmse_m"] == pytest.approx(math.sqrt((20 * 0.01 + 180 * 16.0) / 200))
    assert s["time_lost_fraction"] == pytest.approx(0.9)
    assert m["summary"]["success_rate"] == 0.0 and m["summary"]["trans_rmse_m"]["count"] == 0


def test_summary_skips_nan():
    s = summary([1.0, 3.0, np.nan, 2.0])
    assert (s["mean"], s["median"], s["std"], s["count"]) == (2.0, 2.0, pytest.approx(math.sqrt(2 / 3)), 3)
    assert summary([np.nan])["mean"] is None


def test_a_global_run_is_judged_from_where_it_claims_the_pose():
    # 1 s scans.  A global filter's spread-out mean passes the truth at 2 s by chance (0.3 m),
    # wanders 3 m off, becomes confident at 20 s and is right from then on.  Judged on every
    # scan, the chance pass starts the clock and the 17 s after it count as lost (failed);
    # judged from its claim at 20 s it converges there, loses nothing and succeeds.  A run
    # that never claims never converges.
    from ogm2pgbm_jax.localize.metrics import claimed_from_covariance

    t = np.arange(100.0)
    e = np.full(100, 3.0)
    e[2] = 0.3
    e[20:] = 0.05
    claimed = t >= 20
    every = convergence(e, t)
    assert every["failed"] and every["first_index"] == 2
    assert math.isclose(every["lost_fraction"], 17 / 98)
    got = convergence(e, t, claimed=claimed)
    assert not got["failed"] and got["index"] == 20 and got["first_index"] == 20
    assert got["lost_fraction"] == 0.0 and got["convergence_time_s"] == 20.0
    never = convergence(e, t, claimed=np.zeros(100, bool))
    assert never["failed"] and not never["converged"]
    # Lost after the claim still counts: 10 scans 3 m off after 20 s are 12.5 % of 80.
    e2 = e.copy()
    e2[50:60] = 3.0
    late = convergence(e2, t, claimed=claimed)
    assert late["failed"] and math.isclose(late["lost_fraction"], 10 / 80)
    # localization_metrics passes it on (seeds first).
    est = np.zeros((2, 100, 3))
    est[:, :, 0] = e
    m = localization_metrics(t, est, np.zeros((100, 3)), claimed=np.stack([claimed, t >= 0]))
    assert [s["success"] for s in m["seeds"]] == [True, False]
    with pytest.raises(ParameterError, match="claimed must be a bool array"):
        convergence(e, t, claimed=claimed[:50])
    # From the first scan whose x, y and yaw variances are all below the limit on (NaN is
    # not confident), whatever the variances do later.
    cov = np.tile(np.diag([1.0, 1.0, 1.0]), (6, 1, 1))
    cov[2] = np.diag([0.01, 0.2, 0.01])          # y still too uncertain
    cov[3] = np.diag([np.nan, 0.01, 0.01])
    cov[4] = np.diag([0.01, 0.01, 0.04])
    np.testing.assert_array_equal(claimed_from_covariance(cov),
                                  [False, False, False, False, True, True])
    np.testing.assert_array_equal(claimed_from_covariance(cov, 0.3),
                                  [False, False, True, True, True, True])
    with pytest.raises(ParameterError, match="max_variance must be a variance > 0"):
        claimed_from_covariance(cov, 0.0)
    with pytest.raises(ParameterError, match="covariances must be"):
        claimed_from_covariance(cov[:, :2])
