"""BIM (IFC) -> occupancy grid maps, one per storey, and the built-in synthetic building.

``ifc_to_maps(path)`` cuts a model at the LiDAR height above every storey's floor and returns
ROS-style maps in one common frame (:mod:`.convert` explains the method); ``write_maps`` writes
them; ``synthetic_office(path)`` writes the package's own test and demo building.
"""

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, globals(), {
    ".convert": ["LIDAR_HEIGHT", "GridFrame", "IfcMaps", "RampRegion", "SkippedStorey",
                 "StoreyMap", "ifc_to_maps", "merge_maps"],
    ".model": ["DEFAULT_EXCLUDED_CLASSES", "DEFAULT_OBSTACLE_CLASSES", "IfcModelError", "Storey"],
    ".output": ["render_preview", "write_maps"],
    ".synthetic": ["SyntheticPlan", "synthetic_office", "synthetic_office_plan"],
})


__all__ = [
    "DEFAULT_EXCLUDED_CLASSES",
    "DEFAULT_OBSTACLE_CLASSES",
    "LIDAR_HEIGHT",
    "GridFrame",
    "IfcMaps",
    "IfcModelError",
    "RampRegion",
    "SkippedStorey",
    "Storey",
    "StoreyMap",
    "SyntheticPlan",
    "ifc_to_maps",
    "merge_maps",
    "render_preview",
    "synthetic_office",
    "synthetic_office_plan",
    "write_maps",
]
