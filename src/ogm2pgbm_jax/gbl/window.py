"""The sliding window of the graph-based localizer: its Levenberg-Marquardt solve (scan,
odometry and prior factors) and the local map of its older scans."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from .. import se2
from ..maps.field import Field
from ..optim.lm import levenberg_marquardt
from .config import GBLKernel, GBLParams
from .residuals import _local_residual, _move, _odom_residual, _scan_residual


class Window(NamedTuple):
    """Closures over the (traced) map and numbers: ``solve(win_pose, win_pts, win_valid, win_odom, slot_ok,
    prior, prior_sigma=None, want_cov=False, local=None)`` and ``local_map(poses, pts, use,
    center)``."""

    solve: Any
    local_map: Any


def build_window(maps: Any, k: GBLKernel, p: GBLParams) -> Window:
    """The window's solver and local map on ``maps`` (a :class:`~.matching.GBLMaps`; called
    while tracing, so the map and the numbers ``p`` are traced)."""
    field, mode = maps.field, k.mode
    K = k.window
    prior_sigma_default = p.prior_sigma

    def solve(win_pose, win_pts, win_valid, win_odom, slot_ok, prior, prior_sigma=None,
              want_cov=False, local=None):
        prior_sigma = prior_sigma_default if prior_sigma is None else prior_sigma
        use = win_valid & slot_ok[:, None]
        meas = se2.between(win_odom[:-1], win_odom[1:])
        pair_ok = slot_ok[:-1] & slot_ok[1:]
        first = jnp.argmax(slot_ok)     # the oldest valid slot

        def scan_part(poses):
            r = _scan_residual(field, mode, poses, win_pts, use, p)         # (K, P)
            if local is None:
                return r
            return r.at[-1].set(_local_residual(field, local, poses[-1], win_pts[-1], use[-1], p))

        def other_part(x):
            poses = x.reshape(K, 3)
            r_odo = jnp.where(pair_ok[:, None], _odom_residual(poses[:-1], poses[1:], meas, p, k.yaw_per_m), 0.0)
            d = poses[first] - prior
            r_prior = jnp.concatenate([d[:2], jnp.sin(d[2:])]) / prior_sigma
            # Empty slots are pinned where they are (keeps the normal equations regular).
            r_pin = jnp.where(slot_ok[:, None], 0.0, (poses - win_pose) * 1e3).reshape(-1)
            return jnp.concatenate([r_odo.reshape(-1), r_prior, r_pin])

        def residuals(x):
            return jnp.concatenate([scan_part(x.reshape(K, 3)).reshape(-1), other_part(x)])

        def normal_equations(x, r, w):
            # A node's scan residuals depend on its own pose only: K blocks of (P, 3) by
            # forward mode on 3 tangents each give a block-diagonal J^T W J; the few
            # odometry / prior rows are dense.
            poses = x.reshape(K, 3)
            n = win_pts.shape[1]
            one = lambda q, pts, v: _scan_residual(field, mode, q[None], pts[None], v[None], p)[0]
            blocks = jax.vmap(jax.jacfwd(one))(poses, win_pts, use)             # (K, P, 3)
            if local is not None:
                last = jax.jacfwd(lambda q: _local_residual(field, local, q, win_pts[-1],
                                                            use[-1], p))(poses[-1])
                blocks = blocks.at[-1].set(last)
            ws = w[:K * n].reshape(K, n)
            rs = r[:K * n].reshape(K, n)
            hb = jnp.einsum("kpi,kp,kpj->kij", blocks, ws, blocks)              # (K, 3, 3)
            gb = jnp.einsum("kpi,kp,kp->ki", blocks, ws, rs)                    # (K, 3)
            eye = jnp.eye(K, dtype=hb.dtype)
            H = (hb[:, :, None, :] * eye[:, None, :, None]).reshape(3 * K, 3 * K)
            Jo = jax.jacfwd(other_part)(x)
            wo = w[K * n:]
            H = H + (Jo * wo[:, None]).T @ Jo
            g = gb.reshape(-1) + (Jo * wo[:, None]).T @ r[K * n:]
            return H, g

        # The robust loss is for the scan points (clutter, people); the odometry and prior
        # factors stay quadratic unless ``robust_odometry`` (a huge scale keeps r^2 / 2).
        n_scan = K * win_pts.shape[1]
        n_other = other_part(win_pose.reshape(-1)).shape[0]
        if k.robust_odometry:
            scale = jnp.asarray(p.loss_scale, jnp.float32)
        else:
            scale = jnp.concatenate([jnp.full(n_scan, p.loss_scale, jnp.float32),
                                     jnp.full(n_other, 1e6, jnp.float32)])
        out = levenberg_marquardt(residuals, win_pose.reshape(-1), loss=k.loss,
                                  scale=scale, max_iterations=k.lm_iterations,
                                  tol=p.lm_tol, normal_equations=normal_equations,
                                  return_hessian=want_cov)
        if not want_cov:
            x, info = out
            return x.reshape(K, 3), info
        # Laplace approximation: the newest node's block of (J^T W J)^-1 at the last
        # linearisation (whitened residuals, so this is a covariance in m^2 / rad^2).
        x, info, H = out
        cov = jnp.linalg.inv(H + 1e-6 * jnp.eye(3 * K, dtype=H.dtype))[-3:, -3:]
        return x.reshape(K, 3), info, 0.5 * (cov + cov.T)

    L = k.local_map_cells
    lres = field.resolution
    taps = p.local_map_taps

    def local_map(poses, pts, use, center):
        """A probability grid of ``L x L`` cells around ``center`` from the hits of the
        window's older nodes (``poses`` (K, 3), ``pts`` (K, P, 2), ``use`` (K, P)): each hit
        adds a Gaussian bump of ``local_map_blur`` cells, capped at ``local_map_p``."""
        xy = _move(poses, pts)                                                # (K, P, 2)
        o = jnp.floor((center[:2] - maps.local_half - field.origin[:2]) / lres) * lres + \
            field.origin[:2]
        ij = jnp.floor((xy - o) / lres).astype(jnp.int32)
        inside = use & (ij >= 0).all(-1) & (ij < L).all(-1)
        flat = jnp.sort(jnp.where(inside, ij[..., 1] * L + ij[..., 0], L * L), axis=-1)
        # Each node counts once per cell (its first point there), so a cell's count is the
        # number of window nodes that saw it: static clutter is seen by many, a person
        # walking along leaves a streak of cells seen by one or two -- kept out, or the
        # window would slide with them.
        first = jnp.concatenate([jnp.ones_like(flat[:, :1], bool), flat[:, 1:] != flat[:, :-1]], 1)
        count = jnp.zeros(L * L + 1, jnp.float32).at[flat.reshape(-1)].add(
            first.reshape(-1).astype(jnp.float32))[:-1].reshape(L, L)
        hits = (count >= p.local_map_min_nodes).astype(jnp.float32)
        pad = jnp.pad(hits, 2)
        g = sum(taps[i] * pad[i:i + L, :] for i in range(5))
        g = sum(taps[i] * g[:, i:i + L] for i in range(5))
        vals = p.local_map_p * jnp.minimum(g, 1.0)
        return Field(vals, jnp.concatenate([o, jnp.zeros(1, jnp.float32)]), field.resolution,
                     jnp.float32(0.0))

    return Window(solve, local_map)
