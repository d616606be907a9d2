"""Occupancy grids: the map type, the world <-> grid transform, ROS map IO, distance fields."""

from .builtin import builtin_map
from .distance import clearance_field, distance_field
from .grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, grid_to_world, world_to_grid
from .io import load_map, read_map_yaml, save_map

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "OccupancyGrid",
    "builtin_map",
    "clearance_field",
    "distance_field",
    "grid_to_world",
    "load_map",
    "read_map_yaml",
    "save_map",
    "world_to_grid",
]
