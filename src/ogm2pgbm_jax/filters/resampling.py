"""Resamplers with one signature: ``resample(key, weights, num_samples) -> indices``.

``weights`` (N,) are non-negative (unnormalised is fine); a zero weight is never drawn (also
in float32, where a cumulative sum may end slightly below its total: the cumulative
distribution is set to exactly 1 from the last positive weight on).  ``indices``
(num_samples,) int32 index into the particles.  All four are O(N + M) except multinomial
(a binary search per draw, O(M log N)):

* ``multinomial``: M independent draws (nav2's sampler), in random order;
* ``systematic``: one uniform ``u``, draws at the quantiles ``(m + u) / M``;
* ``stratified``: one uniform per stratum, draws at ``(m + u_m) / M``;
* ``residual``: ``floor(M w_i)`` copies of particle ``i``, the rest multinomial on the
  residual weights ``M w_i - floor(M w_i)``.

The last three return sorted indices (their deterministic part first for ``residual``).
Sorted outputs come from a counting trick instead of a binary search: for sorted query
points ``q_m``, particle ``j`` covers the outputs ``m`` with ``C_{j-1} <= q_m < C_j``, so the
index of output ``m`` is the number of particles whose "first output not below" ``C_j``
is at most ``m``: a histogram of those positions and a cumulative sum.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from ..errors import ParameterError
from . import _random


def _cdf(weights: jax.Array) -> jax.Array:
    """Normalised cumulative weights, exactly 1 from the last positive weight on."""
    w = jnp.asarray(weights, jnp.float32)
    c = jnp.cumsum(w)
    c = c / c[-1]
    n = w.shape[0]
    last = n - 1 - jnp.argmax((w > 0)[::-1])
    return jnp.where(jnp.arange(n) >= last, 1.0, c)


def _from_counts(first_out: jax.Array, num_samples: int, n: int) -> jax.Array:
    """Output index per position, from each particle's first output position ``first_out``
    (non-decreasing, in [0, num_samples])."""
    hist = jnp.zeros((num_samples + 1,), jnp.int32).at[first_out].add(1, mode="drop")
    idx = jnp.cumsum(hist)[:num_samples]
    return jnp.minimum(idx, n - 1).astype(jnp.int32)


def systematic(key: jax.Array, weights: jax.Array, num_samples: int) -> jax.Array:
    """Systematic (low-variance) resampling: quantiles ``(m + u) / M``, one ``u ~ U[0, 1)``."""
    c = _cdf(weights)
    u = _random.uniform(key, (1,))[0]
    m = jnp.float32(num_samples)
    # First output m with (m + u) / M >= C_j:  m >= C_j M - u.
    first = jnp.clip(jnp.ceil(c * m - u), 0, num_samples).astype(jnp.int32)
    return _from_counts(first, num_samples, c.shape[0])


def stratified(key: jax.Array, weights: jax.Array, num_samples: int) -> jax.Array:
    """Stratified resampling: one uniform per stratum, queries ``(m + u_m) / M``."""
    c = _cdf(weights)
    u = _random.uniform(key, (num_samples,))
    cm = c * jnp.float32(num_samples)
    k = jnp.floor(cm).astype(jnp.int32)  # the stratum that contains C_j
    # Strata below k all lie below C_j; stratum k does iff its uniform is below frac(C_j M).
    below = u.at[k].get(mode="fill", fill_value=2.0) < cm - k
    first = jnp.clip(k + below.astype(jnp.int32), 0, num_samples)
    return _from_counts(first, num_samples, c.shape[0])


def multinomial(key: jax.Array, weights: jax.Array, num_samples: int) -> jax.Array:
    """Independent draws from the categorical distribution ``weights / sum(weights)``."""
    c = _cdf(weights)
    u = _random.uniform(key, (num_samples,))
    idx = jnp.searchsorted(c, u, side="right", method="scan")
    return jnp.minimum(idx, c.shape[0] - 1).astype(jnp.int32)


def residual(key: jax.Array, weights: jax.Array, num_samples: int) -> jax.Array:
    """Residual resampling: ``floor(M w)`` deterministic copies, the rest multinomial."""
    w = jnp.asarray(weights, jnp.float32)
    w = w / jnp.sum(w)
    mw = w * jnp.float32(num_samples)
    copies = jnp.floor(mw).astype(jnp.int32)
    # Positions < sum(copies) take the deterministic copies (sorted), the rest the residuals;
    # particle j's copies end at position cumsum(copies)_j.
    det = _from_counts(jnp.minimum(jnp.cumsum(copies), num_samples), num_samples, w.shape[0])
    n_det = jnp.minimum(jnp.sum(copies), num_samples)
    rest = mw - copies
    rest = jnp.where(jnp.sum(rest) > 0, rest, w)  # every weight an exact multiple of 1/M
    drawn = multinomial(key, rest, num_samples)
    pos = jnp.arange(num_samples)
    return jnp.where(pos < n_det, det, drawn[jnp.maximum(pos - n_det, 0)]).astype(jnp.int32)


RESAMPLERS: dict[str, Callable[[jax.Array, jax.Array, int], jax.Array]] = {
    "multinomial": multinomial,
    "systematic": systematic,
    "stratified": stratified,
    "residual": residual,
}
#: Resamplers whose output is sorted by particle index (see the module docstring).
SORTED_OUTPUT = ("systematic", "stratified", "residual")


def get_resampler(name: str) -> Callable[[jax.Array, jax.Array, int], jax.Array]:
    try:
        return RESAMPLERS[name]
    except KeyError:
        import difflib

        close = difflib.get_close_matches(str(name), RESAMPLERS, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ParameterError(
            f"unknown resampler {name!r}{hint} (expected one of {', '.join(RESAMPLERS)})"
        ) from None
