"""Simulator: worlds with Scan-BIM deviations, walking humans, a holonomic robot with LiDAR,
odometry and IMU, and sequence files (own directory format, ROS bags, CARMEN logs).

The chain (each step a module):

* :mod:`.rooms`: rooms and doors of the BIM map;
* :mod:`.world`: ``empty`` / ``reality`` / ``disaster`` worlds from the map and a seed;
* :mod:`.planning`, :mod:`.motion`: the robot's tour of every room among the humans of
  :mod:`.agents`, ground truth at 200 Hz, odometry and IMU;
* :mod:`.scans`: LiDAR scans (JAX ray casting + analytic human cross-sections, noise) and the
  Scan-BIM overlap;
* :mod:`.simulate`: configuration, the whole chain, the paper's six-sequence suite, preview;
* :mod:`.sequence`: the :class:`Sequence` type and its directory format; :mod:`.bagio` and
  :mod:`.carmen`: ROS bags and CARMEN logs.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ..errors import ParameterError
from .agents import AgentSpec
from .bagio import read_sequence_bag, write_sequence_bag
from .carmen import load_carmen
from .motion import OdometryNoise, RobotSpec
from .rooms import Rooms, find_rooms
from .scans import LidarNoise
from .sequence import Sequence, load_sequence_dir, read_tum, save_sequence
from .simulate import (
    SUITE,
    SimConfig,
    SimResult,
    render_preview,
    run_suite,
    save_simulation,
    simulate,
)
from .world import WORLDS, World, WorldConfig, make_world

_CARMEN_SUFFIXES = (".log", ".clf", ".gz", ".txt")


def load_sequence(path: str | os.PathLike, **options: Any) -> Sequence:
    """Load a sequence from a sequence directory (``meta.yaml``), a ROS 1 ``.bag``, a ROS 2
    bag directory (``metadata.yaml``) or a CARMEN log (``.log``, ``.clf``, ``.gz``).

    ``options`` go to :func:`read_sequence_bag` (topic and frame names) or
    :func:`load_carmen` (``max_range``).
    """
    path = Path(path)
    if not path.exists():
        raise ParameterError(f"{path}: no such sequence, bag or log")
    if path.is_dir():
        if (path / "meta.yaml").is_file():
            if options:
                raise ParameterError(f"{path}: a sequence directory takes no options, got "
                                     f"{sorted(options)}")
            return load_sequence_dir(path)
        if (path / "metadata.yaml").is_file():
            return read_sequence_bag(path, **options)
        raise ParameterError(f"{path}: neither a sequence directory (meta.yaml) nor a ROS 2 bag "
                             "(metadata.yaml)")
    if path.suffix.lower() == ".bag":
        return read_sequence_bag(path, **options)
    if path.suffix.lower() in _CARMEN_SUFFIXES:
        return load_carmen(path, **options)
    raise ParameterError(f"{path}: unknown sequence format (expected a sequence directory, a "
                         ".bag, a ROS 2 bag directory or a CARMEN .log/.clf/.gz)")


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
