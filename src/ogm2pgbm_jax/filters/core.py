"""Filter core: log-weights, KLD-adaptive particle counts, recovery, estimates, gating.

Everything works on fixed shapes: a filter always holds ``max_particles`` particles and an
``active`` mask says which of them are in use (the first ``n`` after a KLD resampling).
Inactive particles have log-weight ``-inf`` and are ignored by every statistic.

KLD sampling (Fox 2003, nav2 ``pf_resample_limit``).  Resampling draws particles one by
one into a histogram of bins ``0.5 m x 0.5 m x 10 deg`` and stops as soon as the count
exceeds::

    n(k) = ceil((k - 1) / (2 pf_err) * (1 - 2 / (9 (k - 1)) + sqrt(2 / (9 (k - 1))) pf_z)^3)

clamped to ``[min_particles, max_particles]`` (``max_particles`` while ``k <= 1``), where
``k`` is the number of occupied bins so far (nav2 uses ``pf_z`` itself as the normal
quantile; so does this).  Here all ``max_particles`` are drawn, in random order, and the
stopping rule is evaluated for every prefix at once: ``k`` of each prefix is a cumulative
sum of "first sample of its bin" flags, found with a hash table of bins (scatter-min of the
sample index; a second hash resolves the rare slot collisions - a bin that collides with
another under both hashes is missed, which changes ``n`` only when hundreds of bins are
occupied, where ``n(k)`` has long reached ``max_particles``).

Recovery (Augmented MCL, Thrun et al. 2005): running averages ``w_slow``, ``w_fast`` of the
mean observation likelihood ``w_avg = sum_i w_i p(z | x_i)`` (prior weights ``w_i``), updated
as ``w += alpha (w_avg - w)`` (set to ``w_avg`` when zero); each resampled particle is
replaced by a random pose with probability ``max(0, 1 - w_fast / w_slow)``.  Two differences
from nav2: nav2 divides ``w_avg`` once more by the particle count, which makes the ratio
jump whenever KLD changes the count (the mean likelihood does not); and nav2 resets both
averages after every injection (``recovery_reset``, off by default), so that a kidnapping
triggers one small burst - the averages restart at the lost level - instead of a rising
injection until a hypothesis fits again (in the paper's office, a 5 m kidnapping with
recovery alphas 0.001 / 0.1: 3 of 10 runs recover with the reset, 9 of 10 without).  The
averages are kept as logarithms (``-inf`` = zero).

Estimate (nav2 publishes the mean of the heaviest cluster).  Instead of nav2's kd-tree
connected components, the heaviest hypothesis is found by a few mean-shift steps: start
with the weighted mean (circular for the yaw) of the particles in the heaviest 3 x 3 window
of 1 m bins over the map, then repeatedly take the weighted mean of the particles within
``CLUSTER_RADIUS`` (1 m) and ``CLUSTER_YAW_RADIUS`` (0.5 rad) of the current centre (the
returned weight is that of the last step's members).  A
compact posterior is averaged whole; far-away hypotheses and injected random particles do
not pull the estimate.
The covariance is the weighted covariance of the whole set, as nav2 publishes it, with the
circular variance ``-2 log R`` (``R`` the mean resultant length) for the yaw and zero
position-yaw terms; it is computed about the mean, so large coordinates do not cancel.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import se2
from ._math import sincos

# nav2's kd-tree bin (pf.c: pf_kdtree_alloc sizes): 0.5 m, 0.5 m, 10 deg.
KLD_BIN = (0.5, 0.5, float(np.deg2rad(10.0)))
CLUSTER_RADIUS = 1.0  # m
CLUSTER_YAW_RADIUS = 0.5  # rad
MEAN_SHIFT_STEPS = 3
_NEG_INF = -jnp.inf


# --------------------------------------------------------------------------------------
# Log-weights
# --------------------------------------------------------------------------------------
def normalize_log_weights(log_w: jax.Array, active: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Normalise over the active particles: returns ``(log_w - logsumexp, logsumexp)``;
    inactive entries are ``-inf``.  If no active weight is positive, the active particles
    get equal weights (nav2's fall-back) and the returned log-sum is ``-inf``."""
    log_w = jnp.where(active, log_w, _NEG_INF)
    top = jnp.max(log_w)
    finite = jnp.isfinite(top)
    top = jnp.where(finite, top, 0.0)
    total = top + jnp.log(jnp.sum(jnp.exp(log_w - top)))
    n = jnp.maximum(jnp.sum(active), 1)
    uniform = jnp.where(active, -jnp.log(n.astype(jnp.float32)), _NEG_INF)
    out = jnp.where(finite, jnp.where(active, log_w - total, _NEG_INF), uniform)
    return out, jnp.where(finite, total, _NEG_INF)


