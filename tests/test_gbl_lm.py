"""The LM solver against scipy.optimize.least_squares on the same residuals (test oracle only)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

scipy_optimize = pytest.importorskip("scipy.optimize")

from ogm2pgbm_jax import se2  # noqa: E402
from ogm2pgbm_jax.gbl import levenberg_marquardt  # noqa: E402


def window_problem(seed: int, k: int = 6, n: int = 40):
    """A random sliding-window pose problem: k poses, odometry between-factors, a prior on the
    first pose, and point-to-landmark residuals (smooth, nonlinear in yaw)."""
    rng = np.random.default_rng(seed)
    truth = np.cumsum(np.c_[rng.uniform(0.2, 0.5, k), rng.normal(0, 0.1, k), rng.normal(0, 0.2, k)], 0)
    odo = se2.between(truth[:-1], truth[1:]) + rng.normal(0, [0.02, 0.02, 0.01], (k - 1, 3))
    landmarks = rng.uniform(-5, 8, (n, 2))
    obs = []
    for p in truth:   # landmark positions seen from each pose, with noise and a few outliers
        local = se2.transform_points(se2.inverse(p), landmarks)
        local = local + rng.normal(0, 0.02, local.shape)
        bad = rng.random(n) < 0.1
        local[bad] += rng.normal(0, 0.3, (bad.sum(), 2))
        obs.append(local)
    obs = np.asarray(obs)
    x0 = (truth + rng.normal(0, [0.1, 0.1, 0.05], truth.shape)).ravel()
    return truth, odo, landmarks, obs, x0


def residuals_factory(xp):
    def residuals(x, odo, landmarks, obs, prior):
        poses = x.reshape(-1, 3)
        c, s = xp.cos(poses[:, 2]), xp.sin(poses[:, 2])
        # Landmark residuals: observed point moved into the world minus the landmark.
        wx = poses[:, 0:1] + c[:, None] * obs[..., 0] - s[:, None] * obs[..., 1]
        wy = poses[:, 1:2] + s[:, None] * obs[..., 0] + c[:, None] * obs[..., 1]
        r_lm = xp.stack([wx - landmarks[None, :, 0], wy - landmarks[None, :, 1]], -1).reshape(-1)
        # Odometry: predicted relative pose minus measured (yaw difference wrapped smoothly).
        a, b = poses[:-1], poses[1:]
        ca, sa = xp.cos(a[:, 2]), xp.sin(a[:, 2])
        dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
        rel = xp.stack([ca * dx + sa * dy, -sa * dx + ca * dy], -1)
        dyaw = b[:, 2] - a[:, 2] - odo[:, 2]
        r_odo = xp.concatenate([((rel - odo[:, :2]) / 0.02).reshape(-1), xp.sin(dyaw) / 0.01])
        r_prior = (poses[0] - prior) / xp.array([0.05, 0.05, 0.02])
        return xp.concatenate([r_lm, r_odo, r_prior])
    return residuals


@pytest.mark.parametrize("loss", ["l2", "huber", "cauchy"])
@pytest.mark.parametrize("seed", range(4))
def test_lm_matches_scipy_least_squares(seed, loss):
    truth, odo, landmarks, obs, x0 = window_problem(seed)
    prior = truth[0]
    f_np = residuals_factory(np)
    scale = 0.1
    ref = scipy_optimize.least_squares(
        lambda x: f_np(x, odo, landmarks, obs, prior), x0, loss="linear" if loss == "l2" else loss,
        f_scale=scale, xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=2000, method="trf")
    with jax.enable_x64(True):
        f_j = residuals_factory(jnp)
        args = tuple(jnp.asarray(a) for a in (odo, landmarks, obs, prior))
        x, info = jax.jit(lambda x0, *a: levenberg_marquardt(
            f_j, x0, *a, loss=loss, scale=scale, max_iterations=200, tol=1e-14))(jnp.asarray(x0), *args)
        x = np.asarray(x)
    np.testing.assert_allclose(x, ref.x, atol=1e-4)
    assert float(info.cost) <= float(info.initial_cost)
    assert int(info.iterations) < 200 or bool(info.converged)


def test_lm_vmaps_over_problems_and_reports_convergence():
    problems = [window_problem(s) for s in range(3)]
    f_j = residuals_factory(jnp)
    stack = lambda i: jnp.asarray(np.stack([p[i] for p in problems]))
    odo, landmarks, obs, x0 = stack(1), stack(2), stack(3), stack(4)
    prior = jnp.asarray(np.stack([p[0][0] for p in problems]))
    solve = jax.jit(jax.vmap(lambda x0, o, l, ob, pr: levenberg_marquardt(
        f_j, x0, o, l, ob, pr, loss="huber", scale=0.1, max_iterations=50)))
    x, info = solve(x0, odo, landmarks, obs, prior)
    assert x.shape == x0.shape and info.converged.shape == (3,)
    f_np = residuals_factory(np)
    for i, (truth, o, l, ob, start) in enumerate(problems):
        ref = scipy_optimize.least_squares(lambda v: f_np(v, o, l, ob, truth[0]), start,
                                           loss="huber", f_scale=0.1, xtol=1e-12, ftol=1e-12)
        np.testing.assert_allclose(np.asarray(x[i]), ref.x, atol=2e-3)   # float32 here
    assert bool(np.all(np.asarray(info.cost) < np.asarray(info.initial_cost)))
