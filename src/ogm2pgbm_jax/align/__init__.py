"""Differentiable map alignment: align scans, point sets or whole maps to a target OGM through
a smooth field, with robust losses, multi-start and Levenberg-Marquardt; Scan-vs-BIM
deviation maps."""

from .core import (
    LOSSES,
    SOURCE_POINTS,
    AlignResult,
    DeviationMap,
    MapAlignment,
    align_maps,
    align_points,
    deviation_map,
    face_points,
    occupied_points,
    points_loss,
    robust,
    start_grid,
    transform,
)
from ..maps.field import Field, distance_target, occupancy_target, sample, surface_distance_target
from .sensor import SensorFit, SensorModel, fit_sensor_model, sequence_log_likelihood

__all__ = [
    "LOSSES",
    "SOURCE_POINTS",
    "AlignResult",
    "DeviationMap",
    "Field",
    "SensorFit",
    "SensorModel",
    "MapAlignment",
    "align_maps",
    "align_points",
    "deviation_map",
    "distance_target",
    "face_points",
    "fit_sensor_model",
    "occupancy_target",
    "occupied_points",
    "points_loss",
    "robust",
    "sample",
    "sequence_log_likelihood",
    "start_grid",
    "surface_distance_target",
    "transform",
]