def weights(log_w: jax.Array) -> jax.Array:
    """Normalised weights (zeros for inactive) from normalised log-weights."""
    return jnp.exp(log_w)


def effective_sample_size(log_w: jax.Array) -> jax.Array:
    """``1 / sum w^2`` of normalised log-weights."""
    return 1.0 / jnp.sum(jnp.exp(2.0 * log_w))


# --------------------------------------------------------------------------------------
# KLD
# --------------------------------------------------------------------------------------
def kld_limit(k: jax.Array, pf_err: Any, pf_z: Any, min_particles: Any, max_particles: int
              ) -> jax.Array:
    """nav2's ``pf_resample_limit``: particles needed for ``k`` occupied bins (int32)."""
    k = jnp.asarray(k, jnp.float32)
    km1 = jnp.maximum(k - 1.0, 1.0)
    b = 2.0 / (9.0 * km1)
    x = 1.0 - b + jnp.sqrt(b) * pf_z
    n = jnp.ceil(km1 / (2.0 * pf_err) * x * x * x)
    n = jnp.clip(n, jnp.asarray(min_particles, jnp.float32), float(max_particles))
    return jnp.where(k <= 1, max_particles, n).astype(jnp.int32)


def kld_bins(particles: jax.Array, bin_size=KLD_BIN) -> jax.Array:
    """(N, 3) int32 bin of each pose (yaw wrapped first)."""
    x = jnp.floor(particles[:, 0] / bin_size[0])
    y = jnp.floor(particles[:, 1] / bin_size[1])
    two_pi = jnp.float32(2 * np.pi)
    yaw = particles[:, 2] - two_pi * jnp.round(particles[:, 2] / two_pi)
    t = jnp.floor(yaw / bin_size[2])
    return jnp.stack([x, y, t], -1).astype(jnp.int32)


def _hash(keys: jax.Array, mults: tuple[int, int, int], table_size: int) -> jax.Array:
    k = keys.astype(jnp.uint32)
    h = (k[:, 0] * jnp.uint32(mults[0])) ^ (k[:, 1] * jnp.uint32(mults[1])) \
        ^ (k[:, 2] * jnp.uint32(mults[2]))
    h = h ^ (h >> 15)
    return (h & jnp.uint32(table_size - 1)).astype(jnp.int32)


def _table_size(n: int) -> int:
    # 2-4 slots per sample: with k occupied bins about k^2 / (2 m) of them share a slot in
    # the first round; the second hash resolves those (see the module docstring).
    return 1 << max(int(np.ceil(np.log2(max(2 * n, 64)))), 6)


def first_of_bin(keys: jax.Array) -> jax.Array:
    """(N,) bool: sample i is the first (lowest index) of its bin ``keys[i]`` (N, 3)."""
    n = keys.shape[0]
    m = _table_size(n)
    iota = jnp.arange(n, dtype=jnp.int32)

    def claim(slot, take):
        table = jnp.full((m,), n, jnp.int32).at[jnp.where(take, slot, m)].min(iota, mode="drop")
        return table[slot]

    c1 = claim(_hash(keys, (73856093, 19349663, 83492791), m), jnp.ones((n,), bool))
    collided = jnp.any(keys[c1] != keys, axis=-1)
    c2 = claim(_hash(keys, (2654435761, 2246822519, 3266489917), m), collided)
    return jnp.where(collided, c2 == iota, c1 == iota)


