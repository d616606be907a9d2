"""Differentiable alignment of points or maps to a target occupancy grid.

The loss of a transform ``T = (x, y, yaw, log s)`` of source points ``p_i`` (metres, source
frame) is the weighted mean of a robust function of the target field at the transformed
points: ``L(T) = sum_i w_i rho(f(s R p_i + t)) / sum_i w_i`` with ``f`` the bilinearly
interpolated distance field of the target map (:mod:`~ogm2pgbm_jax.maps.field`).  Everything
is JAX, so ``L`` is differentiable with respect to the transform, the points and the target's
origin and resolution.

:func:`align_points` minimises it from many initial guesses at once (``vmap`` over starts,
``lax.scan`` over steps) with any optax optimizer, then refines the best start with
Levenberg-Marquardt on the same robust loss (iteratively reweighted Gauss-Newton, the
second optimizer).  :func:`align_maps` aligns the obstacles of one OGM (e.g. a SLAM-built map
of the real building) to another (the BIM map), from a grid of guesses over the search
range, and computes the **Scan-vs-BIM deviation map**: source obstacles the target does not
explain, and target walls the source does not show.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Callable

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from .. import se2
from ..errors import ParameterError
from ..maps.grid import OccupancyGrid, grid_to_world
from ..optim.lm import levenberg_marquardt
from ..optim.robust import ROBUST, robust_cost
from ..maps.field import Field, distance_target, sample

LOSSES = ROBUST


def robust(d: jax.Array, kind: str, c: float | jax.Array) -> jax.Array:
    """Robust penalty of residuals ``d`` with scale ``c`` (metres)."""
    if kind not in LOSSES:
        raise ParameterError(f"unknown loss {kind!r}; expected one of {LOSSES}")
    return robust_cost(d, kind, c)


def transform(params: jax.Array, points: jax.Array) -> jax.Array:
    """``s R p + t`` for params ``(x, y, yaw, log_s)`` and points (N, 2)."""
    s = jnp.exp(params[3])
    c, sn = jnp.cos(params[2]), jnp.sin(params[2])
    px, py = points[:, 0], points[:, 1]
    return jnp.stack([params[0] + s * (c * px - sn * py), params[1] + s * (sn * px + c * py)], -1)


def points_loss(params: jax.Array, points: jax.Array, weights: jax.Array, field: Field,
                loss: str = "cauchy", loss_scale: float | jax.Array = 0.2) -> jax.Array:
    """Robust alignment loss of ``points`` (N, 2) under ``params`` (4,) against ``field``.

    Differentiable in ``params``, ``points``, ``weights`` and every leaf of ``field``
    (values, origin, resolution)."""
    d = sample(field, transform(params, points))
    return jnp.sum(weights * robust(d, loss, loss_scale)) / jnp.maximum(jnp.sum(weights), 1e-12)


# --------------------------------------------------------------------------------------
# optimizers
# --------------------------------------------------------------------------------------
def _is_optax(opt: Any) -> bool:
    return callable(getattr(opt, "init", None)) and callable(getattr(opt, "update", None))


_FIRST_ORDER_CACHE: dict[tuple, Callable] = {}


def _first_order(optimizer: Any, steps: int, loss: str, with_scale: bool) -> Callable:
    """Jitted multi-start descent: (starts (K, 4), points, weights, field, c) ->
    (finals (K, 4), final losses (K,), history (steps, K))."""
    key = (id(optimizer), steps, loss, with_scale)
    if key in _FIRST_ORDER_CACHE:
        return _FIRST_ORDER_CACHE[key][1]
    mask = jnp.array([1.0, 1.0, 1.0, 1.0 if with_scale else 0.0])

    def one(start, points, weights, field, c):
        grad_fn = jax.value_and_grad(points_loss)

        def step(carry, _):
            params, state = carry
            value, g = grad_fn(params, points, weights, field, loss, c)
            updates, state = optimizer.update(g * mask, state, params)
            return (params + updates * mask, state), value

        (params, _), history = jax.lax.scan(step, (start, optimizer.init(start)), None, steps)
        return params, points_loss(params, points, weights, field, loss, c), history

    fn = jax.jit(jax.vmap(one, in_axes=(0, None, None, None, None), out_axes=(0, 0, 1)))
    # Keep the optimizer alive with its function, so id() stays unique while cached.
    _FIRST_ORDER_CACHE[key] = (optimizer, fn)
    return fn


@functools.partial(jax.jit, static_argnames=("loss", "with_scale", "iterations"))
def _lm(params0, points, weights, field, c, loss, with_scale, iterations):
    """Levenberg-Marquardt refinement of one transform with the graph-based localizer's
    solver (:func:`~ogm2pgbm_jax.optim.lm.levenberg_marquardt`) on per-point residuals
    ``sqrt(w_i / mean w) * f(T p_i)`` (exactly the alignment loss for equal weights; the scale
    stays fixed unless ``with_scale``)."""
    sw = jnp.sqrt(weights / jnp.maximum(jnp.mean(weights), 1e-12))
    fixed = params0[3]

    def residuals(x):
        p = jnp.concatenate([x[:3], (x[3:] if with_scale else fixed[None])])
        return sw * sample(field, transform(p, points))

    x0 = params0 if with_scale else params0[:3]
    x, info = levenberg_marquardt(residuals, x0, loss=loss, scale=c, max_iterations=iterations,
                                  tol=1e-7)
    p = jnp.concatenate([x[:3], (x[3:] if with_scale else fixed[None])])
    return p, info.cost, info


# --------------------------------------------------------------------------------------
# align_points
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AlignResult:
    """What an alignment found.

    Attributes:
        pose: (3,) the transform (x, y, yaw) taking source coordinates into the target frame.
        scale: its scale (1 unless estimated).
        loss: final loss of the best start.
        history: (steps, K) loss of every start at every first-order step.
        lm_history: robust cost before and after each Levenberg-Marquardt stage.
        starts, finals: (K, 4) initial and final params ``(x, y, yaw, log s)`` of every start.
        final_losses: (K,) loss of every start after the first-order stage.
        best: index of the start that was refined.
    """

    pose: np.ndarray
    scale: float
    loss: float
    history: np.ndarray
    lm_history: np.ndarray
    starts: np.ndarray
    finals: np.ndarray
    final_losses: np.ndarray
    best: int


def _as_points(points: Any, where: str) -> np.ndarray:
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ParameterError(f"{where}: points must have shape (N, 2), got {p.shape}")
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) == 0:
        raise ParameterError(f"{where}: empty source (no finite point to align)")
    return p


def _starts(init: Any, with_scale: bool) -> np.ndarray:
    s = np.atleast_2d(np.asarray(init, np.float64))
    if s.shape[1] == 3:
        s = np.c_[s, np.zeros(len(s))]
    if s.ndim != 2 or s.shape[1] != 4 or not np.isfinite(s).all():
        raise ParameterError(f"init must be finite (3,), (K, 3) or (K, 4) transforms, got {s.shape}")
    if not with_scale:
        s[:, 3] = 0.0
    return s


@functools.lru_cache(maxsize=8)
def _default_optimizer(steps: int) -> Any:
    """Adam, 0.05, cosine-decayed to 1/50 over ``steps`` (one object per step count, so the
    compiled descent is reused)."""
    import optax

    return optax.adam(optax.cosine_decay_schedule(0.05, max(steps, 1), alpha=0.02))


def align_points(
    points: Any,
    target: OccupancyGrid | Field,
    init: Any = (0.0, 0.0, 0.0),
    *,
    optimizer: Any = None,
    steps: int = 200,
    loss: str = "cauchy",
    loss_scale: float = 0.2,
    with_scale: bool = False,
    refine: bool = True,
    lm_iterations: int = 30,
    refine_scale: float | None = None,
    weights: Any = None,
    max_dist: float = 2.0,
) -> AlignResult:
    """Align source points (N, 2) to a target map (or a :class:`Field`).

    Args:
        points: source points, metres, in the source frame.
        target: the target OGM (its distance field clamped at ``max_dist`` is used) or a
            ready :class:`Field`.
        init: one (3,) / (4,) guess or (K, 3) / (K, 4) guesses, optimised together.
        optimizer: an optax transformation (default: Adam, 0.05, cosine decay over
            ``steps``), or ``"lm"`` for Levenberg-Marquardt only.
        steps: first-order steps.
        loss, loss_scale: robust function (``l2``, ``huber``, ``cauchy``, ``geman_mcclure``)
            and its scale in metres.
        with_scale: also estimate a scale factor.
        refine: polish the best start with Levenberg-Marquardt, first at ``loss_scale``,
            then at ``refine_scale`` (default a quarter of it); ``lm_history`` holds both.
        weights: optional (N,) point weights.
    """
    import optax

    if loss not in LOSSES:
        raise ParameterError(f"unknown loss {loss!r}; expected one of {LOSSES}")
    if not loss_scale > 0:
        raise ParameterError(f"loss_scale must be > 0 m, got {loss_scale!r}")
    if not isinstance(steps, int) or steps < 0:
        raise ParameterError(f"steps must be an integer >= 0, got {steps!r}")
    lm_only = isinstance(optimizer, str) and optimizer == "lm"
    if optimizer is None:
        optimizer = _default_optimizer(steps)
    elif not lm_only and not _is_optax(optimizer):
        raise ParameterError(
            "optimizer must be an optax GradientTransformation (e.g. optax.adam(0.05)) or 'lm', "
            f"got {type(optimizer).__name__}"
        )
    pts = _as_points(points, "align_points")
    w = np.ones(len(pts)) if weights is None else np.asarray(weights, np.float64).reshape(-1)
    if w.shape[0] != pts.shape[0] and weights is not None:
        raise ParameterError(f"weights must have one entry per point ({len(pts)}), got {w.shape}")
    field = target if isinstance(target, Field) else distance_target(target, max_dist)
    starts = _starts(init, with_scale)
    pts_j = jnp.asarray(pts, jnp.float32)
    w_j = jnp.asarray(w[: len(pts)], jnp.float32)
    c = jnp.float32(loss_scale)
    if lm_only or steps == 0:
        finals = jnp.asarray(starts, jnp.float32)
        final_losses = jax.vmap(points_loss, in_axes=(0, None, None, None, None, None))(
            finals, pts_j, w_j, field, loss, c)
        history = np.zeros((0, len(starts)))
    else:
        fn = _first_order(optimizer, steps, loss, with_scale)
        finals, final_losses, history = fn(jnp.asarray(starts, jnp.float32), pts_j, w_j, field, c)
        history = np.asarray(history)
    final_losses = np.asarray(final_losses)
    best = int(np.nanargmin(final_losses))
    params = finals[best]
    lm_hist = np.zeros(0)
    loss_value = float(final_losses[best])
    if refine or lm_only:
        # Coarse to fine: the first-order scale, then a tight one (outliers such as furniture
        # near walls stop pulling once the fit is close).
        hists = []
        for scale in (loss_scale, refine_scale or loss_scale / 4):
            params, cur, info = _lm(params, pts_j, w_j, field, jnp.float32(scale), loss,
                                    bool(with_scale), max(1, lm_iterations))
            hists.append([float(info.initial_cost), float(cur)])
        # The LM cost is a sum over points; report the alignment loss (a mean) itself.
        loss_value = float(points_loss(params, pts_j, w_j, field, loss, jnp.float32(scale)))
        lm_hist = np.asarray(hists, np.float64).ravel()
    params = np.asarray(params, np.float64)
    return AlignResult(
        pose=np.array([params[0], params[1], float(se2.wrap_angle(params[2]))]),
        scale=float(np.exp(params[3])),
        loss=loss_value,
        history=history,
        lm_history=lm_hist,
        starts=starts,
        finals=np.asarray(finals, np.float64),
        final_losses=final_losses,
        best=best,
    )


# --------------------------------------------------------------------------------------
# align_maps and the deviation map
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DeviationMap:
    """Scan-vs-BIM deviations on the target grid.

    Attributes:
        data: (H, W) int8: 0 = agreement or nothing, 1 = a source obstacle the target does not
            explain (farther than ``tol`` from every target obstacle: furniture, clutter, as-built
            changes), 2 = a target wall face the source does not show within ``tol``.
        target: the target grid (for its frame).
        tol: metres.
    """

    data: np.ndarray
    target: OccupancyGrid
    tol: float

    @property
    def unexplained(self) -> np.ndarray:
        return self.data == 1

    @property
    def unseen(self) -> np.ndarray:
        return self.data == 2

    def counts(self) -> dict[str, int]:
        return {"unexplained": int(self.unexplained.sum()), "unseen": int(self.unseen.sum())}


def occupied_points(grid: OccupancyGrid) -> np.ndarray:
    """(N, 2) map-frame centres of the occupied cells."""
    rows, cols = np.nonzero(grid.occupied)
    return grid.cell_centers(rows, cols)


def face_points(grid: OccupancyGrid) -> np.ndarray:
    """(N, 2) map-frame centres of the occupied cells next to a free cell (8-neighbourhood):
    the obstacle surfaces a scan or a SLAM map actually shows.  Aligning these, not every
    occupied cell, keeps furniture standing against a wall from pulling the wall (the cells of
    the merged blob near the wall would otherwise sit at a distance of about one cell from the
    target wall and drag the fit by a few centimetres)."""
    free = cv2.dilate(grid.free.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    rows, cols = np.nonzero(grid.occupied & free)
    return grid.cell_centers(rows, cols)


SOURCE_POINTS = ("faces", "occupied")


def _similarity(pose: np.ndarray, scale: float, xy: np.ndarray) -> np.ndarray:
    """``s R p + t`` of map-frame points (N, 2)."""
    c, s_ = math.cos(pose[2]), math.sin(pose[2])
    return np.stack([pose[0] + scale * (c * xy[:, 0] - s_ * xy[:, 1]),
                     pose[1] + scale * (s_ * xy[:, 0] + c * xy[:, 1])], -1)


def deviation_map(source: OccupancyGrid, target: OccupancyGrid, pose: Any, scale: float = 1.0,
                  tol: float = 0.1) -> DeviationMap:
    """Compare the obstacles of ``source`` moved by ``(pose, scale)`` with ``target``."""
    from ..maps.distance import distance_field

    pose = np.asarray(pose, np.float64).reshape(3)
    # Resample the source onto the target grid: each target cell centre, taken back into
    # the source frame by the inverse similarity, reads the source cell it falls in.
    rows, cols = np.mgrid[0:target.height, 0:target.width]
    centres = target.cell_centers(rows.ravel(), cols.ravel())
    c, s_ = math.cos(pose[2]), math.sin(pose[2])
    rel = (centres - np.asarray(pose[:2])) / scale
    back = np.stack([c * rel[:, 0] + s_ * rel[:, 1], -s_ * rel[:, 0] + c * rel[:, 1]], -1)
    sr, sc = source.world_to_cell(back)
    inside = (sr >= 0) & (sr < source.height) & (sc >= 0) & (sc < source.width)
    src = np.zeros(target.height * target.width, bool)
    src[inside] = source.occupied[sr[inside], sc[inside]]
    src = src.reshape(target.shape)
    # ... and every source obstacle cell, sub-sampled at half the target's cell size, is
    # splatted forward into the target cells it covers: a thin surface (a scan-built wall, a
    # table leg) on a lattice rotated against the target's would otherwise fall between the
    # target cell centres in places.
    k = max(1, int(math.ceil(2.0 * source.resolution * scale / target.resolution)))
    orow, ocol = np.nonzero(source.occupied)
    if len(orow):
        sub = (np.arange(k) + 0.5) / k
        du, dv = np.meshgrid(sub, sub)
        uv = np.stack([ocol[:, None] + du.ravel()[None], orow[:, None] + dv.ravel()[None]], -1)
        xy = grid_to_world(uv.reshape(-1, 2), np.asarray(source.origin), source.resolution)
        fr, fc = target.world_to_cell(_similarity(pose, scale, xy))
        ok = (fr >= 0) & (fr < target.height) & (fc >= 0) & (fc < target.width)
        src[fr[ok], fc[ok]] = True
    dist_target = distance_field(target)
    unexplained = src & (dist_target > tol)
    faces = target.occupied & (cv2.dilate(target.free.astype(np.uint8), np.ones((3, 3))) > 0)
    src_grid = OccupancyGrid(np.where(src, 100, 0).astype(np.int8), target.resolution,
                             target.origin)
    dist_src = distance_field(src_grid) if src.any() else np.full(target.shape, np.inf)
    unseen = faces & (dist_src > tol)
    data = np.zeros(target.shape, np.int8)
    data[unseen] = 2
    data[unexplained] = 1
    return DeviationMap(data, target, tol)


@dataclass(frozen=True)
class MapAlignment:
    """:func:`align_maps`' answer: the :class:`AlignResult` and the deviation map."""

    result: AlignResult
    deviation: DeviationMap

    @property
    def pose(self) -> np.ndarray:
        return self.result.pose

    @property
    def scale(self) -> float:
        return self.result.scale


