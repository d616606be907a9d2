"""Odometry motion models against the numpy port of amcl / nav2 (tests/reference/nav2_motion_ref.py).

Noise-free (alphas 0): exact agreement (float32).  With noise: by distribution, 10^5 samples
from one start pose, means within 5 standard errors, standard deviations within 2 %,
correlations within 0.02 (the sampling error of a correlation at 10^5 samples is < 0.004).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import nav2_motion_ref as ref

from ogm2pgbm_jax.errors import ParameterError
from ogm2pgbm_jax.filters import motion

N = 100_000
ALPHAS = (0.2, 0.1, 0.3, 0.15, 0.25)
START = np.array([1.0, -2.0, -2.0])  # the particle's pose in the map (yaw unlike the odometry's)


def odom_case(name):
    y0 = 0.3
    prev = np.array([4.0, 1.0, y0])
    fwd = np.array([math.cos(y0), math.sin(y0)])
    side = np.array([-math.sin(y0), math.cos(y0)])
    cases = {
        "forward": np.r_[prev[:2] + 0.3 * fwd, y0 + 0.05],
        "backward": np.r_[prev[:2] - 0.2 * fwd, y0 - 0.1],
        "rotate": np.r_[prev[:2] + 0.004 * fwd, y0 + 0.4],  # < 1 cm: rot1 = 0 (diff)
        "sideways": np.r_[prev[:2] + 0.25 * side + 0.05 * fwd, y0 + 0.2],
        "wrap": np.r_[prev[:2] + 0.2 * fwd, y0 + 2.9],  # odometry yaw crosses +pi
    }
    return prev, cases[name]


SAMPLE = jax.jit(motion.sample_odometry, static_argnums=1)


def jax_sample(model, start, prev, now, alphas, n=N, key=0):
    particles = jnp.broadcast_to(jnp.asarray(start, jnp.float32), (n, 3))
    f = SAMPLE
    return np.asarray(f(jax.random.key(key), model, particles, prev, now, jnp.asarray(alphas)),
                      np.float64)


def stats(samples, start):
    d = samples - start
    d[:, 2] = np.arctan2(np.sin(d[:, 2]), np.cos(d[:, 2]))
    return d.mean(0), d.std(0), np.corrcoef(d.T), d


@pytest.mark.parametrize("model", motion.MOTION_MODELS)
@pytest.mark.parametrize("case", ["forward", "backward", "rotate", "sideways", "wrap"])
def test_noise_free_motion_is_exact(model, case):
    prev, now = odom_case(case)
    starts = np.array([START, [0.0, 0.0, 3.1], [2.0, 5.0, -3.1], [-1.0, 1.0, 0.0]])
    got = np.stack([jax_sample(model, s, prev, now, np.zeros(5), n=4)[0] for s in starts])
    want = ref.sample(model, np.random.default_rng(0), starts, prev, now, (0, 0, 0, 0, 0))
    err = got - want
    err[:, 2] = np.arctan2(np.sin(err[:, 2]), np.cos(err[:, 2]))
    np.testing.assert_allclose(err, 0, atol=2e-5)
    assert np.all(np.abs(got[:, 2]) <= np.pi + 1e-6)


@pytest.mark.parametrize("model", motion.MOTION_MODELS)
@pytest.mark.parametrize("case", ["forward", "backward", "rotate", "sideways"])
def test_noise_matches_reference_distribution(model, case):
    prev, now = odom_case(case)
    got = jax_sample(model, START, prev, now, ALPHAS)
    want = ref.sample(model, np.random.default_rng(1), np.repeat(START[None], N, 0), prev, now,
                      ALPHAS)
    m1, s1, c1, _ = stats(got, START)
    m2, s2, c2, _ = stats(want, START)
    se = np.sqrt(s1 ** 2 / N + s2 ** 2 / N)
    assert np.all(np.abs(m1 - m2) <= 5 * se + 1e-7), (m1, m2, se)
    np.testing.assert_allclose(s1, s2, rtol=0.02, atol=1e-7)
    assert np.nanmax(np.abs(np.nan_to_num(c1) - np.nan_to_num(c2))) < 0.02
    assert np.all(s1 > 0)  # every coordinate is noisy: the comparison is not of constants


def test_corrected_models_take_square_roots():
    """diff-corrected's translation spread is sqrt(a3) * trans for a straight move; legacy
    diff's is a3 * trans^2 (the variance-like term used as a standard deviation)."""
    prev, now = np.zeros(3), np.array([0.5, 0.0, 0.0])
    a = (0.0, 0.0, 0.36, 0.0, 0.0)
    for model, want in (("diff-corrected", 0.6 * 0.5), ("diff", 0.36 * 0.25)):
        s = jax_sample(model, np.zeros(3), prev, now, a)
        assert abs(s[:, 0].std() / want - 1) < 0.02
        assert s[:, 1].std() < 1e-6


def test_motion_is_relative_to_the_particle_heading():
    """The same odometry motion moves particles along their own headings."""
    prev, now = np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
    for model in motion.MOTION_MODELS:
        out = jax_sample(model, [3.0, 4.0, math.pi / 2], prev, now, np.zeros(5), n=1)[0]
        np.testing.assert_allclose(out, [3.0, 5.0, math.pi / 2], atol=1e-6)


def test_same_key_same_samples_and_unknown_model():
    prev, now = odom_case("forward")
    a = jax_sample("omni-corrected", START, prev, now, ALPHAS, n=1000, key=3)
    b = jax_sample("omni-corrected", START, prev, now, ALPHAS, n=1000, key=3)
    c = jax_sample("omni-corrected", START, prev, now, ALPHAS, n=1000, key=4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    with pytest.raises(ParameterError, match="did you mean 'omni'"):
        motion.check_motion_model("omnii")