def kld_count(particles: jax.Array, pf_err: Any, pf_z: Any, min_particles: Any,
              max_particles: int | None = None) -> jax.Array:
    """Particles nav2 would keep when drawing ``particles`` (N, 3) in this order (int32)."""
    n = particles.shape[0]
    max_particles = n if max_particles is None else max_particles
    k = jnp.cumsum(first_of_bin(kld_bins(particles)).astype(jnp.int32))
    count = jnp.arange(1, n + 1, dtype=jnp.int32)
    stop = count > kld_limit(k, pf_err, pf_z, min_particles, max_particles)
    return jnp.where(jnp.any(stop), jnp.argmax(stop) + 1, n).astype(jnp.int32)


def mixing_stride(n: int) -> int:
    """An integer near ``n / golden ratio`` coprime with ``n``: ``m -> (a m + b) mod n``
    visits every index once, and its prefixes spread evenly over a sorted resample."""
    if n <= 2:
        return 1
    a = int(round(n / ((1 + 5 ** 0.5) / 2)))
    while np.gcd(a, n) != 1:
        a += 1
    return a


# --------------------------------------------------------------------------------------
# Recovery
# --------------------------------------------------------------------------------------
def update_running_averages(log_w_slow, log_w_fast, log_w_avg, alpha_slow, alpha_fast):
    """``w += alpha (w_avg - w)`` in log space; a zero (``-inf``) average takes ``w_avg``.
    Skipped when ``w_avg`` is zero (nav2 skips the update when the total weight is 0)."""
    ok = jnp.isfinite(log_w_avg)

    def mix(log_w, alpha):
        alpha = jnp.asarray(alpha, jnp.float32)
        keep = jnp.where(alpha < 1, jnp.log1p(-alpha) + log_w, _NEG_INF)
        new = jnp.where(alpha > 0, jnp.log(alpha) + log_w_avg, _NEG_INF)
        mixed = jnp.logaddexp(keep, new)
        mixed = jnp.where(jnp.isfinite(log_w), mixed, log_w_avg)
        return jnp.where(ok, mixed, log_w)

    return mix(log_w_slow, alpha_slow), mix(log_w_fast, alpha_fast)


def injection_probability(log_w_slow, log_w_fast) -> jax.Array:
    """``max(0, 1 - w_fast / w_slow)``; 0 while the averages are unset."""
    p = 1.0 - jnp.exp(log_w_fast - log_w_slow)
    return jnp.where(jnp.isfinite(log_w_slow) & jnp.isfinite(log_w_fast),
                     jnp.clip(p, 0.0, 1.0), 0.0)


# --------------------------------------------------------------------------------------
# Estimates
# --------------------------------------------------------------------------------------
def set_statistics(particles: jax.Array, w: jax.Array, cos_sin: tuple[jax.Array, jax.Array]
                   | None = None) -> tuple[jax.Array, jax.Array]:
    """Weighted mean (3,) and covariance (3, 3) of the set (weights ``w`` sum to 1).

    Position covariance about the mean; yaw variance ``-2 log R``; no position-yaw terms.
    ``cos_sin``: the particles' ``cos(yaw), sin(yaw)`` if already computed.
    """
    x, y = particles[:, 0], particles[:, 1]
    c, s = cos_sin if cos_sin is not None else sincos(particles[:, 2])[::-1]
    # First moments, then second moments about the mean.  (Separate sums: XLA's CPU
    # reductions of stacked (N, k) arrays run several times slower.)
    total = jnp.maximum(jnp.sum(w), 1e-30)
    mx, my = jnp.sum(w * x) / total, jnp.sum(w * y) / total
    mc, ms = jnp.sum(w * c), jnp.sum(w * s)
    dx, dy = x - mx, y - my
    c2 = [jnp.sum(w * dx * dx) / total, jnp.sum(w * dy * dy) / total, jnp.sum(w * dx * dy) / total]
    r = jnp.hypot(mc, ms) / total
    caa = -2.0 * jnp.log(jnp.clip(r, 1e-30, 1.0))
    zero = jnp.zeros_like(caa)
    cov = jnp.stack([jnp.stack([c2[0], c2[2], zero]), jnp.stack([c2[2], c2[1], zero]),
                     jnp.stack([zero, zero, caa])])
    return jnp.stack([mx, my, jnp.arctan2(ms, mc)]), cov


