"""Simulator: worlds with Scan-BIM deviations, walking humans, a holonomic robot with LiDAR,
odometry and IMU, and sequence files (own directory format, ROS bags, CARMEN logs).

The chain (each step a module):

* :mod:`.rooms`: rooms and doors of the BIM map;
* :mod:`.world`: ``empty`` / ``reality`` / ``disaster`` worlds from the map and a seed;
* :mod:`.planning`, :mod:`.motion`: the robot's tour of every room among the humans of
  :mod:`.agents`, ground truth at 200 Hz, odometry and IMU;
* :mod:`.scans`: LiDAR scans (JAX ray casting + analytic human cross-sections, noise) and the
  Scan-BIM overlap;
* :mod:`.pipeline`: configuration, the whole chain, the paper's six-sequence suite, preview;
* :mod:`.sequence`: the :class:`Sequence` type and its directory format; :mod:`.bagio` and
  :mod:`.carmen`: ROS bags and CARMEN logs.
"""

from __future__ import annotations

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, globals(), {
    ".agents": ["AgentSpec"],
    ".bagio": ["read_sequence_bag", "write_sequence_bag"],
    ".carmen": ["load_carmen"],
    ".load": ["load_sequence"],
    ".motion": ["RobotSpec"],
    ".odometry": ["OdometryNoise"],
    ".rooms": ["Rooms", "find_rooms"],
    ".scans": ["LidarNoise"],
    ".sequence": ["Sequence", "load_sequence_dir", "read_tum", "save_sequence"],
    ".pipeline": ["SUITE", "SimConfig", "SimResult", "render_preview", "run_suite",
                  "save_simulation", "simulate"],
    ".world": ["WORLDS", "World", "WorldConfig", "make_world"],
})

__all__ = [
    "SUITE",
    "WORLDS",
    "AgentSpec",
    "LidarNoise",
    "OdometryNoise",
    "RobotSpec",
    "Rooms",
    "Sequence",
    "SimConfig",
    "SimResult",
    "World",
    "WorldConfig",
    "find_rooms",
    "load_carmen",
    "load_sequence",
    "load_sequence_dir",
    "make_world",
    "read_sequence_bag",
    "read_tum",
    "render_preview",
    "run_suite",
    "save_sequence",
    "save_simulation",
    "simulate",
    "write_sequence_bag",
]
