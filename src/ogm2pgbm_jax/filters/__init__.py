"""Particle-filter localization in JAX: AMCL (nav2_amcl) and GMCL, many seeds in one call.

::

    import jax, ogm2pgbm_jax as og
    from ogm2pgbm_jax import filters

    f = filters.amcl("amcl_paper")     # a built-in config, or a nav2 / ROS 1 file; gmcl(...) too
    res = filters.run_filter(jax.random.key(0), f, grid, sequence, num_seeds=30)
    res.poses            # (30, T, 3) estimated T_map_base at every scan
    res.metrics()        # APE RMSE and convergence per seed (metrics.json layout)

    fmap = f.prepare(grid, lidar)                       # or step by step:
    state = f.init(key, fmap, f.params, pose=(x, y, yaw))
    state, info = f.step(key, state, fmap, f.params, odom_pose, ranges)

Modules: :mod:`.motion` (odometry models), :mod:`.sensor` (laser models), :mod:`.resampling`,
:mod:`.core` (log-weights, KLD, recovery, estimates, gating), :mod:`.energy` (GMCL's SER),
:mod:`.gmcl_filters` (GMCL's optimal and intelligent filters),
:mod:`.pf` (the step, ``amcl`` / ``gmcl``), :mod:`.runner` (``run_filter``), :mod:`.config`
(nav2 / ROS 1 parameter files), :mod:`.synthetic` (small test sequences).
"""

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, globals(), {
    ".config": ["GMCL_DEFAULTS", "FilterConfig", "FilterParams"],
    ".motion": ["MOTION_MODELS", "sample_odometry"],
    ".pf": ["Filter", "FilterKernel", "FilterMap", "FilterState", "Info", "amcl", "gmcl",
            "make_filter"],
    ".resampling": ["RESAMPLERS", "multinomial", "residual", "stratified", "systematic"],
    ".runner": ["run_filter", "run_filter_arrays"],
    "..localize": ["RunResult", "sequence_arrays"],
    ".sensor": ["LASER_MODELS"],
})


__all__ = [
    "GMCL_DEFAULTS",
    "LASER_MODELS",
    "MOTION_MODELS",
    "RESAMPLERS",
    "Filter",
    "FilterConfig",
    "FilterKernel",
    "FilterMap",
    "FilterParams",
    "FilterState",
    "Info",
    "RunResult",
    "amcl",
    "gmcl",
    "make_filter",
    "multinomial",
    "residual",
    "run_filter",
    "run_filter_arrays",
    "sample_odometry",
    "sequence_arrays",
    "stratified",
    "systematic",
]
