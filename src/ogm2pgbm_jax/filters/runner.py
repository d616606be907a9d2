"""Run a filter over a whole sequence for many seeds in one jitted call.

``run_filter(key, filter, grid, sequence, num_seeds=30)`` compiles one program per filter
kernel and array shapes: a ``lax.scan`` over the scans whose body updates the seeds in
groups of :data:`SEED_GROUP` (``vmap`` within a group, the groups one after the other, so
that a seed's numbers never depend on its batch), over only the chunks of particles the
group has active (KLD sampling).  Which scans update the filter depends on the odometry only (nav2's
``update_min_d`` / ``update_min_a`` gate and GMCL's jump guard), the same for every seed, so
the schedule is computed first and each scan takes one of three branches with an
unbatched ``lax.switch``: follow the odometry (cheap), drop a jumped motion, or update.
The seeds never pay for the scans that do not update.

Sequences are read by :func:`ogm2pgbm_jax.localize.sequence_arrays`; plain arrays go to
:func:`run_filter_arrays`.
"""

from __future__ import annotations

import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import MapError, ParameterError
from ..localize.result import RunResult
from ..localize.seeds import seed_indices, seed_keys
from ..localize.sequence import sequence_arrays
from ..maps.grid import OccupancyGrid
from . import core
from .config import FilterParams
from .pf import Filter, FilterKernel, FilterMap, Info

_TRACES = {"run": 0}
#: Seeds vectorized together (``vmap``); the groups run one after the other.  A fixed group
#: size keeps every seed's program the same whatever the number of seeds: XLA tiles a
#: reduction over (seeds, particles) by its shape, so with one vmap over all seeds a seed's
#: numbers would change in the last bits with the batch (and the chaotic filter turns bits
#: into centimetres).  With groups, the batch, the sharding over devices and which seeds a
#: cache already holds never change a seed's numbers.
SEED_GROUP = 5


def trace_count() -> int:
    """How many times the runner's program has been traced (for compile-once tests)."""
    return _TRACES["run"]


