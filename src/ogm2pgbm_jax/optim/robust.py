"""Robust penalties for least squares, shared by the alignment and the graph-based localizer.

``robust_cost(r, kind, c)`` is the per-residual cost (``l2``: ``r^2 / 2``; ``huber``, ``cauchy``,
``geman_mcclure`` with scale ``c``, each equal to ``r^2 / 2`` near zero) and
``robust_weight(r, kind, c) = rho'(r) / r`` its weight in iteratively reweighted least squares.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

ROBUST = ("l2", "huber", "cauchy", "geman_mcclure")


def _check(kind: str) -> None:
    if kind not in ROBUST:
        raise ValueError(f"unknown robust loss {kind!r}; expected one of {ROBUST}")


def robust_cost(r: jax.Array, kind: str, c: Any) -> jax.Array:
    _check(kind)
    if kind == "l2":
        return 0.5 * r * r
    if kind == "huber":
        a = jnp.abs(r)
        return jnp.where(a <= c, 0.5 * r * r, c * (a - 0.5 * c))
    if kind == "cauchy":
        return 0.5 * c * c * jnp.log1p((r / c) ** 2)
    return 0.5 * r * r / (1.0 + (r / c) ** 2)


def robust_weight(r: jax.Array, kind: str, c: Any) -> jax.Array:
    _check(kind)
    if kind == "l2":
        return jnp.ones_like(r)
    if kind == "huber":
        return jnp.minimum(1.0, c / jnp.maximum(jnp.abs(r), 1e-30))
    if kind == "cauchy":
        return 1.0 / (1.0 + (r / c) ** 2)
    return 1.0 / (1.0 + (r / c) ** 2) ** 2
