"""2D LiDAR specification (the geometry of a scan, as sensor_msgs/LaserScan describes it)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..configfiles import from_mapping, unknown_name
from ..errors import ParameterError


@dataclass(frozen=True)
class LidarSpec:
    """Beam geometry and range limits of a planar LiDAR.

    Beam ``i`` points at ``angle_min + i * angle_increment`` in the sensor frame (x forward,
    counter-clockwise positive), ``i = 0 .. num_beams - 1``, exactly as in a LaserScan.
    The default is the Hokuyo UST-10LX of the simulated robot: 270 deg, 0.25 deg steps
    (1081 beams), 0.06 .. 10 m, 40 Hz.
    """

    num_beams: int = 1081
    angle_min: float = -math.radians(135.0)
    angle_increment: float = math.radians(0.25)
    range_min: float = 0.06
    range_max: float = 10.0
    scan_time: float = 1.0 / 40.0
    name: str = "hokuyo_ust10lx"

    def __post_init__(self) -> None:
        if not isinstance(self.num_beams, (int, np.integer)) or self.num_beams < 1:
            raise ParameterError(f"lidar num_beams must be a positive integer, got {self.num_beams!r}")
        for field in ("angle_min", "angle_increment", "range_min", "range_max", "scan_time"):
            value = getattr(self, field)
            if not isinstance(value, (int, float, np.floating)) or not math.isfinite(value):
                raise ParameterError(f"lidar {field} must be a finite number, got {value!r}")
        if not self.range_max > 0:
            raise ParameterError(f"lidar range_max must be > 0 metres, got {self.range_max!r}")
        if not 0 <= self.range_min < self.range_max:
            raise ParameterError(
                f"lidar range_min must be in [0, range_max = {self.range_max}), got {self.range_min!r}"
            )
        if self.num_beams > 1 and not self.angle_increment > 0:
            raise ParameterError(
                f"lidar angle_increment must be > 0 rad, got {self.angle_increment!r}"
            )
        if (self.num_beams - 1) * self.angle_increment > 2 * math.pi + 1e-9:
            raise ParameterError(
                f"lidar field of view ({self.num_beams} beams x {self.angle_increment} rad) "
                "exceeds 360 deg"
            )
        object.__setattr__(self, "num_beams", int(self.num_beams))

    @classmethod
    def from_fov(
        cls, num_beams: int, fov_deg: float, range_max: float, range_min: float = 0.0, **kw: Any
    ) -> LidarSpec:
        """Beams spread evenly over ``fov_deg`` centred on the x axis; a full circle
        (360 deg) does not repeat its first beam."""
        if not isinstance(num_beams, (int, np.integer)) or num_beams < 1:
            raise ParameterError(f"lidar num_beams must be a positive integer, got {num_beams!r}")
        if not 0 < fov_deg <= 360:
            raise ParameterError(f"lidar fov must be in (0, 360] degrees, got {fov_deg!r}")
        fov = math.radians(fov_deg)
        if fov_deg >= 360:
            inc = fov / num_beams
        else:
            inc = fov / (num_beams - 1) if num_beams > 1 else 0.0
        return cls(int(num_beams), -fov / 2, inc, range_min, range_max, **kw)

    @property
    def angle_max(self) -> float:
        return self.angle_min + (self.num_beams - 1) * self.angle_increment

    @property
    def angles(self) -> np.ndarray:
        """(B,) float64 beam angles, radians."""
        return self.angle_min + self.angle_increment * np.arange(self.num_beams)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "lidar") -> LidarSpec:
        """From a mapping of the fields, or of ``num_beams``, ``fov_deg``, ``range_max``,
        ``range_min`` and the rest (:meth:`from_fov`)."""
        if isinstance(d, dict) and "fov_deg" in d:
            known = set(cls.__dataclass_fields__) | {"fov_deg"}
            for k in d:
                if k not in known:
                    raise unknown_name(k, known, where, "lidar field")
            rest = {k: v for k, v in d.items() if k not in ("fov_deg", "num_beams", "range_max",
                                                            "range_min", "angle_min",
                                                            "angle_increment")}
            return cls.from_fov(d.get("num_beams", cls.num_beams), d["fov_deg"],
                                d.get("range_max", cls.range_max), d.get("range_min", 0.0), **rest)
        return from_mapping(cls, d, where, "lidar field")

HOKUYO_UST10LX = LidarSpec()
# The reference implementation's laser: 360 beams at 1 deg, 10 m.
REFERENCE_360 = LidarSpec.from_fov(360, 360.0, 10.0, name="reference_360")
