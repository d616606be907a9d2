"""ogm2pgbm_jax: BIM models -> occupancy grid maps -> pose-graph maps, and fast JAX
localization in them.  This module only re-exports the public API; each name loads its
subsystem on first use (``import ogm2pgbm_jax`` itself imports nothing heavy)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from ._version import __version__

from ._lazy import lazy_exports
from .errors import MapError, Ogm2PgbmError, ParameterError

_SUBPACKAGES = ("align", "bim", "configfiles", "eval", "filters", "gbl", "localize", "mapping",
                "maps", "optim", "pgbm", "se2", "sensors", "sim")
__getattr__, __dir__ = lazy_exports(__name__, globals(), {
    ".maps": ["OccupancyGrid", "builtin_map", "distance_field", "grid_to_world", "load_map",
              "save_map", "world_to_grid"],
    ".bim": ["LIDAR_HEIGHT", "IfcMaps", "StoreyMap", "ifc_to_maps", "synthetic_office"],
    ".pgbm": ["PgbmConfig", "PoseGraphMap", "Submap", "load_pgbm", "ogm_to_pgbm", "save_pgbm"],
    ".sensors": ["RayCastMap", "cast_rays", "cast_rays_sharded", "ray_cast_map"],
    ".sensors.lidar": ["LidarSpec"],
    ".sim": ["Sequence", "SimConfig", "load_sequence", "save_sequence", "simulate"],
    ".filters": ["amcl", "gmcl", "run_filter"],
    ".gbl": ["run_gbl", "run_gmcl_gbl"],
    ".mapping": ["map_from_scans"],
    ".configfiles": ["config_path", "list_configs"],
}, submodules=_SUBPACKAGES)

__all__ = sorted({"__version__", "MapError", "Ogm2PgbmError", "ParameterError",
                  *(n for n in __dir__() if not n.startswith("_")), *_SUBPACKAGES}
                 - {"TYPE_CHECKING", "annotations", "lazy_exports"})

if TYPE_CHECKING:  # what the names are, for type checkers and editors
    from . import (align, bim, configfiles, eval, filters, gbl, localize, mapping, maps, optim,
                   pgbm, se2, sensors, sim)
    from .bim import LIDAR_HEIGHT, IfcMaps, StoreyMap, ifc_to_maps, synthetic_office
    from .configfiles import config_path, list_configs
    from .filters import amcl, gmcl, run_filter
    from .gbl import run_gbl, run_gmcl_gbl
    from .mapping import map_from_scans
    from .maps import (OccupancyGrid, builtin_map, distance_field, grid_to_world, load_map,
                       save_map, world_to_grid)
    from .pgbm import PgbmConfig, PoseGraphMap, Submap, load_pgbm, ogm_to_pgbm, save_pgbm
    from .sensors import RayCastMap, cast_rays, cast_rays_sharded, ray_cast_map
    from .sensors.lidar import LidarSpec
    from .sim import Sequence, SimConfig, load_sequence, save_sequence, simulate
