"""Laser sensor models of AMCL (nav2_amcl's ``laser/`` models), one particle x all used
beams, vmapped over particles.

A scan enters as the ranges of the *used* beams (AMCL subsamples a scan of ``n`` beams with
the integer step ``max((n - 1) // (max_beams - 1), 1)``: :func:`beam_indices`) after
:func:`prepare_scan`:

* the range limits are nav2's: ``range_max = min(lidar.range_max, laser_max_range)`` when
  ``laser_max_range > 0``, ``range_min = max(lidar.range_min, laser_min_range)`` when
  ``laser_min_range > 0``;
* NaN, +-inf and ranges ``<= range_min`` (zero ranges included) carry no information and
  are ignored by every model (nav2 ignores them in the likelihood-field models; its beam
  model would add ``z_max`` for a zero range and is poisoned by a NaN);
* ranges ``>= range_max`` are max-range readings: skipped by the likelihood-field models,
  ``z_max`` in the beam model.

Each beam of a particle gets a probability ``pz`` in [0, 1]:

* ``likelihood_field``: the beam endpoint (laser pose = particle o ``T_base_laser``) falls
  in a cell at distance ``d`` from the nearest obstacle (clamped at
  ``laser_likelihood_max_dist``; an endpoint off the map counts as that maximum),
  ``pz = z_hit exp(-d^2 / (2 sigma_hit^2)) + z_rand / range_max``;
* ``beam``: with the expected range ``r*`` cast in the map (:func:`~ogm2pgbm_jax.cast_rays`),
  ``pz = z_hit exp(-(r - r*)^2 / (2 sigma_hit^2)) + [r < r*] z_short lambda exp(-lambda r)
  + [r = range_max] z_max + [r < range_max] z_rand / range_max`` (nav2 leaves the Gaussian
  and the exponential unnormalised; so does this);
* ``likelihood_field_prob``: ``pz`` as in the likelihood field.

The particle's weight is multiplied by AMCL's ad-hoc ``1 + sum pz^3`` for the first two
models and by the true product ``prod pz`` for ``likelihood_field_prob``; the functions here
return the logarithm of that factor.  ``likelihood_field_prob`` can skip beams once the
filter has converged: a beam is kept when more than ``beam_skip_threshold`` of the particles
put its endpoint within ``beam_skip_distance`` of an obstacle, and all beams are used when
more than ``beam_skip_error_threshold`` of them would be skipped.  (nav2 counts skipped
beams over ``max_beams`` slots and multiplies by ``log 0`` for a skipped max-range beam in
that fall-back; here only valid beams are counted and used.)

Cells: an endpoint's cell is ``floor`` of its grid coordinates from the one transform
:func:`~ogm2pgbm_jax.world_to_grid` (map_server's convention: cell (0, 0) covers
``[0, res)^2`` from the origin, and the origin's yaw is honoured).  nav2 rounds instead,
which shifts its map by half a cell, and ignores the origin's yaw.

Speed: ``pz`` depends on the cell only, so the likelihood-field models gather from a
precomputed per-cell table (``pz^3`` or ``log pz``; :func:`field_table`) with
``.at[idx].get(mode="fill")`` - one affine transform, a floor and a gather per particle x
beam.  The table has one extra entry, at index ``H * W``, for endpoints off the map.  The
likelihood field is written per beam over all particles (see :func:`likelihood_field`);
the other two models per particle over all beams, vmapped.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ParameterError
from ..maps.distance import distance_field
from ..maps.grid import OccupancyGrid, world_to_grid
from ..sensors.raycast import RayCastMap, cast_rays, ray_cast_map
from . import _random
from ._math import sincos

LASER_MODELS = ("likelihood_field", "beam", "likelihood_field_prob")

# Distances are stored unclamped (the clamp laser_likelihood_max_dist is a traced
# parameter); a map without obstacles stores this.
_DIST_CAP = 1.0e4


class LaserMap(NamedTuple):
    """Device-side map data of the laser models (a pytree).

    Attributes:
        dist: (H, W) float32 metres from each cell centre to the nearest occupied cell
            centre (exact Euclidean, capped at 1e4 m).
        origin: (3,) map origin ``(x, y, yaw)``.
        resolution: () metres per cell.
        rcm: ray-casting map for the beam model, or None.
    """

    dist: jax.Array
    origin: jax.Array
    resolution: jax.Array
    rcm: RayCastMap | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.dist.shape)  # type: ignore[return-value]


class LaserParams(NamedTuple):
    """The laser model's numbers (nav2 names; traced, so sweeps never recompile)."""

    z_hit: Any = 0.5
    z_short: Any = 0.05
    z_max: Any = 0.05
    z_rand: Any = 0.5
    sigma_hit: Any = 0.2
    lambda_short: Any = 0.1
    laser_likelihood_max_dist: Any = 2.0
    beam_skip_distance: Any = 0.5
    beam_skip_threshold: Any = 0.3
    beam_skip_error_threshold: Any = 0.9


