"""Sensors: ray casting (more models arrive with the localization issues)."""

from .raycast import RayCastMap, cast_rays, cast_rays_sharded, ray_cast_map

__all__ = ["RayCastMap", "cast_rays", "cast_rays_sharded", "ray_cast_map"]
