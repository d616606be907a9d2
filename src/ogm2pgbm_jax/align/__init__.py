"""Differentiable map alignment: align scans, point sets or whole maps to a target OGM through
a smooth field, with robust losses, multi-start and Levenberg-Marquardt; Scan-vs-BIM
deviation maps."""

from .core import (
    LOSSES,
    AlignResult,
    DeviationMap,
    MapAlignment,
    align_maps,
    align_points,
    deviation_map,
    occupied_points,
    points_loss,
    robust,
    start_grid,
    transform,
)
from .field import Field, distance_target, occupancy_target, sample

__all__ = [
    "LOSSES",
    "AlignResult",
    "DeviationMap",
    "Field",
    "MapAlignment",
    "align_maps",
    "align_points",
    "deviation_map",
    "distance_target",
    "occupancy_target",
    "occupied_points",
    "points_loss",
    "robust",
    "sample",
    "start_grid",
    "transform",
]