def run_program(kernel: FilterKernel, global_init: bool, keys: jax.Array, fmap: FilterMap,
                params: FilterParams, odom: jax.Array, used: jax.Array, first_scan: jax.Array,
                pose0: jax.Array, cov0: jax.Array) -> Info:
    """The traceable body of :func:`run_filter_arrays` (for building other programs on it,
    e.g. the sharded one of :mod:`ogm2pgbm_jax.eval.distributed`).

    Args:
        kernel: the filter's :class:`~.pf.FilterKernel` (static).
        global_init: start without a pose (static).
        keys: (S,) one PRNG key per seed; seed ``s`` splits its key into the init key and
            one key per scan.
        fmap, params: the prepared map and the numbers.
        odom: (T, 3) odometry at the scans; used: (T, B_used) the used beams of every scan;
            first_scan: (num_beams,) the first full scan (GMCL's SER at a global start).
        pose0, cov0: (3,) or (S, 3) per seed, and (3, 3): pose-tracking start (ignored when
            ``global_init``).

    Returns:
        :class:`~.pf.Info` of (S, T, ...) arrays.
    """
    _TRACES["run"] += 1
    tables = kernel.tables(fmap, params)

    def gate_step(carry, odom_t):
        ref, init = carry
        upd, jump = core.gate(ref, odom_t, init, params.update_min_d, params.update_min_a,
                              params.max_odom_jump)
        mode_t = jnp.where(upd, 2, jnp.where(jump, 1, 0))  # the branch of body() below
        return (jnp.where(upd | jump, odom_t, ref), init | upd), mode_t

    _, mode = jax.lax.scan(gate_step, (jnp.zeros(3, jnp.float32), jnp.asarray(False)), odom)

    num_seeds = keys.shape[0]
    g = SEED_GROUP
    padded = -(-num_seeds // g) * g
    # Padding runs repeat the last seed's key; their results are dropped.
    keys = jnp.concatenate([keys, jnp.repeat(keys[-1:], padded - num_seeds, axis=0)])
    num_steps = odom.shape[0]
    split = jax.vmap(lambda k: jax.random.split(k, num_steps + 1))(keys)  # (S', T + 1)
    init_keys, step_keys = split[:, 0], jnp.swapaxes(split[:, 1:], 0, 1)

    def grouped(fn, *args, per_seed=True):
        """``fn`` over groups of SEED_GROUP seeds, the groups one after the other: ``fn``
        takes one seed's arguments (vmapped here) or, with ``per_seed=False``, a group's."""
        split_g = lambda a: a.reshape(padded // g, g, *a.shape[1:])  # noqa: E731
        on_group = jax.vmap(fn) if per_seed else fn
        out = jax.lax.map(lambda xs: on_group(*xs), jax.tree_util.tree_map(split_g, args))
        return jax.tree_util.tree_map(lambda a: a.reshape(padded, *a.shape[2:]), out)

    if global_init:
        states = grouped(lambda k: kernel.init(k, fmap, params, ranges=first_scan), init_keys)
    elif pose0.ndim == 2:
        poses = jnp.concatenate([pose0, jnp.repeat(pose0[-1:], padded - num_seeds, axis=0)])
        states = grouped(lambda k, q: kernel.init(k, fmap, params, pose=q, cov=cov0),
                         init_keys, poses)
    else:
        states = grouped(lambda k: kernel.init(k, fmap, params, pose=pose0, cov=cov0),
                         init_keys)

    def update_group(keys_g, states_g, odom_t, r_t):
        # Enough particle chunks for the group's largest active set (an unbatched loop);
        # each seed's numbers are those of its own count (see FilterKernel.update).
        chunks = jnp.max(jax.vmap(kernel.num_chunks)(states_g.active))
        return jax.vmap(lambda k, st: kernel.update(k, st, fmap, params, tables, odom_t, r_t,
                                                    num_chunks=chunks))(keys_g, states_g)

    def body(states, x):
        m, odom_t, r_t, keys_t = x
        branches = [
            lambda s: grouped(lambda st: kernel.follow(st, odom_t), s),
            lambda s: grouped(lambda st: kernel.drop_motion(st, odom_t), s),
            lambda s: grouped(lambda k, st: update_group(k, st, odom_t, r_t), keys_t, s,
                              per_seed=False),
        ]
        return jax.lax.switch(m, branches, states)

    _, infos = jax.lax.scan(body, states, (mode, odom, used, step_keys))
    return jax.tree_util.tree_map(lambda a: jnp.swapaxes(a, 0, 1)[:num_seeds], infos)


_run_jit = jax.jit(run_program, static_argnames=("kernel", "global_init"))


def run_filter_arrays(
    key: jax.Array, filter: Filter, fmap: FilterMap, odom: Any, ranges: Any,
    num_seeds: Any = 30, *, params: FilterParams | None = None, initial_pose: Any = None,
    initial_cov: Any = None, global_localization: bool = False,
) -> Info:
    """The array entry point of :func:`run_filter`.

    Args:
        key: root PRNG key; seed ``i`` uses ``fold_in(key, i)``
            (:mod:`ogm2pgbm_jax.localize.seeds`).
        filter: from :func:`~.pf.amcl` / :func:`~.pf.gmcl`.
        fmap: ``filter.prepare(grid, lidar, T_base_laser)``.
        odom: (T, 3) ``T_odom_base`` at the scans.
        ranges: (T, num_beams) full scans, metres.
        num_seeds: runs: a count (seeds ``0 .. n-1``) or a list of seed indices.
        params: numbers (default ``filter.params``).
        initial_pose, initial_cov: (3,) or (S, 3) (one per seed), and (3, 3), for pose
            tracking (default: the config's).
        global_localization: start without a pose (uniform / SER).

    Returns:
        :class:`~.pf.Info` of (S, T, ...) device arrays.
    """
    if not isinstance(filter, Filter):
        raise ParameterError(f"expected a Filter from amcl() or gmcl(), got "
                             f"{type(filter).__name__}")
    seeds = seed_indices(num_seeds)
    params = filter.params if params is None else params
    odom = np.asarray(odom, np.float32)
    ranges = np.asarray(ranges, np.float32)
    if odom.ndim != 2 or odom.shape[1] != 3 or odom.shape[0] == 0:
        raise ParameterError(f"odometry must have shape (T, 3) with T >= 1, got {odom.shape}")
    if ranges.ndim != 2 or ranges.shape[0] != odom.shape[0]:
        raise ParameterError(f"ranges must have shape (T, B) with one scan per odometry pose, "
                             f"got {ranges.shape} for {odom.shape[0]} poses")
    if ranges.shape[1] != fmap.num_beams:
        raise ParameterError(f"scans have {ranges.shape[1]} beams but the lidar spec has "
                             f"{fmap.num_beams}")
    if not np.isfinite(odom).all():
        raise ParameterError("odometry poses must be finite")
    if global_localization and fmap.free_uv.shape[0] == 0:
        raise MapError("the map has no free cell: global localization needs free space")
    used = ranges[:, np.asarray(fmap.beam_index)]
    pose0 = filter.config.initial_pose if initial_pose is None else initial_pose
    cov0 = filter.config.initial_cov if initial_cov is None else initial_cov
    pose0 = np.asarray(pose0, np.float32)
    pose0 = pose0.reshape(-1) if pose0.size == 3 else pose0
    cov0 = np.asarray(cov0, np.float32)
    if pose0.shape not in ((3,), (len(seeds), 3)) or not np.isfinite(pose0).all():
        raise ParameterError(f"initial pose must be three finite numbers or one such row per "
                             f"seed ({len(seeds)}, 3), got shape {pose0.shape}")
    if cov0.shape != (3, 3) or not np.isfinite(cov0).all():
        raise ParameterError(f"initial covariance must be a finite (3, 3) matrix, got shape "
                             f"{cov0.shape}")
    params = jax.tree_util.tree_map(lambda a: jnp.asarray(a), params)
    keys = seed_keys(key, seeds)
    return _run_jit(filter.kernel, bool(global_localization), keys, fmap, params,
                    jnp.asarray(odom), jnp.asarray(used), jnp.asarray(ranges[0]),
                    jnp.asarray(pose0), jnp.asarray(cov0))


def run_filter(
    key: jax.Array, filter: Filter, grid: OccupancyGrid, sequence: Any, num_seeds: Any = 30,
    *, params: FilterParams | None = None, initial_pose: Any = None, initial_cov: Any = None,
    global_localization: bool = False, fmap: FilterMap | None = None,
) -> RunResult:
    """Run ``filter`` over ``sequence`` in ``grid`` for ``num_seeds`` seeds (one jitted call).

    Args:
        key: root PRNG key (``jax.random.key(seed)``).
        filter: :func:`~.pf.amcl` or :func:`~.pf.gmcl`.
        grid: the map the filter localizes in.
        sequence: scans + odometry (+ ground truth), see the module docstring.
        num_seeds: independent runs: a count (seeds ``0 .. n-1``) or a list of seed indices;
            seed ``i`` runs on ``fold_in(key, i)`` whatever the others.
        params: numbers to use instead of ``filter.params`` (no recompilation).
        initial_pose: (3,) start pose for pose tracking, or (S, 3) one per seed; default:
            the ground truth at the first scan, else the config's ``initial_pose_*``.
        initial_cov: (3, 3); default the config's ``initial_cov_*``.
        global_localization: start from no pose (uniform over free space; SER for GMCL).
        fmap: a prepared map (``filter.prepare(grid, lidar, T_base_laser)``) to reuse.

    Returns:
        :class:`RunResult` with (seeds, time, ...) arrays.
    """
    t0 = time.perf_counter()
    seq = sequence_arrays(sequence)
    if fmap is None:
        fmap = filter.prepare(grid, seq.lidar, seq.T_base_laser)
    if initial_pose is None and not global_localization and seq.ground_truth is not None:
        initial_pose = seq.ground_truth[0]
    info = run_filter_arrays(key, filter, fmap, seq.odom, seq.ranges, num_seeds, params=params,
                             initial_pose=initial_pose, initial_cov=initial_cov,
                             global_localization=global_localization)
    info = jax.tree_util.tree_map(np.asarray, jax.block_until_ready(info))
    return RunResult(
        method=filter.name, sequence=seq.name, stamps=seq.stamps, poses=info.pose,
        covariances=info.covariance, info=info, ground_truth=seq.ground_truth,
        global_localization=bool(global_localization), wall_s=time.perf_counter() - t0,
    )
