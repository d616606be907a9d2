"""The particle-filter step shared by AMCL and GMCL: ``Filter(init, step)`` pairs.

One update, for a scan whose odometry passed the gate (:func:`~.core.gate`)::

    particles <- motion model (GMCL optimal filter: N_aux samples each, see below)
    log w     <- log w + log p(scan | particle)                   (sensor model)
    w_slow, w_fast <- running averages of the mean likelihood     (recovery)
    GMCL intelligent filter: crossover / mutation of low-weight particles, re-weighted
    normalise; ESS
    every resample_interval-th update (and, with selective resampling, only when the ESS
    is below resample_ess_ratio x particles):
        draw max_particles indices (``resampler``), in random order
        replace each by a random pose with probability max(0, 1 - w_fast / w_slow)
        keep the first n of them, n from KLD sampling (active mask)
    estimate = mean of the heaviest cluster; covariance of the set

GMCL's three filters (each switchable; REFERENCE section 4):

* optimal filter: every particle draws ``N_aux_particles`` motion samples, all are
  weighted; the particle moves to its best sample and its weight is multiplied by the mean
  likelihood of its samples;
* intelligent filter: among the active particles below the mean weight every third (a
  third of them) is paired with a random particle at or above it and replaced by the
  crossover ``a x_low + (1 - a) x_high`` or, with probability ``mutation_probability``, the
  mutation ``x_high + a (x_high - x_low)`` (``a = crossover_alpha``), then re-weighted with
  its prior weight times the new likelihood.  Yaws are mixed along the shorter arc
  (``yaw_low + (1 - a) wrap(yaw_high - yaw_low)``), not as plain numbers;
* self-adaptive filter: global localization and recovery draw from the Similar Energy
  Region of the current scan (:mod:`.energy`) instead of all free space.

GMCL also skips an update whose odometry jumped more than ``max_odom_jump`` (2 m).

Between updates the published pose follows the odometry: ``T_map_base = T_map_odom o
T_odom_base`` with ``T_map_odom`` fixed at the last update, which is what a ROS user sees
through the ``map -> odom`` transform.

Shapes are static (``max_particles``, the used beams, ``N_aux_particles``); every number is
a traced :class:`~.config.FilterParams` field, so new seeds or new numbers never recompile.
``init`` and ``step`` are bound methods of a frozen, hashable :class:`FilterKernel`, so two
filters with equal settings share compiled code.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import se2
from ..errors import MapError, ParameterError
from ..maps.grid import OccupancyGrid, grid_to_world
from ..sensors.lidar import LidarSpec
from . import _random, core, energy, motion, sensor
from . import gmcl_filters
from .config import GMCL_DEFAULTS, FilterConfig, FilterParams, canonical_parameters
from .resampling import SORTED_OUTPUT, get_resampler


#: Particles per chunk of the motion and sensor update (see :meth:`FilterKernel.update`).
CHUNK = 256


# --------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class FilterMap:
    """Everything the filter reads besides the scans (a pytree; build with
    :meth:`Filter.prepare`).

    Attributes:
        laser: the laser models' map (distance field, ray-casting map for the beam model).
        free_uv: (F, 2) float32 grid coordinates (col, row) of the free cells' lower-left
            corners: global localization and recovery draw uniformly inside them.
        T_base_laser: (3,) laser pose on the base.
        beam_index: (B,) int32 indices of the used beams in a full scan.
        beam_angles: (B,) float32 their angles in the laser frame.
        lidar_range: (2,) the LiDAR's ``(range_min, range_max)``.
        energy: the SER energy map (GMCL's self-adaptive filter), or None.
        cluster: the bins the estimate's mode search uses (:func:`~.core.cluster_grid`).
        num_beams: beams of a full scan (static).
    """

    laser: sensor.LaserMap
    free_uv: jax.Array
    T_base_laser: jax.Array
    beam_index: jax.Array
    beam_angles: jax.Array
    lidar_range: jax.Array
    energy: energy.EnergyMap | None
    cluster: core.ClusterGrid
    num_beams: int


jax.tree_util.register_dataclass(
    FilterMap,
    data_fields=["laser", "free_uv", "T_base_laser", "beam_index", "beam_angles",
                 "lidar_range", "energy", "cluster"],
    meta_fields=["num_beams"],
)


class FilterState(NamedTuple):
    """Carried state of one filter (one seed).

    Attributes:
        particles: (N, 3) poses ``[x, y, yaw]`` in the map frame.
        log_weights: (N,) normalised over the active particles, ``-inf`` elsewhere.
        active: (N,) bool, the particles in use (KLD-adaptive count).
        log_w_slow, log_w_fast: () logs of the recovery averages (``-inf`` = unset).
        odom_ref: (3,) odometry pose at the last update.
        initialized: () bool, the first scan has been processed.
        resample_count: () int32 updates so far (for ``resample_interval``).
        converged: () bool (nav2's convergence test, gates beam skipping).
        T_map_odom: (3,) map <- odom correction from the last estimate.
        estimate: (3,) the last estimate of ``T_map_base``.
        covariance: (3, 3) its covariance.
    """

    particles: jax.Array
    log_weights: jax.Array
    active: jax.Array
    log_w_slow: jax.Array
    log_w_fast: jax.Array
    odom_ref: jax.Array
    initialized: jax.Array
    resample_count: jax.Array
    converged: jax.Array
    T_map_odom: jax.Array
    estimate: jax.Array
    covariance: jax.Array


class Info(NamedTuple):
    """Per-scan diagnostics (returned, not carried).

    Attributes:
        pose: (3,) published ``T_map_base`` at this scan.
        covariance: (3, 3) covariance of the last update.
        updated: () bool, the filter updated on this scan.
        jumped: () bool, the odometry jump guard dropped this scan's motion.
        resampled: () bool.
        ess: () effective sample size before resampling (the particle count on scans
            without an update).
        num_active: () int32 particles in use.
        injection: () recovery probability ``max(0, 1 - w_fast / w_slow)``.
        num_injected: () int32 random particles injected.
        cluster_weight: () weight of the heaviest cluster (1 on scans without an update).
    """

    pose: jax.Array
    covariance: jax.Array
    updated: jax.Array
    jumped: jax.Array
    resampled: jax.Array
    ess: jax.Array
    num_active: jax.Array
    injection: jax.Array
    num_injected: jax.Array
    cluster_weight: jax.Array


class Tables(NamedTuple):
    """Per-cell tables of the likelihood-field models (depend on the params: built once per
    run by the runner, or in every :meth:`FilterKernel.step`)."""

    field: jax.Array | None
    near: jax.Array | None


# --------------------------------------------------------------------------------------
# The kernel
# --------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class FilterKernel:
    """The static part of a filter: model choices, shapes and switches (hashable).

    Its bound methods :meth:`init` and :meth:`step` are the filter.  The fields are the
    :class:`~.config.FilterConfig` settings of the same names, plus ``recovery``: whether
    random injection is compiled in (a recovery alpha is non-zero; the alphas themselves are
    traced :class:`~.config.FilterParams`).
    """

    odom_model_type: str = "diff-corrected"
    laser_model_type: str = "likelihood_field"
    max_beams: int = 60
    do_beamskip: bool = False
    max_particles: int = 2000
    use_kld_sampling: bool = True
    recovery: bool = False
    recovery_reset: bool = False
    resampler: str = "systematic"
    selective_resampling: bool = False
    use_optimal_filter: bool = False
    use_intelligent_filter: bool = False
    use_self_adaptive: bool = False
    N_aux_particles: int = 10
    energy_map_resolution: float = 0.2
    energy_headings: int = 0

    @property
    def name(self) -> str:
        gm = (self.use_optimal_filter, self.use_intelligent_filter, self.use_self_adaptive)
        return "gmcl" if any(gm) else "amcl"

    # --- host side -----------------------------------------------------------------------
    def prepare(self, grid: OccupancyGrid, lidar: LidarSpec, params: FilterParams,
                T_base_laser: Any = (0.0, 0.0, 0.0)) -> FilterMap:
        """Precompute the map data for ``lidar`` scans (host; once per map and LiDAR)."""
        if not isinstance(grid, OccupancyGrid):
            raise ParameterError(f"expected an OccupancyGrid, got {type(grid).__name__}")
        if not isinstance(lidar, LidarSpec):
            raise ParameterError(f"expected a LidarSpec, got {type(lidar).__name__}")
        idx = sensor.beam_indices(lidar.num_beams, self.max_beams)
        angles = lidar.angles[idx].astype(np.float32)
        tbl = np.asarray(T_base_laser, np.float64).reshape(-1)
        if tbl.shape != (3,) or not np.isfinite(tbl).all():
            raise ParameterError(f"T_base_laser must be three finite numbers, got {T_base_laser!r}")
        rows, cols = np.nonzero(grid.free)
        free_uv = np.stack([cols, rows], -1).astype(np.float32).reshape(-1, 2)
        emap = None
        if self.use_self_adaptive:
            _, rmax = sensor.range_limits(lidar.range_min, lidar.range_max,
                                          float(params.laser_min_range),
                                          float(params.laser_max_range))
            fov = lidar.num_beams * lidar.angle_increment
            headings = self.energy_headings or energy.default_headings(fov)
            emap = energy.build_energy_map(grid, angles, float(rmax), tbl,
                                           self.energy_map_resolution, headings)
        return FilterMap(
            laser=sensor.laser_map(grid, beam=self.laser_model_type == "beam"),
            free_uv=jnp.asarray(free_uv),
            T_base_laser=jnp.asarray(tbl, jnp.float32),
            beam_index=jnp.asarray(idx, jnp.int32),
            beam_angles=jnp.asarray(angles),
            lidar_range=jnp.asarray([lidar.range_min, lidar.range_max], jnp.float32),
            energy=emap,
            cluster=core.cluster_grid(_world_bounds(grid)),
            num_beams=lidar.num_beams,
        )

    # --- pieces --------------------------------------------------------------------------
    def tables(self, fmap: FilterMap, params: FilterParams) -> Tables:
        _, rmax = self._range_limits(fmap, params)
        lp = _laser_params(params)
        if self.laser_model_type == "likelihood_field":
            return Tables(sensor.field_table(fmap.laser, lp, rmax, "cube"), None)
        if self.laser_model_type == "likelihood_field_prob":
            return Tables(sensor.field_table(fmap.laser, lp, rmax, "log"),
                          sensor.field_table(fmap.laser, lp, rmax, "near"))
        return Tables(None, None)

    @staticmethod
    def _range_limits(fmap: FilterMap, params: FilterParams):
        return sensor.range_limits(fmap.lidar_range[0], fmap.lidar_range[1],
                                   params.laser_min_range, params.laser_max_range)

    def scan(self, fmap: FilterMap, params: FilterParams, used_ranges: jax.Array) -> sensor.Scan:
        rmin, rmax = self._range_limits(fmap, params)
        return sensor.prepare_scan(used_ranges, fmap.beam_angles, rmin, rmax)

    def log_likelihood(self, fmap: FilterMap, params: FilterParams, tables: Tables,
                       scan: sensor.Scan, particles: jax.Array, active: jax.Array,
                       converged: jax.Array) -> jax.Array:
        """(M,) log weight factors of poses (M, 3) for the scan."""
        lp = _laser_params(params)
        if self.laser_model_type == "likelihood_field":
            return sensor.likelihood_field(fmap.laser, tables.field, particles, scan,
                                           fmap.T_base_laser)
        if self.laser_model_type == "likelihood_field_prob":
            skip = converged if self.do_beamskip else False
            return sensor.likelihood_field_prob(fmap.laser, tables.field, tables.near, particles,
                                                scan, fmap.T_base_laser, lp, active, skip)
        return sensor.beam_model(fmap.laser, particles, scan, fmap.T_base_laser, lp)

    def random_poses(self, key: jax.Array, fmap: FilterMap, params: FilterParams, num: int,
                     scan: sensor.Scan | None, used_ranges: jax.Array | None) -> jax.Array:
        """(num, 3) poses uniform over free space (or over the SER of the scan)."""
        if fmap.free_uv.shape[0] == 0:
            raise MapError("the map has no free cell: global localization and recovery need "
                           "free space")
        k_free, k_ser = jax.random.split(key)
        u = _random.uniform(k_free, (num, 4))
        n_free = fmap.free_uv.shape[0]
        cell = fmap.free_uv[jnp.minimum(jnp.floor(u[:, 0] * n_free).astype(jnp.int32), n_free - 1)]
        xy = grid_to_world(cell + u[:, 1:3], fmap.laser.origin, fmap.laser.resolution)
        poses = jnp.concatenate([xy, (-jnp.pi + 2 * jnp.pi * u[:, 3])[:, None]], -1)
        if self.use_self_adaptive and fmap.energy is not None and used_ranges is not None:
            rmin, rmax = self._range_limits(fmap, params)
            r, ok = energy.energy_valid(used_ranges, rmin)
            e = energy.scan_energy(r, ok, rmax)
            ser, nonempty = energy.sample_ser(k_ser, fmap.energy, e, params.energy_threshold, num)
            poses = jnp.where(nonempty, ser, poses)
        return poses

    # --- init ----------------------------------------------------------------------------
    def init(self, key: jax.Array, fmap: FilterMap, params: FilterParams,
             pose: Any = None, cov: Any = None, ranges: Any = None) -> FilterState:
        """A filter state of ``max_particles`` equally weighted particles.

        Args:
            key: PRNG key.
            fmap, params: the map data and numbers.
            pose: (3,) start pose for pose tracking: particles ~ N(pose, cov) (default
                ``cov``: nav2's 0.5^2 m^2, 0.5^2 m^2, (pi/12)^2 rad^2).  ``None``: global
                localization, uniform over the free cells (GMCL's self-adaptive filter draws
                from the SER of the full scan ``ranges`` when given).
            cov: (3, 3) covariance.
            ranges: (num_beams,) the first scan (global localization with the SER).
        """
        n = self.max_particles
        if pose is not None:
            pose = jnp.asarray(pose, jnp.float32)
            cov = jnp.diag(jnp.asarray([0.25, 0.25, (math.pi / 12) ** 2], jnp.float32)) \
                if cov is None else jnp.asarray(cov, jnp.float32)
            chol = jnp.linalg.cholesky(cov + 1e-12 * jnp.eye(3))
            z = _random.normal(key, (n, 3))
            particles = pose[None, :] + z @ chol.T
            particles = particles.at[:, 2].set(se2.wrap_angle(particles[:, 2]))
        else:
            used = None
            if ranges is not None:
                used = self._used(fmap, jnp.asarray(ranges, jnp.float32))
            particles = self.random_poses(key, fmap, params, n, None, used)
        log_w = jnp.full((n,), -jnp.log(jnp.float32(n)))
        active = jnp.ones((n,), bool)
        est, _, covariance = core.estimate(particles, jnp.exp(log_w), fmap.cluster)
        zero3 = jnp.zeros((3,), jnp.float32)
        return FilterState(
            particles=particles, log_weights=log_w, active=active,
            log_w_slow=jnp.float32(-jnp.inf), log_w_fast=jnp.float32(-jnp.inf),
            odom_ref=zero3, initialized=jnp.asarray(False), resample_count=jnp.int32(0),
            converged=jnp.asarray(False), T_map_odom=est, estimate=est, covariance=covariance,
        )

    def _used(self, fmap: FilterMap, ranges: jax.Array) -> jax.Array:
        if ranges.shape[-1] != fmap.num_beams:
            raise ParameterError(
                f"a scan has {ranges.shape[-1]} beams but the LiDAR spec has {fmap.num_beams}")
        return ranges[..., fmap.beam_index]

    # --- step ----------------------------------------------------------------------------
    def step(self, key: jax.Array, state: FilterState, fmap: FilterMap, params: FilterParams,
             odom_pose: Any, ranges: Any) -> tuple[FilterState, Info]:
        """Process one scan: gate on the odometry, then update (or follow the odometry).

        Args:
            key: PRNG key.
            state: the filter state.
            fmap: :meth:`Filter.prepare` of the map and LiDAR.
            params: the numbers.
            odom_pose: (3,) ``T_odom_base`` at the scan.
            ranges: (num_beams,) the full scan in metres (``inf`` / NaN = no reading).

        Returns:
            ``(state, info)``.
        """
        odom_pose = jnp.asarray(odom_pose, jnp.float32)
        used = self._used(fmap, jnp.asarray(ranges, jnp.float32))
        update, jump = core.gate(state.odom_ref, odom_pose, state.initialized,
                                 params.update_min_d, params.update_min_a, params.max_odom_jump)
        tables = self.tables(fmap, params)
        return jax.lax.cond(
            update,
            lambda: self.update(key, state, fmap, params, tables, odom_pose, used),
            lambda: jax.lax.cond(jump, lambda: self.drop_motion(state, odom_pose),
                                 lambda: self.follow(state, odom_pose)),
        )

    def follow(self, state: FilterState, odom_pose: jax.Array) -> tuple[FilterState, Info]:
        """No update: the published pose follows the odometry."""
        pose = se2.compose(state.T_map_odom, odom_pose)
        return state, self._info(state, pose, updated=False, jumped=False)

    def drop_motion(self, state: FilterState, odom_pose: jax.Array) -> tuple[FilterState, Info]:
        """Odometry jump: keep the pose, forget the motion (the next update starts here)."""
        pose = se2.compose(state.T_map_odom, state.odom_ref)
        state = state._replace(odom_ref=odom_pose,
                               T_map_odom=se2.compose(pose, se2.inverse(odom_pose)))
        return state, self._info(state, pose, updated=False, jumped=True)

    @staticmethod
    def _info(state: FilterState, pose, updated, jumped, resampled=False, ess=None,
              injection=0.0, num_injected=0, cluster_weight=None) -> Info:
        n = jnp.sum(state.active).astype(jnp.int32)
        return Info(
            pose=pose, covariance=state.covariance, updated=jnp.asarray(updated),
            jumped=jnp.asarray(jumped), resampled=jnp.asarray(resampled),
            ess=jnp.asarray(n if ess is None else ess, jnp.float32), num_active=n,
            injection=jnp.asarray(injection, jnp.float32),
            num_injected=jnp.asarray(num_injected, jnp.int32),
            cluster_weight=jnp.asarray(1.0 if cluster_weight is None else cluster_weight,
                                       jnp.float32),
        )

    @property
    def chunked(self) -> bool:
        """Whether the motion and sensor update runs in chunks of :data:`CHUNK` particles,
        only over the chunks that hold active particles.  Every model but the beam-skipping
        likelihood field weighs each particle on its own (beam skipping votes over the set)."""
        return not (self.laser_model_type == "likelihood_field_prob" and self.do_beamskip)

    def num_chunks(self, active: jax.Array) -> jax.Array:
        """() int32 chunks of :data:`CHUNK` particles that hold the active ones (a prefix)."""
        return (jnp.sum(active).astype(jnp.int32) + (CHUNK - 1)) // CHUNK

    def _move_and_weigh(self, k_motion, particles, active, odom_prev, odom_pose, params,
                        loglik, num_chunks):
        """Motion (+ GMCL optimal filter) and sensor update: ``(moved (N, 3), ll (N,))``."""
        n = particles.shape[0]
        a = self.N_aux_particles if self.use_optimal_filter else 1

        def move(rows, offset):
            if self.use_optimal_filter:
                m = rows.shape[0]
                aux = motion.sample_odometry(
                    k_motion, self.odom_model_type,
                    jnp.broadcast_to(rows[:, None, :], (m, a, 3)),
                    odom_prev, odom_pose, params.alphas, offset * a)
                moved, ll, _ = gmcl_filters.optimal_proposal(
                    aux, lambda poses: loglik(poses, None))
                return moved, ll
            moved = motion.sample_odometry(k_motion, self.odom_model_type, rows, odom_prev,
                                           odom_pose, params.alphas, offset)
            return moved, loglik(moved, None)

        if not self.chunked:
            if self.use_optimal_filter:
                aux = motion.sample_odometry(
                    k_motion, self.odom_model_type,
                    jnp.broadcast_to(particles[:, None, :], (n, a, 3)),
                    odom_prev, odom_pose, params.alphas)
                moved, ll, _ = gmcl_filters.optimal_proposal(
                    aux, lambda poses: loglik(poses, jnp.repeat(active, a)))
                return moved, ll
            moved = motion.sample_odometry(k_motion, self.odom_model_type, particles,
                                           odom_prev, odom_pose, params.alphas)
            return moved, loglik(moved, active)

        # Chunk i moves and weighs rows [i C, (i + 1) C) with the noise those rows get in a
        # draw of the whole set (counter-based numbers), by one compiled loop body: a
        # particle's numbers do not depend on how many chunks run (nor on the other seeds
        # of a batch).  Rows past the last chunk keep their pose; their weight is -inf.
        total = -(-n // CHUNK) * CHUNK
        rows0 = jnp.concatenate([particles, jnp.zeros((total - n, 3), particles.dtype)], 0)

        def body(i, carry):
            out, ll = carry
            start = i * CHUNK
            moved, l_c = move(jax.lax.dynamic_slice_in_dim(rows0, start, CHUNK), start)
            return (jax.lax.dynamic_update_slice_in_dim(out, moved, start, 0),
                    jax.lax.dynamic_update_slice_in_dim(ll, l_c, start, 0))

        count = self.num_chunks(active) if num_chunks is None else num_chunks
        out, ll = jax.lax.fori_loop(0, jnp.minimum(count, total // CHUNK), body,
                                    (rows0, jnp.zeros((total,), jnp.float32)))
        return out[:n], ll[:n]

    def update(self, key: jax.Array, state: FilterState, fmap: FilterMap, params: FilterParams,
               tables: Tables, odom_pose: jax.Array, used_ranges: jax.Array,
               num_chunks: jax.Array | None = None) -> tuple[FilterState, Info]:
        """One filter update (no gating) with the used beams ``used_ranges`` (B,).

        ``num_chunks``: how many chunks of :data:`CHUNK` particles to move and weigh, at
        least :meth:`num_chunks` of ``state.active`` (the default).  Under a ``vmap`` over
        seeds, passing the largest count of the batch keeps the loop unbatched; the result
        is the same, bit for bit, for any count that covers the active particles.
        """
        n = self.max_particles
        k_motion, k_cross, k_res, k_inj, k_mix = jax.random.split(key, 5)
        scan = self.scan(fmap, params, used_ranges)
        odom_prev = jnp.where(state.initialized, state.odom_ref, odom_pose)
        active = state.active

        def loglik(poses, vote_active):
            return self.log_likelihood(fmap, params, tables, scan, poses, vote_active,
                                       state.converged)

        particles, ll = self._move_and_weigh(k_motion, state.particles, active, odom_prev,
                                             odom_pose, params, loglik, num_chunks)
        log_w = jnp.where(active, state.log_weights + ll, -jnp.inf)
        _, log_w_avg = core.normalize_log_weights(log_w, active)
        log_w_slow, log_w_fast = core.update_running_averages(
            state.log_w_slow, state.log_w_fast, log_w_avg, params.recovery_alpha_slow,
            params.recovery_alpha_fast)

        if self.use_intelligent_filter:
            particles, log_w, _ = gmcl_filters.crossover_mutation(
                k_cross, particles, log_w, state.log_weights, active, loglik,
                params.crossover_alpha, params.mutation_probability)
        log_w, _ = core.normalize_log_weights(log_w, active)
        ess = core.effective_sample_size(log_w)
        n_active = jnp.sum(active)

        # Resampling.
        count = state.resample_count + 1
        resample = (count % params.resample_interval) == 0
        if self.selective_resampling:
            resample = resample & (ess < params.resample_ess_ratio * n_active)
        w_diff = core.injection_probability(log_w_slow, log_w_fast)

        def do_resample():
            idx = get_resampler(self.resampler)(k_res, jnp.exp(log_w), n)
            if self.resampler in SORTED_OUTPUT:
                b = jnp.floor(_random.uniform(k_mix, (1,))[0] * n).astype(jnp.int32)
                order = (jnp.arange(n, dtype=jnp.int32) * core.mixing_stride(n) + b) % n
                idx = idx[order]
            new = particles[idx]

            def inject(new):
                k_mask, k_pose = jax.random.split(k_inj)
                mask = _random.uniform(k_mask, (n,)) < w_diff
                rand = self.random_poses(k_pose, fmap, params, n, scan, used_ranges)
                return jnp.where(mask[:, None], rand, new), jnp.sum(mask).astype(jnp.int32)

            if self.recovery:
                new, injected = inject(new)
            else:
                injected = jnp.int32(0)
            if self.use_kld_sampling:
                keep = core.kld_count(new, params.pf_err, params.pf_z, params.min_particles, n)
            else:
                keep = jnp.int32(n)
            new_active = jnp.arange(n) < keep
            new_log_w = jnp.where(new_active, -jnp.log(keep.astype(jnp.float32)), -jnp.inf)
            reset = (w_diff > 0) & self.recovery_reset
            slow = jnp.where(reset, -jnp.inf, log_w_slow)
            fast = jnp.where(reset, -jnp.inf, log_w_fast)
            return new, new_log_w, new_active, slow, fast, injected

        def keep_set():
            return particles, log_w, active, log_w_slow, log_w_fast, jnp.int32(0)

        particles, log_w, active, log_w_slow, log_w_fast, injected = jax.lax.cond(
            resample, do_resample, keep_set)
        converged = jnp.where(resample, core.is_converged(particles, active,
                                                          params.dist_threshold),
                              state.converged)

        # Estimate.
        est, cluster_w, covariance = core.estimate(particles, jnp.exp(log_w), fmap.cluster)
        new_state = FilterState(
            particles=particles, log_weights=log_w, active=active, log_w_slow=log_w_slow,
            log_w_fast=log_w_fast, odom_ref=odom_pose, initialized=jnp.asarray(True),
            resample_count=count, converged=converged,
            T_map_odom=se2.compose(est, se2.inverse(odom_pose)), estimate=est,
            covariance=covariance,
        )
        info = self._info(new_state, est, True, False, resample, ess, w_diff, injected, cluster_w)
        return new_state, info


def _world_bounds(grid: OccupancyGrid) -> tuple[float, float, float, float]:
    """Axis-aligned world bounds ``(x_min, y_min, x_max, y_max)`` of the map's rectangle."""
    corners = grid_to_world(np.array([[0.0, 0.0], [grid.width, 0.0], [0.0, grid.height],
                                      [grid.width, grid.height]]),
                            np.asarray(grid.origin), grid.resolution)
    lo, hi = corners.min(0), corners.max(0)
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def _laser_params(params: FilterParams) -> sensor.LaserParams:
    return sensor.LaserParams(
        z_hit=params.z_hit, z_short=params.z_short, z_max=params.z_max, z_rand=params.z_rand,
        sigma_hit=params.sigma_hit, lambda_short=params.lambda_short,
        laser_likelihood_max_dist=params.laser_likelihood_max_dist,
        beam_skip_distance=params.beam_skip_distance,
        beam_skip_threshold=params.beam_skip_threshold,
        beam_skip_error_threshold=params.beam_skip_error_threshold,
    )


# --------------------------------------------------------------------------------------
# Filters
# --------------------------------------------------------------------------------------
class Filter(NamedTuple):
    """A particle filter as a pair of pure functions, plus its settings.

    ``init(key, fmap, params, pose=None, cov=None, ranges=None) -> FilterState`` and
    ``step(key, state, fmap, params, odom_pose, ranges) -> (FilterState, Info)`` (see
    :class:`FilterKernel`); ``fmap = filter.prepare(grid, lidar, T_base_laser)`` once per
    map.  ``params`` are the default numbers (pass others to sweep without recompiling).
    """

    init: Callable[..., FilterState]
    step: Callable[..., tuple[FilterState, Info]]
    kernel: FilterKernel
    params: FilterParams
    config: FilterConfig

    @property
    def name(self) -> str:
        return self.kernel.name

    def prepare(self, grid: OccupancyGrid, lidar: LidarSpec,
                T_base_laser: Any = (0.0, 0.0, 0.0)) -> FilterMap:
        return self.kernel.prepare(grid, lidar, self.params, T_base_laser)


_KERNEL_FIELDS = tuple(f.name for f in dataclasses.fields(FilterKernel))


def make_filter(config: FilterConfig) -> Filter:
    """The :class:`Filter` of a config (AMCL, or GMCL when one of its filters is on).

    Recovery (random injection) is compiled in when a recovery alpha is non-zero; the alphas
    themselves stay traced numbers.
    """
    recovery = config.recovery_alpha_slow > 0 or config.recovery_alpha_fast > 0
    kernel = FilterKernel(recovery=recovery,
                          **{k: getattr(config, k) for k in _KERNEL_FIELDS if k != "recovery"})
    return Filter(init=kernel.init, step=kernel.step, kernel=kernel, params=config.params(),
                  config=config)


def _load(config: Any, base: dict[str, Any]) -> dict[str, Any]:
    """Canonical parameter values: ``base`` < ``config`` (object, dict or YAML file)."""
    if config is None:
        return dict(base)
    if isinstance(config, FilterConfig):
        return config.to_dict()
    if isinstance(config, dict):
        return {**base, **canonical_parameters(config, "filter config")}
    return FilterConfig.from_yaml(config, base=base).to_dict()


def _with(values: dict[str, Any], overrides: dict[str, Any], where: str) -> FilterConfig:
    return FilterConfig.from_dict({**values, **canonical_parameters(overrides, where)},
                                  where=where)


def amcl(config: Any = None, **overrides: Any) -> Filter:
    """AMCL (nav2_amcl) as a :class:`Filter`.

    Args:
        config: a :class:`FilterConfig`, a parameter dict or a YAML file (nav2, ROS 1 or
            flat); unset parameters take nav2's defaults.
        **overrides: parameters by any accepted name (``max_particles=5000``, ...).

    GMCL's filters are always off here (and its odometry-jump guard unless
    ``max_odom_jump`` is given), so a GMCL config gives the AMCL it is built on.
    """
    values = _load(config, {})
    values.update({s: False for s in ("use_optimal_filter", "use_intelligent_filter",
                                      "use_self_adaptive")})
    values["max_odom_jump"] = math.inf
    return make_filter(_with(values, overrides, "amcl"))


def gmcl(config: Any = None, **overrides: Any) -> Filter:
    """GMCL (AMCL + optimal, intelligent and self-adaptive filters) as a :class:`Filter`.

    Unset parameters take GMCL's defaults (all three filters on, 10 auxiliary particles,
    crossover 0.5, mutation 0.1, energy map 0.2 m / threshold 0.05, 2 m jump guard), then
    nav2's.
    """
    return make_filter(_with(_load(config, GMCL_DEFAULTS), overrides, "gmcl"))
