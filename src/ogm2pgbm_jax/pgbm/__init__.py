"""OGM -> pose-graph-based map (PGBM): coverage path, simulated scans, submaps, constraints,
and the files: native ``.pgbm``, Cartographer ``.pbstream``, ROS bags."""

from .builder import PgbmConfig, ogm_to_pgbm, seen_cells, simulate_scans
from .io import load_pgbm, save_pgbm
from .pbstream import PbstreamData, read_pbstream, write_pbstream
from .render import submaps_to_grid
from .model import CONSTRAINT_KINDS, INTER_SUBMAP, INTRA_SUBMAP, PoseGraphMap, Submap
from .rosbag import read_bag_scans, write_bag

__all__ = [
    "CONSTRAINT_KINDS",
    "INTER_SUBMAP",
    "INTRA_SUBMAP",
    "PbstreamData",
    "PgbmConfig",
    "PoseGraphMap",
    "Submap",
    "load_pgbm",
    "ogm_to_pgbm",
    "read_bag_scans",
    "read_pbstream",
    "save_pgbm",
    "seen_cells",
    "simulate_scans",
    "submaps_to_grid",
    "write_bag",
    "write_pbstream",
]
