"""Plain Python/numpy port of the sample-set code of nav2_amcl's particle filter (pf/pf.c,
pf/pf_kdtree.c): resampling with KLD-adaptive size and random injection, the resample
limit, the recovery averages, the convergence test and the set statistics.

Written from the algorithms' description, sequentially as nav2 runs them (one draw at a
time, a Python set standing in for the kd-tree's leaves), independently of the JAX code.
Two documented differences from nav2, mirrored here because the project makes them:
``w_avg`` is the mean likelihood ``sum_i w_i p_i`` (nav2 divides once more by the particle
count) and the yaw bins are taken of the wrapped yaw.
"""

from __future__ import annotations

import math

import numpy as np

BIN = (0.5, 0.5, math.radians(10.0))


def resample_limit(k: int, pop_err: float, pop_z: float, min_samples: int, max_samples: int) -> int:
    """pf_resample_limit."""
    if k <= 1:
        return max_samples
    a = 1.0
    b = 2.0 / (9.0 * (k - 1))
    c = math.sqrt(2.0 / (9.0 * (k - 1))) * pop_z
    x = a - b + c
    n = int(math.ceil((k - 1) / (2.0 * pop_err) * x * x * x))
    return min(max(n, min_samples), max_samples)


def bin_of(pose) -> tuple[int, int, int]:
    yaw = math.atan2(math.sin(pose[2]), math.cos(pose[2]))
    return (math.floor(pose[0] / BIN[0]), math.floor(pose[1] / BIN[1]), math.floor(yaw / BIN[2]))


def kld_keep(draws, pop_err, pop_z, min_samples, max_samples) -> int:
    """How many of the poses ``draws`` (in order) nav2's resampling loop keeps."""
    leaves: set = set()
    count = 0
    for pose in draws:
        count += 1
        leaves.add(bin_of(pose))
        if count > resample_limit(len(leaves), pop_err, pop_z, min_samples, max_samples):
            break
        if count >= max_samples:
            break
    return count


def naive_multinomial(rng, weights, num):
    """nav2's 'naive discrete event sampler': a linear search of the cumulative table."""
    w = np.asarray(weights, np.float64)
    c = np.concatenate([[0.0], np.cumsum(w / w.sum())])
    out = np.empty(num, np.int64)
    for m in range(num):
        r = rng.random()
        i = 0
        while i < len(w) and not (c[i] <= r < c[i + 1]):
            i += 1
        out[m] = min(i, len(w) - 1)
    return out


def running_averages(w_slow, w_fast, w_avg, alpha_slow, alpha_fast):
    """pf_update_sensor's recovery bookkeeping (0 = unset)."""
    w_slow = w_avg if w_slow == 0.0 else w_slow + alpha_slow * (w_avg - w_slow)
    w_fast = w_avg if w_fast == 0.0 else w_fast + alpha_fast * (w_avg - w_fast)
    return w_slow, w_fast


def injection_probability(w_slow, w_fast):
    if w_slow == 0.0:
        return 0.0
    return max(0.0, 1.0 - w_fast / w_slow)


def converged(poses, dist_threshold):
    """pf_update_converged: every sample within dist_threshold of the mean in x and y."""
    mx, my = np.mean(poses[:, 0]), np.mean(poses[:, 1])
    return bool(np.all((np.abs(poses[:, 0] - mx) <= dist_threshold)
                       & (np.abs(poses[:, 1] - my) <= dist_threshold)))


def set_statistics(poses, weights):
    """pf_cluster_stats for the whole set: weighted mean, covariance, circular yaw variance."""
    w = np.asarray(weights, np.float64) / np.sum(weights)
    m = np.array([w @ poses[:, 0], w @ poses[:, 1], w @ np.cos(poses[:, 2]), w @ np.sin(poses[:, 2])])
    mean = np.array([m[0], m[1], math.atan2(m[3], m[2])])
    cov = np.zeros((3, 3))
    for j in range(2):
        for k in range(2):
            cov[j, k] = w @ (poses[:, j] * poses[:, k]) - mean[j] * mean[k]
    cov[2, 2] = -2.0 * math.log(math.sqrt(m[2] ** 2 + m[3] ** 2))
    return mean, cov


def amcl_update(rng, samples, odom_prev, odom_now, model, alphas, laser: dict, pop_err, pop_z,
                min_samples, max_samples):
    """One AMCL update in numpy (the benchmark's reference): motion, likelihood field,
    normalisation, multinomial resampling with nav2's KLD stopping rule, set statistics.

    ``laser``: keyword arguments of
    :func:`~reference.nav2_laser_ref.likelihood_field_vectorized` except ``samples``.
    """
    from . import nav2_laser_ref, nav2_motion_ref

    moved = nav2_motion_ref.sample(model, rng, samples, odom_prev, odom_now, alphas)
    w = nav2_laser_ref.likelihood_field_vectorized(moved, **laser)
    w = w / w.sum()
    draws = np.minimum(np.searchsorted(np.cumsum(w), rng.random(max_samples), side="right"),
                       len(w) - 1)
    n = kld_keep(moved[draws], pop_err, pop_z, min_samples, max_samples)
    new = moved[draws[:n]]
    mean, cov = set_statistics(new, np.ones(n))
    return new, mean, cov
