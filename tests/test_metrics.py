"""APE and the paper's convergence rules on hand-computed cases."""

import math

import numpy as np
import pytest

from ogm2pgbm_jax.errors import ParameterError
from ogm2pgbm_jax.eval import ape_errors, convergence, localization_metrics, rmse, summary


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


def test_convergence_rules():
    stamps = np.arange(0.0, 10.5, 1.0)  # 0 .. 10 s, 95 % = 9.5 s
    err = np.array([
        [3, 2, 1, 0.4, 0.6, 0.3, 0.2, 0.2, 0.2, 0.2, 0.2],  # converges at 3 s
        [0.1] * 11,                                          # at once
        [5] * 9 + [0.2, 0.1],                                # at 9 s: in time
        [5] * 10 + [0.1],                                    # at 10 s: too late, failed
        [5] * 11,                                            # never
    ], float)
    c = convergence(err, stamps, 0.5, 0.95)
    np.testing.assert_array_equal(c["index"], [3, 0, 9, 10, -1])
    np.testing.assert_array_equal(c["converged"], [True, True, True, True, False])
    np.testing.assert_allclose(c["convergence_time_s"], [3, 0, 9, 10, np.nan])
    np.testing.assert_array_equal(c["failed"], [False, False, False, True, True])
    # Exactly at the threshold counts (within 0.5 m).
    assert convergence(np.array([[0.5]]), np.array([0.0]))["converged"][0]


def test_localization_metrics_layout_and_values():
    stamps = np.arange(5.0)
    gt = np.zeros((5, 3))
    est = np.zeros((2, 5, 3))
    est[0, :, 0] = [2.0, 0.3, 0.4, 0.0, 0.0]  # converges at 1 s; RMSE over stamps 1..4
    est[0, :, 2] = math.radians(2.0)
    est[1, :, 0] = 9.0                        # never
    m = localization_metrics(stamps, est, gt)
    s0, s1 = m["seeds"]
    assert s0["seed"] == 0 and s0["converged"] and not s0["failed"]
    assert s0["convergence_time_s"] == 1.0
    assert s0["trans_rmse_m"] == pytest.approx(math.sqrt((0.09 + 0.16) / 4))
    assert s0["rot_rmse_deg"] == pytest.approx(2.0)
    assert s1 == {"seed": 1, "trans_rmse_m": None, "rot_rmse_deg": None, "converged": False,
                  "convergence_time_s": None, "failed": True}
    summ = m["summary"]
    assert summ["trans_rmse_m"]["median"] == pytest.approx(s0["trans_rmse_m"])
    assert summ["trans_rmse_m"]["count"] == 1 and summ["num_failed"] == 1
    assert summ["converged_fraction"] == 0.5 and summ["failed_fraction"] == 0.5
    assert summ["convergence_time_s_median_all"] is None  # half failed: the median is "never"
    three = np.concatenate([est, est[:1]])
    assert localization_metrics(stamps, three, gt)["summary"]["convergence_time_s_median_all"] == 1.0


def test_summary_skips_nan():
    s = summary([1.0, 3.0, np.nan, 2.0])
    assert (s["mean"], s["median"], s["std"], s["count"]) == (2.0, 2.0, pytest.approx(math.sqrt(2 / 3)), 3)
    assert summary([np.nan])["mean"] is None
