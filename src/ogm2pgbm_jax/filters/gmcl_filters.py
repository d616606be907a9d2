"""GMCL's optimal and intelligent filters (Alshikh Khalil & Hatem 2021) as pure functions.

The self-adaptive filter (Similar Energy Region) is in :mod:`.energy`; the step that puts
the pieces together is :meth:`~.pf.FilterKernel.update`, the factory :func:`~.pf.gmcl`.

* :func:`optimal_proposal`: every particle draws ``N_aux`` motion samples, all are weighted
  by the laser model; the particle moves to its best sample and its weight is multiplied by
  the mean likelihood of its samples (``log mean exp`` of their log-likelihoods).
* :func:`crossover_mutation`: among the active particles below the mean weight ``1 / n``,
  every third (so a third of them) is paired with a random particle at or above it and
  replaced by the crossover ``a x_low + (1 - a) x_high`` or, with probability
  ``mutation_probability``, by the mutation ``x_high + a (x_high - x_low)``
  (``a = crossover_alpha``); the new particle's log weight is the old particle's prior log
  weight plus its new log-likelihood.  Yaws are mixed along the shorter arc (``yaw_low + (1
  - a) wrap(yaw_high - yaw_low)``): GMCL mixes them as plain numbers, which sends the child
  of 179 deg and -179 deg to 0 deg.

Shapes are fixed: ``ceil(N / 3)`` children are computed (and scattered back where there
are fewer low particles).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from . import _random, core
from .motion import wrap


def optimal_proposal(aux: jax.Array, loglik: Callable[[jax.Array], jax.Array]
                     ) -> tuple[jax.Array, jax.Array, jax.Array]:
    """GMCL's optimal filter on motion samples ``aux`` (N, A, 3).

    Args:
        aux: ``A`` motion samples of each of ``N`` particles.
        loglik: (M, 3) poses -> (M,) log-likelihoods.

    Returns:
        ``(particles (N, 3), log_likelihood (N,), best (N,))``: each particle's best sample,
        the log of the mean likelihood of its samples, the index of the best sample.
    """
    n, a, _ = aux.shape
    ll = loglik(aux.reshape(n * a, 3)).reshape(n, a)
    best = jnp.argmax(ll, axis=1)
    particles = jnp.take_along_axis(aux, best[:, None, None], axis=1)[:, 0]
    mean_ll = jax.scipy.special.logsumexp(ll, axis=1) - jnp.log(jnp.float32(a))
    return particles, mean_ll, best


def crossover_mutation(
    key: jax.Array, particles: jax.Array, log_w: jax.Array, prior_log_w: jax.Array,
    active: jax.Array, loglik: Callable[[jax.Array, jax.Array], jax.Array],
    crossover_alpha: Any, mutation_probability: Any,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """GMCL's intelligent filter (see the module docstring).

    Args:
        key: PRNG key.
        particles: (N, 3) after the motion update.
        log_w: (N,) log weights after the sensor update (any normalisation).
        prior_log_w: (N,) log weights before the sensor update.
        active: (N,) bool.
        loglik: ``(poses (M, 3), counted (M,)) -> (M,)`` log-likelihoods.
        crossover_alpha, mutation_probability: GMCL's ``a`` and ``p_mut``.

    Returns:
        ``(particles, log_w, replaced)``: the new set, its log weights and a (N,) mask of
        the replaced particles.
    """
    n = particles.shape[0]
    k = -(-n // 3)
    norm, _ = core.normalize_log_weights(log_w, active)
    n_active = jnp.maximum(jnp.sum(active), 1).astype(jnp.float32)
    # Below the mean weight 1 / n (with a margin: equal weights are not "below").
    low = active & (norm < -jnp.log(n_active) - 1e-5)
    high = active & ~low
    rank = jnp.cumsum(low) - 1
    chosen = low & (rank % 3 == 0)
    (sel,) = jnp.nonzero(chosen, size=k, fill_value=n)
    n_high = jnp.sum(high)
    (high_idx,) = jnp.nonzero(high, size=n, fill_value=0)
    u = _random.uniform(key, (k, 2))
    pick = jnp.minimum(jnp.floor(u[:, 0] * n_high).astype(jnp.int32), jnp.maximum(n_high - 1, 0))
    x_low = particles.at[sel].get(mode="fill", fill_value=0.0)
    x_high = particles[high_idx[pick]]
    a = jnp.asarray(crossover_alpha, jnp.float32)
    mutate = (u[:, 1] < mutation_probability)[:, None]
    d = x_high - x_low
    d = jnp.stack([d[:, 0], d[:, 1], wrap(d[:, 2])], -1)  # the shorter arc between the yaws
    new = jnp.where(mutate, x_high + a * d, x_low + (1.0 - a) * d)
    new = jnp.stack([new[:, 0], new[:, 1], wrap(new[:, 2])], -1)
    taken = sel < n
    ll_new = loglik(new, taken)
    new_log_w = prior_log_w.at[sel].get(mode="fill", fill_value=-jnp.inf) + ll_new
    particles = particles.at[sel].set(new, mode="drop")
    log_w = log_w.at[sel].set(new_log_w, mode="drop")
    return particles, log_w, chosen