class ClusterGrid(NamedTuple):
    """Axis-aligned grid of ``cell``-metre bins over the map, for finding the heaviest
    region (a pytree; ``shape`` is read from ``zeros``, whose values are unused)."""

    origin: jax.Array  # (2,) world (x, y) of the lower-left corner
    cell: jax.Array    # () metres
    zeros: jax.Array   # (rows, cols) float32 zeros: the shape carrier


def cluster_grid(bounds: tuple[float, float, float, float], radius: float = CLUSTER_RADIUS,
                 max_cells: int = 1 << 16) -> ClusterGrid:
    """The grid over ``(x_min, y_min, x_max, y_max)`` with bins of ``radius`` (coarser if
    that would exceed ``max_cells`` bins)."""
    x0, y0, x1, y1 = bounds
    cell = float(radius)
    while True:
        cols = max(int(np.ceil((x1 - x0) / cell)), 1)
        rows = max(int(np.ceil((y1 - y0) / cell)), 1)
        if rows * cols <= max_cells:
            break
        cell *= 2.0
    return ClusterGrid(jnp.asarray([x0, y0], jnp.float32), jnp.asarray(cell, jnp.float32),
                       jnp.zeros((rows, cols), jnp.float32))


def cluster_estimate(particles: jax.Array, w: jax.Array, grid: ClusterGrid,
                     radius: Any = CLUSTER_RADIUS, yaw_radius: Any = CLUSTER_YAW_RADIUS,
                     steps: int = MEAN_SHIFT_STEPS,
                     cos_sin: tuple[jax.Array, jax.Array] | None = None
                     ) -> tuple[jax.Array, jax.Array]:
    """Mean pose (3,) and total weight () of the heaviest hypothesis (see module docstring).

    Args:
        particles: (N, 3); w: (N,) non-negative weights (zeros are ignored).
        grid: :func:`cluster_grid` of the map (particles off it count in its border bins).
        cos_sin: the particles' ``cos(yaw), sin(yaw)`` if already computed.
    """
    rows, cols = grid.zeros.shape
    x, y, yaw = particles[:, 0], particles[:, 1], particles[:, 2]
    ix = jnp.clip(jnp.floor((x - grid.origin[0]) / grid.cell), 0, cols - 1).astype(jnp.int32)
    iy = jnp.clip(jnp.floor((y - grid.origin[1]) / grid.cell), 0, rows - 1).astype(jnp.int32)
    hist = (grid.zeros.reshape(-1).at[iy * cols + ix].add(w)).reshape(rows, cols)
    padded = jnp.pad(hist, 1)
    window = sum(padded[i:i + rows, j:j + cols] for i in range(3) for j in range(3))
    best = jnp.argmax(window.reshape(-1))
    cx = grid.origin[0] + (best % cols + 0.5) * grid.cell
    cy = grid.origin[1] + (best // cols + 0.5) * grid.cell

    # First step: everything within the heaviest 3 x 3 window, any heading (circular mean).
    half = 1.5 * grid.cell
    wm = jnp.where((jnp.abs(x - cx) <= half) & (jnp.abs(y - cy) <= half), w, 0.0)
    c, s = cos_sin if cos_sin is not None else sincos(yaw)[::-1]
    sums = [jnp.sum(wm * x), jnp.sum(wm * y), jnp.sum(wm * c), jnp.sum(wm * s)]
    tot = jnp.sum(wm)
    safe = jnp.maximum(tot, 1e-30)
    cx, cy = jnp.where(tot > 0, sums[0] / safe, cx), jnp.where(tot > 0, sums[1] / safe, cy)
    cyaw = jnp.arctan2(sums[3], sums[2])
    # Then mean-shift steps with the position and heading radii.  The members lie within
    # yaw_radius (< pi / 2) of the centre, where the mean of the wrapped differences is the
    # circular mean to well within float32 (and needs no trigonometry per particle).
    two_pi = jnp.float32(2 * np.pi)
    for _ in range(steps):
        d = yaw - cyaw
        d = d - two_pi * jnp.round(d / two_pi)
        near = ((x - cx) ** 2 + (y - cy) ** 2 <= radius * radius) & (jnp.abs(d) <= yaw_radius)
        wm = jnp.where(near, w, 0.0)
        sums = [jnp.sum(wm * x), jnp.sum(wm * y), jnp.sum(wm * d)]
        tot = jnp.sum(wm)
        safe = jnp.maximum(tot, 1e-30)
        ok = tot > 0
        cx = jnp.where(ok, sums[0] / safe, cx)
        cy = jnp.where(ok, sums[1] / safe, cy)
        cyaw = jnp.where(ok, cyaw + sums[2] / safe, cyaw)
    cyaw = cyaw - two_pi * jnp.round(cyaw / two_pi)
    return jnp.stack([cx, cy, cyaw]), tot


def is_converged(particles: jax.Array, active: jax.Array, dist_threshold: Any) -> jax.Array:
    """nav2's ``pf_update_converged``: every active particle within ``dist_threshold`` of the
    (unweighted) mean in x and in y."""
    n = jnp.maximum(jnp.sum(active), 1)
    mx = jnp.sum(jnp.where(active, particles[:, 0], 0.0)) / n
    my = jnp.sum(jnp.where(active, particles[:, 1], 0.0)) / n
    far = (jnp.abs(particles[:, 0] - mx) > dist_threshold) | \
          (jnp.abs(particles[:, 1] - my) > dist_threshold)
    return ~jnp.any(far & active)


# --------------------------------------------------------------------------------------
# Update gating
# --------------------------------------------------------------------------------------
def gate(odom_ref: jax.Array, odom_now: jax.Array, initialized: jax.Array, update_min_d: Any,
         update_min_a: Any, max_odom_jump: Any) -> tuple[jax.Array, jax.Array]:
    """``(update, jump)``: whether a scan updates the filter, and whether its odometry jumped.

    nav2's rule: the first scan always updates; later ones when ``|dx| > update_min_d`` or
    ``|dy| > update_min_d`` (odometry-frame components) or ``|dyaw| > update_min_a`` since the
    last update.  GMCL's guard: a translation above ``max_odom_jump`` is a jump: no update,
    and the motion is dropped.
    """
    d = odom_now - odom_ref
    dyaw = jnp.abs(se2.wrap_angle(d[2]))
    moved = (jnp.abs(d[0]) > update_min_d) | (jnp.abs(d[1]) > update_min_d) | (dyaw > update_min_a)
    jump = initialized & (jnp.sqrt(d[0] * d[0] + d[1] * d[1]) > max_odom_jump)
    update = ~initialized | (moved & ~jump)
    return update, jump


def estimate(particles: jax.Array, w: jax.Array, grid: ClusterGrid
             ) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(pose, cluster_weight, covariance)``: :func:`cluster_estimate` and the set's
    :func:`set_statistics`, sharing the trigonometry."""
    cs = sincos(particles[:, 2])[::-1]
    pose, weight = cluster_estimate(particles, w, grid, cos_sin=cs)
    _, cov = set_statistics(particles, w, cs)
    return pose, weight, cov