class Scan(NamedTuple):
    """The used beams of one scan, ready for the models (:func:`prepare_scan`).

    Attributes:
        ranges: (B,) float32 metres, clamped to ``range_max`` (0 where not valid).
        angles: (B,) float32 beam angles in the laser frame.
        valid: (B,) bool: the reading carries information (finite, > range_min).
        max_range: (B,) bool: valid and at or beyond ``range_max``.
        range_max: () metres (the effective limit).
    """

    ranges: jax.Array
    angles: jax.Array
    valid: jax.Array
    max_range: jax.Array
    range_max: jax.Array


def check_laser_model(model: str) -> str:
    if model not in LASER_MODELS:
        import difflib

        close = difflib.get_close_matches(str(model), LASER_MODELS, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ParameterError(
            f"unknown laser model {model!r}{hint} (expected one of {', '.join(LASER_MODELS)})"
        )
    return model


def beam_indices(num_beams: int, max_beams: int) -> np.ndarray:
    """Indices of the beams AMCL uses: every ``max((n - 1) // (max_beams - 1), 1)``-th from 0.

    (This may give one beam more than ``max_beams``, as in nav2: 1081 beams and
    ``max_beams = 60`` use 61.)
    """
    if num_beams < 1:
        raise ParameterError(f"a scan needs at least one beam, got {num_beams}")
    if max_beams < 2:
        raise ParameterError(f"max_beams must be at least 2, got {max_beams}")
    step = max((num_beams - 1) // (max_beams - 1), 1)
    return np.arange(0, num_beams, step)


def range_limits(lidar_range_min: Any, lidar_range_max: Any, laser_min_range: Any,
                 laser_max_range: Any) -> tuple[jax.Array, jax.Array]:
    """nav2's effective ``(range_min, range_max)`` from the scan's limits and the parameters."""
    rmax = jnp.where(laser_max_range > 0, jnp.minimum(lidar_range_max, laser_max_range),
                     lidar_range_max)
    rmin = jnp.where(laser_min_range > 0, jnp.maximum(lidar_range_min, laser_min_range),
                     lidar_range_min)
    return jnp.asarray(rmin, jnp.float32), jnp.asarray(rmax, jnp.float32)


def prepare_scan(ranges: Any, angles: Any, range_min: Any, range_max: Any) -> Scan:
    """Classify the used beams of a scan (see the module docstring)."""
    r = jnp.asarray(ranges, jnp.float32)
    range_max = jnp.asarray(range_max, jnp.float32)
    valid = jnp.isfinite(r) & (r > range_min)
    at_max = valid & (r >= range_max)
    r = jnp.where(valid, jnp.minimum(r, range_max), 0.0)
    return Scan(r, jnp.asarray(angles, jnp.float32), valid, at_max, range_max)


def laser_map(grid: OccupancyGrid, beam: bool = False, unknown: str = "stop") -> LaserMap:
    """Host-side precomputation: distance field (and the ray-casting map for ``beam``).

    ``unknown`` says whether unknown cells stop the beam model's rays (nav2's
    ``map_calc_range`` stops at unknown cells: ``"stop"``).
    """
    d = distance_field(grid, max_dist=_DIST_CAP)
    return LaserMap(
        dist=jnp.asarray(d, jnp.float32),
        origin=jnp.asarray(grid.origin, jnp.float32),
        resolution=jnp.asarray(grid.resolution, jnp.float32),
        rcm=ray_cast_map(grid, unknown) if beam else None,
    )


def _hit_pz(d: jax.Array, params: LaserParams, range_max: jax.Array) -> jax.Array:
    z_hit_denom = 2.0 * params.sigma_hit * params.sigma_hit
    return params.z_hit * jnp.exp(-(d * d) / z_hit_denom) + params.z_rand / range_max


def field_table(lmap: LaserMap, params: LaserParams, range_max: Any, kind: str) -> jax.Array:
    """Per-cell table of the likelihood-field models, flat (H * W + 1,), the last entry for
    endpoints off the map (at distance ``laser_likelihood_max_dist``).

    ``kind``: ``"cube"`` -> ``pz^3``; ``"log"`` -> ``log pz``; ``"near"`` -> 1.0 where the
    cell lies within ``beam_skip_distance`` of an obstacle (0 off the map).
    """
    # A separate computation (see _random.materialized): fused into the gathers, the table
    # would be evaluated per particle x beam.
    return _random.materialized(lambda: _field_table(lmap, params, range_max, kind),
                                jnp.asarray(params.laser_likelihood_max_dist) > 0)


def _field_table(lmap: LaserMap, params: LaserParams, range_max: Any, kind: str) -> jax.Array:
    max_dist = jnp.asarray(params.laser_likelihood_max_dist, jnp.float32)
    d = jnp.minimum(lmap.dist.reshape(-1), max_dist)
    if kind == "near":
        near = (d < params.beam_skip_distance).astype(jnp.float32)
        return jnp.concatenate([near, jnp.zeros((1,), jnp.float32)])
    d = jnp.concatenate([d, max_dist[None]])
    pz = _hit_pz(d, params, jnp.asarray(range_max, jnp.float32))
    if kind == "cube":
        return pz * pz * pz
    if kind == "log":
        return jnp.log(pz)
    raise ValueError(kind)


def laser_poses(particles: jax.Array, T_base_laser: Any) -> jax.Array:
    """(..., 3) laser poses in the map frame: particle o ``T_base_laser`` (the yaw is not
    wrapped: it only enters sines and cosines)."""
    tbl = jnp.asarray(T_base_laser, jnp.float32)
    s, c = sincos(particles[..., 2])
    return jnp.stack([particles[..., 0] + c * tbl[0] - s * tbl[1],
                      particles[..., 1] + s * tbl[0] + c * tbl[1], particles[..., 2] + tbl[2]], -1)


def beam_offsets(lmap: LaserMap, scan: Scan) -> jax.Array:
    """(2, B) beam endpoints in the laser frame, in cells: computed once per scan.

    Left to itself, XLA fuses this into the per-particle x beam loop and evaluates the
    cosines and sines there (2.5x slower); the conditional keeps it a separate computation
    (see :func:`~._random.materialized`; the scan is shared by all seeds of a run).
    """
    return _random.materialized(
        lambda: jnp.stack([scan.ranges * jnp.cos(scan.angles), scan.ranges * jnp.sin(scan.angles)])
        / lmap.resolution,
        scan.range_max > 0)


def endpoint_cells(lmap: LaserMap, laser_pose: jax.Array, scan: Scan,
                   offsets: jax.Array | None = None) -> jax.Array:
    """Flat cell index (B,) of every beam endpoint of one laser pose; ``H * W`` off the map.

    ``offsets``: :func:`beam_offsets` of the scan (computed here if None).
    """
    h, w = lmap.shape
    u, v, yaw = world_to_grid(laser_pose[:2], lmap.origin, lmap.resolution, laser_pose[2])
    if offsets is None:
        offsets = beam_offsets(lmap, scan)
    bx, by = offsets[0], offsets[1]
    s, c = sincos(yaw)
    fu = jnp.floor(u + c * bx - s * by)
    fv = jnp.floor(v + s * bx + c * by)
    inside = (fu >= 0) & (fu < w) & (fv >= 0) & (fv < h)
    return jnp.where(inside, fv * w + fu, h * w).astype(jnp.int32)


def _gather(table: jax.Array, idx: jax.Array) -> jax.Array:
    # idx is always within the table (off-map endpoints use its last entry).
    return table.at[idx].get(mode="fill", fill_value=0.0)


def likelihood_field(
    lmap: LaserMap, table: jax.Array, particles: jax.Array, scan: Scan, T_base_laser: Any
) -> jax.Array:
    """AMCL's likelihood field: ``log(1 + sum pz^3)`` over the valid, non-max beams.

    Args:
        lmap: the map.
        table: :func:`field_table` of kind ``"cube"``.
        particles: (N, 3) base poses in the map frame.
        scan: :func:`prepare_scan` of the used beams.
        T_base_laser: (3,) laser pose on the base.

    Returns:
        (N,) float32 log weight factors.

    The sum runs beam by beam over all particles (a loop of B steps on (N,) arrays)
    instead of as N x B gathers reduced over the beams: XLA on the CPU then never writes
    the (N, B) values out and splits each step over the cores (3x faster).
    """
    h, w = lmap.shape
    use = scan.valid & ~scan.max_range
    offsets = beam_offsets(lmap, scan)
    lp = laser_poses(particles, T_base_laser)
    u, v, yaw = world_to_grid(lp[..., :2], lmap.origin, lmap.resolution, lp[..., 2])
    s, c = sincos(yaw)

    def beam(b, acc):
        bx, by = offsets[0, b], offsets[1, b]
        fu = jnp.floor(u + c * bx - s * by)
        fv = jnp.floor(v + s * bx + c * by)
        inside = (fu >= 0) & (fu < w) & (fv >= 0) & (fv < h)
        idx = jnp.where(inside, fv * w + fu, h * w).astype(jnp.int32)
        return acc + jnp.where(use[b], _gather(table, idx), 0.0)

    total = jax.lax.fori_loop(0, offsets.shape[1], beam, jnp.zeros(u.shape, jnp.float32))
    return jnp.log1p(total)


def likelihood_field_prob(
    lmap: LaserMap, log_table: jax.Array, near_table: jax.Array, particles: jax.Array,
    scan: Scan, T_base_laser: Any, params: LaserParams, active: jax.Array | None = None,
    beam_skip: Any = False,
) -> jax.Array:
    """The likelihood field as a true product ``sum log pz``, with optional beam skipping.

    Args:
        log_table, near_table: :func:`field_table` of kinds ``"log"`` and ``"near"``.
        active: (N,) bool, the particles that count for the beam-skip vote (all if None).
        beam_skip: bool (traced ok): skip beams the particles disagree on (nav2 does this
            only with ``do_beamskip`` and once the filter has converged).

    Returns:
        (N,) float32 log weight factors.
    """
    use = scan.valid & ~scan.max_range
    offsets = beam_offsets(lmap, scan)

    def one(pose):
        idx = endpoint_cells(lmap, laser_poses(pose, T_base_laser), scan, offsets)
        return _gather(log_table, idx), _gather(near_table, idx)

    logpz, near = jax.vmap(one)(particles)
    if active is None:
        active = jnp.ones(particles.shape[:1], bool)
    n_active = jnp.maximum(jnp.sum(active), 1)
    votes = jnp.sum(jnp.where(active[:, None], near, 0.0), axis=0)  # (B,)
    keep = use & (votes / n_active > params.beam_skip_threshold)
    n_use = jnp.sum(use)
    skipped = n_use - jnp.sum(keep)
    too_many = skipped >= params.beam_skip_error_threshold * n_use
    beams = jnp.where(jnp.asarray(beam_skip) & ~too_many, keep, use)
    return jnp.sum(jnp.where(beams[None, :], logpz, 0.0), axis=-1)


def expected_ranges(lmap: LaserMap, particles: jax.Array, scan: Scan, T_base_laser: Any
                    ) -> jax.Array:
    """(N, B) ranges the map predicts for the used beams (ray casting, capped at range_max)."""
    if lmap.rcm is None:
        raise ParameterError("the beam model needs a LaserMap built with beam=True")
    return cast_rays(lmap.rcm, laser_poses(particles, T_base_laser), scan.angles, scan.range_max)


def beam_model(
    lmap: LaserMap, particles: jax.Array, scan: Scan, T_base_laser: Any, params: LaserParams,
    map_ranges: jax.Array | None = None,
) -> jax.Array:
    """AMCL's beam model: ``log(1 + sum pz^3)`` over the valid beams.

    Args:
        map_ranges: (N, B) expected ranges, else cast here with :func:`expected_ranges`.

    Returns:
        (N,) float32 log weight factors.
    """
    if map_ranges is None:
        map_ranges = expected_ranges(lmap, particles, scan, T_base_laser)
    r = scan.ranges[None, :]
    z = r - map_ranges
    pz = params.z_hit * jnp.exp(-(z * z) / (2.0 * params.sigma_hit * params.sigma_hit))
    pz = pz + jnp.where(z < 0, params.z_short * params.lambda_short
                        * jnp.exp(-params.lambda_short * r), 0.0)
    pz = pz + jnp.where(scan.max_range[None, :], params.z_max, 0.0)
    pz = pz + jnp.where(r < scan.range_max, params.z_rand / scan.range_max, 0.0)
    return jnp.log1p(jnp.sum(jnp.where(scan.valid[None, :], pz * pz * pz, 0.0), axis=-1))
