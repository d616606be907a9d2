"""Levenberg-Marquardt for small dense robust least-squares problems, in JAX.

Minimises ``sum_i rho(r_i(x))`` for a residual function ``r(x, *args) -> (M,)`` of a parameter
vector ``x (N,)`` with a robust ``rho`` (``l2``, ``huber``, ``cauchy``, ``geman_mcclure``; scale ``c``; see :mod:`ogm2pgbm_jax.optim.robust`) by
iteratively reweighted Gauss-Newton with Levenberg-Marquardt damping:

    (J^T W J + lambda diag(J^T W J)) dx = -J^T W r,   W = diag(rho'(r) / r),

accepting a step only when the robust cost falls (then ``lambda /= 3``, else ``lambda *= 10``,
both through ``jnp.where``: no Python branch).  Iterations run in a ``lax.while_loop`` until the
relative cost change and the step are below ``tol`` or ``max_iterations`` is reached.
Jacobians come from ``jax.jacfwd`` unless a ``jacobian(x, *args) -> (M, N)`` is given.  The
solver is a pure function of arrays: ``vmap`` it over many problems, ``jit`` it once.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from .robust import ROBUST, robust_cost, robust_weight


class LMInfo(NamedTuple):
    """cost: final robust cost; iterations: iterations run; converged: the tolerance test
    passed (not only the iteration limit); initial_cost: cost at ``x0``."""

    cost: jax.Array
    iterations: jax.Array
    converged: jax.Array
    initial_cost: jax.Array


def levenberg_marquardt(
    residual_fn: Callable[..., jax.Array],
    x0: jax.Array,
    *args: Any,
    loss: str = "l2",
    scale: Any = 1.0,
    max_iterations: int = 30,
    tol: float = 1e-8,
    lam0: float = 1e-3,
    jacobian: Callable[..., jax.Array] | None = None,
    normal_equations: Callable[..., tuple[jax.Array, jax.Array]] | None = None,
    return_hessian: bool = False,
) -> tuple[jax.Array, LMInfo]:
    """Solve ``min_x sum rho(residual_fn(x, *args))``; returns ``(x, LMInfo)``.

    ``normal_equations(x, r, w, *args) -> (J^T W J, J^T W r)`` may replace the dense
    Jacobian for structured problems (block-sparse Jacobians assemble H block by block).
    With ``return_hessian`` the result is ``(x, LMInfo, H)``: ``J^T W J`` of the last
    linearisation (zeros when no iteration ran), e.g. for a Laplace covariance."""
    if loss not in ROBUST:
        raise ValueError(f"unknown robust loss {loss!r}; expected one of {ROBUST}")
    jac = jacobian or jax.jacfwd(residual_fn)

    def cost_of(r):
        return jnp.sum(robust_cost(r, loss, scale))

    r0 = residual_fn(x0, *args)
    c0 = cost_of(r0)
    n = x0.shape[0]

    def cond(state):
        it, done = state[3], state[4]
        return (it < max_iterations) & ~done

    def body(state):
        # The residuals of the current iterate are carried over (one evaluation per step).
        x, lam, cur, it, _, r, _ = state
        w = robust_weight(r, loss, scale)
        if normal_equations is not None:
            H, g = normal_equations(x, r, w, *args)
        else:
            J = jac(x, *args)
            Jw = J * w[:, None]
            H = Jw.T @ J
            g = Jw.T @ r
        D = jnp.diag(jnp.maximum(jnp.diag(H), 1e-12))
        dx = -jnp.linalg.solve(H + lam * D, g)
        cand = x + dx
        r_cand = residual_fn(cand, *args)
        new = cost_of(r_cand)
        better = new < cur
        x_next = jnp.where(better, cand, x)
        r_next = jnp.where(better, r_cand, r)
        small_step = jnp.linalg.norm(dx) <= tol * (jnp.linalg.norm(x) + tol)
        small_change = better & (cur - new <= tol * jnp.maximum(cur, 1e-30))
        flat = jnp.linalg.norm(g, ord=jnp.inf) <= 1e-14
        done = small_step | small_change | flat
        lam = jnp.clip(jnp.where(better, lam / 3.0, lam * 10.0), 1e-12, 1e12)
        return x_next, lam, jnp.where(better, new, cur), it + 1, done, r_next, H

    init = (x0, jnp.asarray(lam0, x0.dtype), c0, jnp.asarray(0), jnp.asarray(False), r0,
            jnp.zeros((n, n), x0.dtype))
    x, _, c, it, done, _, H = jax.lax.while_loop(cond, body, init)
    if return_hessian:
        return x, LMInfo(c, it, done, c0), H
    return x, LMInfo(c, it, done, c0)
