"""Seed-axis scale-out of the particle filters: one shard of the seeds per device, across
hosts with ``jax.distributed``.

:func:`run_filter_seeds` runs a filter over a sequence for an explicit list of seed indices.
Seed ``i`` always uses the key ``fold_in(key, i)``, so a seed's run does not depend on how many
seeds are asked for, on which device it lands, or on the order cells are computed in: a
resumed run or a run on more devices gives the same numbers.

The seed axis is split with JAX's own machinery: the seeds' keys are laid out over a 1-D
:class:`jax.sharding.Mesh` of all devices (axis ``"seeds"``) and the filter's scan runs under
``shard_map``, each device scanning its own seeds (no communication: the seeds are
independent), then the poses are gathered.  The seed count is padded once, up to whole
groups of :data:`~ogm2pgbm_jax.filters.runner.SEED_GROUP` seeds per device, with extra keys
whose results are dropped.

Multi-host: every process calls :func:`initialize` (``jax.distributed.initialize`` with the
coordinator address, the number of processes and this process's id; on CPU the gloo
collectives are switched on), then runs the same program; ``jax.devices()`` lists the devices
of all processes, each process feeds its own devices' keys and the results are gathered to
every process.
"""

from __future__ import annotations

import functools
import time
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .._sharding import shard_map
from ..errors import ParameterError
from ..filters.runner import SEED_GROUP
from ..localize.seeds import seed_indices, seed_keys

AXIS = "seeds"


def initialize(coordinator: str, num_processes: int, process_id: int,
               local_device_ids: Sequence[int] | None = None) -> None:
    """Join a multi-process JAX run (one process per host).

    Args:
        coordinator: ``host:port`` of process 0.
        num_processes: processes in all.
        process_id: this process's rank, ``0 .. num_processes - 1``.
        local_device_ids: the devices of this host to use (default all).
    """
    if num_processes < 1 or not 0 <= process_id < num_processes:
        raise ParameterError(f"process id must be in 0..{num_processes - 1} for "
                             f"{num_processes} processes, got {process_id}")
    if ":" not in str(coordinator):
        raise ParameterError(f"coordinator address must be HOST:PORT, got {coordinator!r}")
    try:  # CPU collectives across processes (a no-op setting on GPU / TPU backends)
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    except Exception:  # pragma: no cover - older / newer JAX without the option
        pass
    jax.distributed.initialize(coordinator_address=str(coordinator), num_processes=num_processes,
                               process_id=process_id, local_device_ids=local_device_ids)


def seed_mesh(devices: Sequence[Any] | None = None) -> jax.sharding.Mesh:
    """A 1-D mesh over ``devices`` (default: all devices of all processes)."""
    devs = np.asarray(list(devices) if devices is not None else jax.devices())
    return jax.sharding.Mesh(devs, (AXIS,))


@functools.lru_cache(maxsize=32)
def _sharded_program(kernel, global_init: bool, mesh: jax.sharding.Mesh):
    from jax.sharding import PartitionSpec as P

    from ..filters.runner import run_program

    def body(key_data, *args):
        return run_program(kernel, global_init, jax.random.wrap_key_data(key_data), *args)

    return jax.jit(shard_map(body, mesh, (P(AXIS),) + (P(),) * 7, P(AXIS)))


def _global_keys(key_data: np.ndarray, mesh: jax.sharding.Mesh) -> jax.Array:
    """(S, 2) uint32 key data as one array sharded over ``mesh``; each process fills only
    the shards of its own devices (multi-process aware)."""
    from jax.sharding import NamedSharding
    from jax.sharding import PartitionSpec as P

    data = np.asarray(key_data)
    return jax.make_array_from_callback(data.shape, NamedSharding(mesh, P(AXIS)),
                                        lambda index: data[index])


def _gather(tree):
    """Device arrays (possibly spanning processes) -> numpy on every process."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        return jax.tree_util.tree_map(
            lambda a: np.asarray(multihost_utils.process_allgather(a, tiled=True)), tree)
    return jax.tree_util.tree_map(np.asarray, tree)


def run_filter_seeds(key: jax.Array, filter: Any, grid: Any, sequence: Any, seeds: Sequence[int],
                     *, global_localization: bool = False, initial_pose: Any = None,
                     initial_cov: Any = None, devices: Sequence[Any] | None = None,
                     fmap: Any = None):
    """Run ``filter`` for the seed indices ``seeds``, sharded over ``devices``.

    Same inputs and defaults as :func:`ogm2pgbm_jax.filters.run_filter` (pose tracking starts
    at the ground truth's first pose unless ``initial_pose`` is given), but seed ``i`` uses
    ``fold_in(key, i)`` and the seeds are split over the devices.

    Returns:
        :class:`~ogm2pgbm_jax.filters.RunResult` with one row per entry of ``seeds``.
    """
    from ..filters.pf import Filter
    from ..localize import RunResult, sequence_arrays

    t0 = time.perf_counter()
    if not isinstance(filter, Filter):
        raise ParameterError(f"expected a Filter from amcl() or gmcl(), got "
                             f"{type(filter).__name__}")
    seeds = [int(s) for s in seed_indices(seeds, "seeds")]
    seq = sequence_arrays(sequence)
    if fmap is None:
        fmap = filter.prepare(grid, seq.lidar, seq.T_base_laser)
    if initial_pose is None and not global_localization and seq.ground_truth is not None:
        initial_pose = seq.ground_truth[0]
    params = filter.params
    pose0 = np.asarray(filter.config.initial_pose if initial_pose is None else initial_pose,
                       np.float32).reshape(-1)
    cov0 = np.asarray(filter.config.initial_cov if initial_cov is None else initial_cov,
                      np.float32)
    if pose0.shape != (3,) or not np.isfinite(pose0).all() or cov0.shape != (3, 3):
        raise ParameterError(f"initial pose must be three finite numbers and the covariance "
                             f"(3, 3), got {pose0.shape} and {cov0.shape}")
    odom = np.asarray(seq.odom, np.float32)
    ranges = np.asarray(seq.ranges, np.float32)
    used = ranges[:, np.asarray(fmap.beam_index)]
    mesh = seed_mesh(devices)
    # Padded once, here: every device gets whole groups of SEED_GROUP seeds (the runner's
    # unit, so it pads nothing more); the extra keys' runs are dropped.
    per = mesh.devices.size * SEED_GROUP
    padded = seeds + [max(seeds) + 1 + k for k in range((-len(seeds)) % per)]
    gkeys = _global_keys(np.asarray(jax.random.key_data(seed_keys(key, padded))), mesh)
    params = jax.tree_util.tree_map(lambda a: jnp.asarray(a), params)
    prog = _sharded_program(filter.kernel, bool(global_localization), mesh)
    info = prog(gkeys, fmap, params, jnp.asarray(odom), jnp.asarray(used),
                jnp.asarray(ranges[0]), jnp.asarray(pose0), jnp.asarray(cov0))
    info = _gather(jax.block_until_ready(info))
    info = jax.tree_util.tree_map(lambda a: a[: len(seeds)], info)
    return RunResult(method=filter.name, sequence=seq.name, stamps=seq.stamps, poses=info.pose,
                     covariances=info.covariance, info=info, ground_truth=seq.ground_truth,
                     global_localization=bool(global_localization),
                     wall_s=time.perf_counter() - t0)
