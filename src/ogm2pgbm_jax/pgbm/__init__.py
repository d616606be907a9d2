"""OGM -> pose-graph-based map (PGBM)."""

from .model import CONSTRAINT_KINDS, INTER_SUBMAP, INTRA_SUBMAP, PoseGraphMap, Submap

__all__ = ["CONSTRAINT_KINDS", "INTER_SUBMAP", "INTRA_SUBMAP", "PoseGraphMap", "Submap"]
