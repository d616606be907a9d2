"""ogm2pgbm_jax: BIM models -> occupancy grid maps -> pose-graph maps, and fast JAX
localization in them.  This module only re-exports the public API."""

from __future__ import annotations

__version__ = "0.1.0"  # first: submodules read it while the package initialises

from .errors import MapError, Ogm2PgbmError, ParameterError
from .maps import (
    OccupancyGrid,
    builtin_map,
    distance_field,
    grid_to_world,
    load_map,
    save_map,
    world_to_grid,
)
from . import se2
from .bim import LIDAR_HEIGHT, IfcMaps, StoreyMap, ifc_to_maps, synthetic_office
from .pgbm import PgbmConfig, PoseGraphMap, Submap, load_pgbm, ogm_to_pgbm, save_pgbm
from .sensors import RayCastMap, cast_rays, cast_rays_sharded, ray_cast_map
from .sensors.lidar import LidarSpec
from .sim import Sequence, SimConfig, load_sequence, save_sequence, simulate
from . import eval, filters, sim
from .filters import amcl, gmcl, run_filter


__all__ = [
    "run_filter",
    "gmcl",
    "amcl",
    "sim",
    "filters",
    "eval",
    "simulate",
    "save_sequence",
    "load_sequence",
    "SimConfig",
    "Sequence",
    "IfcMaps",
    "LIDAR_HEIGHT",
    "StoreyMap",
    "ifc_to_maps",
    "synthetic_office",
    "LidarSpec",
    "MapError",
    "OccupancyGrid",
    "Ogm2PgbmError",
    "ParameterError",
    "PgbmConfig",
    "PoseGraphMap",
    "RayCastMap",
    "Submap",
    "__version__",
    "builtin_map",
    "cast_rays",
    "cast_rays_sharded",
    "distance_field",
    "grid_to_world",
    "load_map",
    "load_pgbm",
    "ogm_to_pgbm",
    "ray_cast_map",
    "save_map",
    "save_pgbm",
    "se2",
    "world_to_grid",
]
