"""The pose-graph-based map (PGBM): nodes, submaps and constraints, all poses known.

Frames: every pose here is in the **map frame** of the source occupancy grid (x, y in metres,
yaw in radians), which also serves as each trajectory's local frame.  A submap's probability
grid is axis-aligned in that frame (as Cartographer's 2D submaps are in their local frame).

Arrays follow the "struct of arrays" layout so whole graphs go to numpy / JAX at once:
node ``i`` is ``node_poses[i]``, ``node_ranges[i]`` ...; submaps are a tuple of
:class:`Submap`; constraint ``k`` ties ``constraint_node[k]`` to ``constraint_submap[k]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..sensors.lidar import LidarSpec

INTRA_SUBMAP = 0
INTER_SUBMAP = 1
CONSTRAINT_KINDS = {INTRA_SUBMAP: "INTRA_SUBMAP", INTER_SUBMAP: "INTER_SUBMAP"}

# Cartographer's probability limits for 2D probability grids.
MIN_PROBABILITY = 0.1
MAX_PROBABILITY = 0.9

# 2020-09-13T12:26:40Z: the recording start of every built map unless told otherwise.
DEFAULT_START_TIME = 1_600_000_000.0


@dataclass(frozen=True, eq=False)
class Submap:
    """One probability grid and the pose of its frame.

    Attributes:
        pose: (3,) local pose of the submap (Cartographer 2D: the position of the first range
            data inserted, yaw 0).
        resolution: metres per cell.
        grid_origin: (2,) map-frame (x, y) of the lower-left corner of cell (0, 0).
        probability: (H, W) float32 hit probability in [0.1, 0.9]; NaN = unknown.  Row 0 is the
            lowest y (ROS convention).
        num_range_data: how many scans were inserted.
        finished: no more scans will be inserted.
        trajectory: id of the trajectory that built it.
    """

    pose: np.ndarray
    resolution: float
    grid_origin: np.ndarray
    probability: np.ndarray
    num_range_data: int
    finished: bool
    trajectory: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "pose", np.asarray(self.pose, np.float64).reshape(3))
        object.__setattr__(self, "grid_origin", np.asarray(self.grid_origin, np.float64).reshape(2))
        p = np.asarray(self.probability, np.float32)
        if p.ndim != 2:
            raise ParameterError(f"submap probability must be 2-D, got shape {p.shape}")
        object.__setattr__(self, "probability", p)
        if not self.resolution > 0:
            raise ParameterError(f"submap resolution must be > 0, got {self.resolution!r}")

    @property
    def shape(self) -> tuple[int, int]:
        return self.probability.shape  # type: ignore[return-value]

    @property
    def known(self) -> np.ndarray:
        return ~np.isnan(self.probability)

    def occupied(self, threshold: float = 0.5) -> np.ndarray:
        """(H, W) bool: known cells with probability above ``threshold``."""
        with np.errstate(invalid="ignore"):
            return self.probability > threshold

    def cell_centers_xy(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        r = self.resolution
        return np.stack([self.grid_origin[0] + (cols + 0.5) * r,
                         self.grid_origin[1] + (rows + 0.5) * r], axis=-1)

    def equals(self, other: Submap) -> bool:
        return (
            np.array_equal(self.pose, other.pose)
            and self.resolution == other.resolution
            and np.array_equal(self.grid_origin, other.grid_origin)
            and np.array_equal(self.probability, other.probability, equal_nan=True)
            and self.num_range_data == other.num_range_data
            and self.finished == other.finished
            and self.trajectory == other.trajectory
        )


@dataclass(frozen=True, eq=False)
class PoseGraphMap:
    """A pose-graph-based map made from an occupancy grid.

    Attributes:
        lidar: the scan geometry of every node.
        node_poses: (N, 3) float64 sensor poses in the map frame.
        node_ranges: (N, B) float32 ranges (metres; ``lidar.range_max`` where nothing was hit).
        node_stamps: (N,) float64 seconds since the start of the recording.
        node_trajectory: (N,) int32 trajectory id of each node.
        submaps: the submaps, in creation order over all trajectories.
        constraint_submap, constraint_node: (M,) int32 indices into ``submaps`` / the nodes.
        constraint_pose: (M, 3) float64 pose of the node in the submap frame
            (``between(submap.pose, node_pose)``).
        constraint_kind: (M,) int8, :data:`INTRA_SUBMAP` or :data:`INTER_SUBMAP`.
        constraint_weight: (M, 2) float64 translation and rotation weights.
        path: (K, 3) the coverage path the robot drove (map frame), denser than the nodes.
        path_trajectory: (K,) int32 trajectory of each path point.
        source: metadata of the source map and of the build (JSON-serialisable).
        start_time: Unix time (seconds) of ``node_stamps == 0``, used by the exports (ROS bag
            stamps, Cartographer timestamps).  Fixed by default so files are reproducible.
    """

    lidar: LidarSpec
    node_poses: np.ndarray
    node_ranges: np.ndarray
    node_stamps: np.ndarray
    node_trajectory: np.ndarray
    submaps: tuple[Submap, ...]
    constraint_submap: np.ndarray
    constraint_node: np.ndarray
    constraint_pose: np.ndarray
    constraint_kind: np.ndarray
    constraint_weight: np.ndarray
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    path_trajectory: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    source: dict[str, Any] = field(default_factory=dict)
    start_time: float = DEFAULT_START_TIME

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "node_poses", np.asarray(self.node_poses, np.float64).reshape(-1, 3))
        n = len(self.node_poses)
        beams = -1 if n else self.lidar.num_beams
        set_(self, "node_ranges", np.asarray(self.node_ranges, np.float32).reshape(n, beams))
        set_(self, "node_stamps", np.asarray(self.node_stamps, np.float64).reshape(n))
        set_(self, "node_trajectory", np.asarray(self.node_trajectory, np.int32).reshape(n))
        set_(self, "submaps", tuple(self.submaps))
        set_(self, "constraint_submap", np.asarray(self.constraint_submap, np.int32).reshape(-1))
        m = len(self.constraint_submap)
        set_(self, "constraint_node", np.asarray(self.constraint_node, np.int32).reshape(m))
        set_(self, "constraint_pose", np.asarray(self.constraint_pose, np.float64).reshape(m, 3))
        set_(self, "constraint_kind", np.asarray(self.constraint_kind, np.int8).reshape(m))
        set_(self, "constraint_weight", np.asarray(self.constraint_weight, np.float64).reshape(m, 2))
        set_(self, "path", np.asarray(self.path, np.float64).reshape(-1, 3))
        set_(self, "path_trajectory",
             np.asarray(self.path_trajectory, np.int32).reshape(len(self.path)))
        if self.node_ranges.shape[1] != self.lidar.num_beams and n:
            raise ParameterError(
                f"node_ranges has {self.node_ranges.shape[1]} beams, lidar spec {self.lidar.num_beams}"
            )
        if m and (self.constraint_submap.max() >= len(self.submaps)
                  or self.constraint_node.max() >= n or min(self.constraint_submap.min(),
                                                            self.constraint_node.min()) < 0):
            raise ParameterError("constraint indices out of range of the nodes / submaps")

    # ------------------------------------------------------------------ summaries
    @property
    def num_nodes(self) -> int:
        return len(self.node_poses)

    @property
    def num_trajectories(self) -> int:
        ids = set(np.unique(self.node_trajectory).tolist())
        ids |= {s.trajectory for s in self.submaps}
        return len(ids)

    def constraint_counts(self) -> dict[str, int]:
        return {name: int((self.constraint_kind == k).sum()) for k, name in CONSTRAINT_KINDS.items()}

    def path_length(self) -> float:
        """Metres driven along the coverage path (all trajectories)."""
        if len(self.path) < 2:
            return 0.0
        same = self.path_trajectory[1:] == self.path_trajectory[:-1]
        steps = np.linalg.norm(np.diff(self.path[:, :2], axis=0), axis=1)
        return float(steps[same].sum())

    def equals(self, other: PoseGraphMap) -> bool:
        """Exact equality of every array, submap and field."""
        arrays = ("node_poses", "node_ranges", "node_stamps", "node_trajectory",
                  "constraint_submap", "constraint_node", "constraint_pose", "constraint_kind",
                  "constraint_weight", "path", "path_trajectory")
        return (
            self.lidar == other.lidar
            and all(np.array_equal(getattr(self, a), getattr(other, a), equal_nan=True)
                    for a in arrays)
            and len(self.submaps) == len(other.submaps)
            and all(a.equals(b) for a, b in zip(self.submaps, other.submaps))
            and self.source == other.source
            and self.start_time == other.start_time
        )
