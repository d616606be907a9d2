"""Graph-based localization: sliding-window Levenberg-Marquardt scan matching on the PGBM.

* :func:`run_gbl` (pose tracking from perturbed starts) and :func:`run_gmcl_gbl` (GMCL's
  global localization handed off to the GBL) run a whole sequence for many starts / seeds in
  one jitted call and return a :class:`~ogm2pgbm_jax.filters.RunResult` (:mod:`.run`);
* :func:`track_batch` / :func:`track_online`: the sliding-window tracker itself
  (:mod:`.tracker`), one compiled program per :class:`GBLKernel` (static structure) with the
  maps (:class:`GBLMaps`, :func:`prepare_maps`) and the numbers (:class:`GBLParams`) traced
  (:func:`split_config` turns a :class:`GBLConfig` into both); built from the factors'
  residuals (:mod:`.residuals`), the correlative and global scan matchers
  (:mod:`.matching`) and the window's LM solve and local map (:mod:`.window`);
  :func:`make_batch_tracker` / :func:`make_tracker` bind them to a field and a config;
  :func:`levenberg_marquardt`: the batched robust LM solver (:mod:`ogm2pgbm_jax.optim.lm`).
"""

from ..optim import LMInfo, levenberg_marquardt, robust_cost, robust_weight
from .run import (
    GBLRunInfo,
    check_lidar,
    check_map_frame,
    default_gmcl,
    perturbed_starts,
    run_gbl,
    run_gmcl_gbl,
)
from .tracker import (
    BatchInfo,
    Carry,
    GBLConfig,
    GBLKernel,
    GBLMaps,
    GBLParams,
    TrackInfo,
    load_config,
    make_batch_tracker,
    make_tracker,
    node_schedule,
    prepare_maps,
    probability_field,
    scan_points,
    split_config,
    track_batch,
    track_online,
)

__all__ = [
    "BatchInfo",
    "Carry",
    "GBLConfig",
    "GBLKernel",
    "GBLMaps",
    "GBLParams",
    "GBLRunInfo",
    "LMInfo",
    "TrackInfo",
    "check_lidar",
    "check_map_frame",
    "default_gmcl",
    "levenberg_marquardt",
    "load_config",
    "make_batch_tracker",
    "make_tracker",
    "node_schedule",
    "perturbed_starts",
    "prepare_maps",
    "probability_field",
    "robust_cost",
    "robust_weight",
    "run_gbl",
    "run_gmcl_gbl",
    "scan_points",
    "split_config",
    "track_batch",
    "track_online",
]
