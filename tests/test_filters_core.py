"""Filter core against the sequential port of nav2's pf.c (tests/reference/nav2_pf_ref.py)."""

import math

import jax.numpy as jnp
import numpy as np
import pytest
from reference import nav2_pf_ref as ref

from ogm2pgbm_jax.filters import core


def test_kld_limit_matches_nav2():
    k = np.arange(0, 3000)
    for err, z, lo, hi in [(0.05, 0.99, 500, 2000), (0.01, 0.99, 500, 5000), (0.2, 3.0, 10, 100000)]:
        got = np.asarray(core.kld_limit(jnp.asarray(k), err, z, lo, hi))
        want = np.array([ref.resample_limit(int(i), err, z, lo, hi) for i in k])
        # float32 ceil may differ from float64 where the bound is within rounding of an
        # integer: allow one particle there, and demand exact agreement elsewhere.
        assert np.all(np.abs(got - want) <= 1)
        assert np.mean(got == want) > 0.995


def draws(rng, n, spread, centres=1):
    c = rng.uniform(-10, 10, (centres, 2))
    xy = c[rng.integers(0, centres, n)] + rng.normal(0, spread, (n, 2))
    # Yaws at bin centres +- 3 deg, so float32 and float64 agree on the bin.
    yaw = (rng.integers(-18, 18, n) + 0.5) * math.radians(10) + rng.uniform(-0.05, 0.05, n)
    return np.c_[xy, yaw].astype(np.float32)


@pytest.mark.parametrize("spread,centres", [(0.02, 1), (0.3, 1), (1.0, 3), (4.0, 5), (20.0, 1)])
def test_kld_count_matches_nav2_loop(spread, centres):
    rng = np.random.default_rng(int(spread * 100) + centres)
    for err, z, lo in [(0.05, 0.99, 100), (0.01, 0.99, 50)]:
        p = draws(rng, 2000, spread, centres)
        got = int(core.kld_count(jnp.asarray(p), err, z, lo, 2000))
        want = ref.kld_keep(p.astype(np.float64), err, z, lo, 2000)
        assert got == want, (spread, err, got, want)


def test_first_of_bin_is_exact_for_few_bins_and_nearly_for_many():
    rng = np.random.default_rng(5)
    for n_bins, tol in [(50, 0), (300, 0), (1800, 5)]:
        bins = rng.integers(-(2 ** 20), 2 ** 20, (n_bins, 3)).astype(np.int32)
        keys = bins[rng.integers(0, n_bins, 2000)]
        got = np.asarray(core.first_of_bin(jnp.asarray(keys)))
        _, first = np.unique(keys, axis=0, return_index=True)
        want = np.zeros(2000, bool)
        want[first] = True
        assert np.all(got <= want)  # never a false "first"
        assert want.sum() - got.sum() <= tol


def test_running_averages_and_injection_match_nav2():
    rng = np.random.default_rng(2)
    ws, wf = 0.0, 0.0
    lws, lwf = jnp.float32(-jnp.inf), jnp.float32(-jnp.inf)
    peak = 0.0
    for step in range(40):
        w_avg = float(rng.uniform(0.4, 0.6)) * (0.01 if 20 <= step < 30 else 1.0)
        ws, wf = ref.running_averages(ws, wf, w_avg, 0.001, 0.1)
        lws, lwf = core.update_running_averages(lws, lwf, jnp.log(jnp.float32(w_avg)), 0.001, 0.1)
        np.testing.assert_allclose(np.exp([float(lws), float(lwf)]), [ws, wf], rtol=1e-4)
        np.testing.assert_allclose(float(core.injection_probability(lws, lwf)),
                                   ref.injection_probability(ws, wf), atol=1e-5)
        peak = max(peak, ref.injection_probability(ws, wf))
    assert peak > 0.2  # the five bad scans did trigger recovery
    # Unset averages inject nothing; a zero total leaves them alone.
    assert float(core.injection_probability(jnp.float32(-jnp.inf), jnp.float32(-jnp.inf))) == 0.0
    a, b = core.update_running_averages(lws, lwf, jnp.float32(-jnp.inf), 0.5, 0.5)
    assert (float(a), float(b)) == (float(lws), float(lwf))


def test_normalize_log_weights_masks_and_falls_back():
    lw = jnp.array([0.0, 1.0, -jnp.inf, 2.0, 5.0])
    active = jnp.array([True, True, True, True, False])
    out, total = core.normalize_log_weights(lw, active)
    w = np.exp(np.asarray(out))
    np.testing.assert_allclose(w, np.array([1, np.e, 0, np.e ** 2, 0]) / (1 + np.e + np.e ** 2), rtol=1e-6)
    np.testing.assert_allclose(float(total), np.log(1 + np.e + np.e ** 2), rtol=1e-6)
    out, total = core.normalize_log_weights(jnp.full(5, -jnp.inf), active)
    np.testing.assert_allclose(np.exp(np.asarray(out)), [0.25, 0.25, 0.25, 0.25, 0])
    assert float(total) == -np.inf
    np.testing.assert_allclose(float(core.effective_sample_size(jnp.log(jnp.array([0.5, 0.25, 0.25])))),
                               1 / (0.25 + 2 * 0.0625), rtol=1e-6)


