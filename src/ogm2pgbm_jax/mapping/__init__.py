"""Occupancy grid maps from scans at known poses (a reference map of a real log):
:func:`map_from_scans` (log-odds beam traversal, a JAX kernel) and the ``mapping`` command."""

from __future__ import annotations

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, globals(), {
    ".build": ["ScanMap", "endpoint_alignment", "map_from_scans"],
    ".defaults": ["DEFAULT_MAX_RANGE"],
    ".kernel": ["beam_counts", "occupancy_from_counts"],
})
__all__ = ["DEFAULT_MAX_RANGE", "ScanMap", "beam_counts", "endpoint_alignment", "map_from_scans",
           "occupancy_from_counts"]
