"""Resamplers by distribution against numpy references (tests/reference/amcl_resampling_ref.py,
nav2's naive sampler in tests/reference/nav2_pf_ref.py), plus their exact properties.

Counts of each particle over R = 4000 resamplings of M = 50 draws (2 * 10^5 draws): means
within 5 standard errors of M w (all four are unbiased; the standard error uses the larger
of the empirical and the multinomial count variance, so that particles drawn a handful of
times are not judged by a zero empirical spread); variances within 5 standard errors (from the
fourth central moments) of the reference implementation's.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import amcl_resampling_ref as ref
from reference import nav2_pf_ref

from ogm2pgbm_jax.errors import ParameterError
from ogm2pgbm_jax.filters import resampling

R, M = 4000, 50
W = np.array([0.0, 0.3, 1e-3, 0.0, 2.0, 0.7, 0.05, 1.0, 0.0, 0.45, 0.2, 1e-6, 0.8, 0.0])


def counts_jax(name, w, runs=R, num=M, seed=0):
    f = jax.jit(jax.vmap(lambda k: resampling.RESAMPLERS[name](k, jnp.asarray(w, jnp.float32), num)))
    idx = np.asarray(f(jax.random.split(jax.random.key(seed), runs)))
    return np.stack([np.bincount(i, minlength=len(w)) for i in idx]), idx


def counts_ref(fn, w, runs=R, num=M, seed=1):
    rng = np.random.default_rng(seed)
    return np.stack([np.bincount(fn(rng, w, num), minlength=len(w)) for _ in range(runs)])


@pytest.mark.parametrize("name", list(resampling.RESAMPLERS))
def test_counts_are_unbiased_and_match_reference_variance(name):
    got, idx = counts_jax(name, W)
    assert idx.dtype == np.int32 and idx.shape == (R, M)
    want = counts_ref(getattr(ref, name), W)
    expect = M * W / W.sum()
    p = W / W.sum()
    se = np.sqrt(np.maximum(got.var(0), M * p * (1 - p)) / R)
    assert np.all(np.abs(got.mean(0) - expect) <= 5 * se + 1e-6), (got.mean(0), expect)
    v1, v2 = got.var(0), want.var(0)
    # Standard error of a variance estimate from the fourth central moment (rare counts are
    # far from Gaussian).
    m4 = lambda c: np.mean((c - c.mean(0)) ** 4, axis=0)  # noqa: E731
    se_v = np.sqrt((m4(got) - v1 ** 2) / R + (m4(want) - v2 ** 2) / R)
    assert np.all(np.abs(v1 - v2) <= 5 * se_v + 1e-9), (name, v1, v2, se_v)


def test_multinomial_matches_nav2_naive_sampler():
    got, _ = counts_jax("multinomial", W, runs=1000)
    want = counts_ref(nav2_pf_ref.naive_multinomial, W, runs=1000)
    p = W / W.sum()
    se = np.sqrt(M * p * (1 - p) * (2 / 1000)) + 1e-9
    assert np.all(np.abs(got.mean(0) - want.mean(0)) <= 5 * se)
    np.testing.assert_allclose(got.var(0), M * p * (1 - p), rtol=0.25, atol=0.02)


def test_low_variance_properties():
    got, idx = counts_jax("systematic", W, runs=500)
    mw = M * W / W.sum()
    assert np.all((got >= np.floor(mw - 1e-4)) & (got <= np.ceil(mw + 1e-4)))
    assert np.all(np.diff(idx, axis=1) >= 0)  # sorted
    got, _ = counts_jax("residual", W, runs=500)
    assert np.all(got >= np.floor(mw - 1e-4))
    got, _ = counts_jax("stratified", W, runs=500)
    assert np.all(np.abs(got - mw) < 2)


@pytest.mark.parametrize("name", list(resampling.RESAMPLERS))
def test_zero_weight_is_never_drawn_in_float32(name):
    # Zeros at both ends and between tiny weights; a total float32 rounding leaves < 1.
    w = np.zeros(1000, np.float32)
    w[1:999:3] = np.float32(1e-7)
    w[500] = 1.0
    w[998] = np.float32(3e-38)
    _, idx = counts_jax(name, w, runs=200, num=1000)
    assert np.all(w[idx.reshape(-1)] > 0)
    # A single positive weight takes every draw.
    one = np.zeros(64, np.float32)
    one[63] = 0.5
    _, idx = counts_jax(name, one, runs=4, num=64)
    assert np.all(idx == 63)


def test_one_signature_and_unknown_name():
    for name, fn in resampling.RESAMPLERS.items():
        out = fn(jax.random.key(0), jnp.ones(7), 11)
        assert out.shape == (11,) and out.dtype == jnp.int32
        assert np.all((np.asarray(out) >= 0) & (np.asarray(out) < 7))
    with pytest.raises(ParameterError, match="did you mean 'systematic'"):
        resampling.get_resampler("sytematic")