def test_set_statistics_match_nav2_about_the_mean():
    rng = np.random.default_rng(3)
    p = np.c_[rng.normal(1000.0, 0.05, 500), rng.normal(-500.0, 0.1, 500),
              np.pi - 0.05 + rng.normal(0, 0.08, 500)]  # yaw straddling +-pi
    p[:, 2] = np.arctan2(np.sin(p[:, 2]), np.cos(p[:, 2]))
    w = rng.uniform(0.5, 1.5, 500)
    mean, cov = core.set_statistics(jnp.asarray(p, jnp.float32), jnp.asarray(w / w.sum(), jnp.float32))
    # Reference in float64 on coordinates relative to 1000 / -500 (no cancellation there).
    q = p - np.array([1000.0, -500.0, 0.0])
    m_ref, c_ref = ref.set_statistics(q, w)
    np.testing.assert_allclose(np.asarray(mean)[:2] - [1000.0, -500.0], m_ref[:2], atol=2e-3)
    assert abs(math.remainder(float(mean[2]) - m_ref[2], 2 * math.pi)) < 1e-4
    np.testing.assert_allclose(np.asarray(cov), c_ref, rtol=2e-3, atol=1e-7)


def test_converged_matches_nav2():
    rng = np.random.default_rng(4)
    for spread in (0.05, 0.2, 0.6):
        p = np.c_[rng.normal(3, spread, 400), rng.normal(-2, spread, 400), np.zeros(400)]
        got = bool(core.is_converged(jnp.asarray(p, jnp.float32), jnp.ones(400, bool), 0.5))
        assert got == ref.converged(p, 0.5)
    p = np.c_[rng.normal(3, 0.05, 400), rng.normal(-2, 0.05, 400), np.zeros(400)]
    p[7] = [30.0, 30.0, 0.0]  # one stray particle: not converged, unless it is inactive
    assert not bool(core.is_converged(jnp.asarray(p, jnp.float32), jnp.ones(400, bool), 0.5))
    assert bool(core.is_converged(jnp.asarray(p, jnp.float32), jnp.arange(400) != 7, 0.5))


def test_cluster_estimate_finds_the_heavier_hypothesis():
    rng = np.random.default_rng(6)
    grid = core.cluster_grid((-5.0, -5.0, 25.0, 15.0))
    a = np.c_[rng.normal(3.0, 0.15, 600), rng.normal(2.0, 0.15, 600), rng.normal(3.1, 0.05, 600)]
    b = np.c_[rng.normal(15.0, 0.15, 400), rng.normal(8.0, 0.15, 400), rng.normal(0.5, 0.05, 400)]
    noise = np.c_[rng.uniform(-5, 25, 100), rng.uniform(-5, 15, 100), rng.uniform(-np.pi, np.pi, 100)]
    p = np.concatenate([a, b, noise])
    p[:, 2] = np.arctan2(np.sin(p[:, 2]), np.cos(p[:, 2]))
    for wa, target in ((1.0, a), (0.3, b)):
        w = np.r_[np.full(600, wa), np.full(400, 1.0), np.full(100, 1.0)]
        w /= w.sum()
        est, weight = core.cluster_estimate(jnp.asarray(p, jnp.float32), jnp.asarray(w, jnp.float32), grid)
        est = np.asarray(est)
        np.testing.assert_allclose(est[:2], target[:, :2].mean(0), atol=0.03)
        yaw = math.atan2(np.sin(target[:, 2]).mean(), np.cos(target[:, 2]).mean())
        assert abs(math.remainder(est[2] - yaw, 2 * math.pi)) < 0.01
        share = w[:600].sum() if target is a else w[600:1000].sum()
        assert share - 0.01 <= float(weight) <= share + 0.02  # a few noise particles join


def test_gate_follows_nav2_and_guards_jumps():
    ref_pose = jnp.array([1.0, 1.0, 0.0])
    g = lambda now, init=True, jump=jnp.inf: tuple(bool(x) for x in core.gate(
        ref_pose, jnp.asarray(now, jnp.float32), jnp.asarray(init), 0.2, 0.5, jump))
    assert g([1.0, 1.0, 0.0], init=False) == (True, False)   # first scan always updates
    assert g([1.15, 1.15, 0.0]) == (False, False)            # per-axis, not Euclidean (nav2)
    assert g([1.25, 1.0, 0.0]) == (True, False)
    assert g([1.0, 0.7, 0.0]) == (True, False)
    assert g([1.0, 1.0, 0.6]) == (True, False)
    assert g([1.0, 1.0, -6.0]) == (False, False)              # -6 rad is 0.28 rad: wrapped
    assert g([4.0, 1.0, 0.0], jump=2.0) == (False, True)      # GMCL's 2 m guard
    assert g([2.5, 1.0, 0.0], jump=2.0) == (True, False)


def test_mixing_stride_is_a_permutation():
    for n in (1, 2, 3, 10, 500, 2000, 4096):
        a = core.mixing_stride(n)
        assert sorted((np.arange(n) * a) % n) == list(range(n))