def start_grid(init: Any, num_starts: int, search_xy: float, search_yaw_deg: float) -> np.ndarray:
    """At most ``num_starts`` guesses around ``init``: a g x g grid of offsets over
    +-``search_xy`` metres times n yaws over +-``search_yaw_deg`` (the guess itself is one)."""
    if not isinstance(num_starts, int) or num_starts < 1:
        raise ParameterError(f"num_starts must be an integer >= 1, got {num_starts!r}")
    n_yaw = 1 if search_yaw_deg <= 0 or num_starts < 3 else min(7, num_starts)
    g = max(1, int(math.isqrt(num_starts // n_yaw)))
    if search_xy <= 0:
        g = 1
    # Odd counts keep the guess itself among the starts.
    g -= (g % 2 == 0) * (g > 1)
    n_yaw -= (n_yaw % 2 == 0) * (n_yaw > 1)
    xy = np.linspace(-search_xy, search_xy, g) if g > 1 else np.zeros(1)
    yaw = np.radians(np.linspace(-search_yaw_deg, search_yaw_deg, n_yaw)) if n_yaw > 1 else np.zeros(1)
    gx, gy, gyaw = np.meshgrid(xy, xy, yaw, indexing="ij")
    offsets = np.c_[gx.ravel(), gy.ravel(), gyaw.ravel()]
    base = np.asarray(init, np.float64).reshape(3)
    # Offsets are applied in the target frame: guess = offset * init.
    return se2.compose(offsets, base[None])


def align_maps(
    source: OccupancyGrid,
    target: OccupancyGrid,
    init: Any = (0.0, 0.0, 0.0),
    *,
    optimizer: Any = None,
    num_starts: int = 63,
    search_xy: float = 2.0,
    search_yaw_deg: float = 30.0,
    steps: int = 120,
    loss: str = "cauchy",
    loss_scale: float = 0.2,
    with_scale: bool = False,
    max_points: int = 6000,
    allow_resample: bool = False,
    deviation_tol: float = 0.1,
    max_dist: float = 2.0,
    source_points: str = "faces",
) -> MapAlignment:
    """Align the obstacles of ``source`` to ``target``; return the transform taking source
    map coordinates into the target map frame, and the deviation map.

    The maps must share a resolution unless ``allow_resample`` (the source obstacles are then
    compared on the target's grid).  ``num_starts`` guesses (at most; see :func:`start_grid`)
    are optimised in one vmapped call, the best is refined by Levenberg-Marquardt.

    ``source_points``: which source cells are aligned: ``faces`` (occupied cells next to free
    space, :func:`face_points`; the occupied cells when there is none) or ``occupied`` (every
    occupied cell).  Both are evenly subsampled to at most ``max_points``.
    """
    if not isinstance(source, OccupancyGrid) or not isinstance(target, OccupancyGrid):
        raise ParameterError("align_maps: source and target must be OccupancyGrid maps")
    if not math.isclose(source.resolution, target.resolution, rel_tol=1e-9) and not allow_resample:
        raise ParameterError(
            f"align_maps: source resolution {source.resolution:g} m differs from target "
            f"{target.resolution:g} m; pass allow_resample=True to compare them on the target grid"
        )
    if source_points not in SOURCE_POINTS:
        raise ParameterError(f"align_maps: source_points must be one of {SOURCE_POINTS}, "
                             f"got {source_points!r}")
    pts = occupied_points(source)
    if len(pts) == 0:
        raise ParameterError("align_maps: empty source (the source map has no occupied cell)")
    if source_points == "faces":
        faces = face_points(source)
        pts = faces if len(faces) else pts
    if len(pts) > max_points:   # an even, deterministic subsample
        pts = pts[np.linspace(0, len(pts) - 1, max_points).round().astype(int)]
    starts = start_grid(init, num_starts, search_xy, search_yaw_deg)
    res = align_points(pts, target, starts, optimizer=optimizer, steps=steps, loss=loss,
                       loss_scale=loss_scale, with_scale=with_scale, max_dist=max_dist)
    dev = deviation_map(source, target, res.pose, res.scale, deviation_tol)
    return MapAlignment(res, dev)
