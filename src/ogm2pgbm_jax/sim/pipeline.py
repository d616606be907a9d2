"""Simulated sequences: world -> robot route -> humans -> motion -> odometry -> scans.

:func:`simulate` runs the whole chain for one :class:`SimConfig` and returns a
:class:`SimResult` (the :class:`~.sequence.Sequence` plus what produced it);
:func:`save_simulation` writes it as a sequence directory with, beside the files of
:func:`~.sequence.save_sequence`:

* ``map.yaml`` / ``map.pgm``: the BIM map the world was generated from;
* ``world.yaml`` / ``world.pgm``: what the LiDAR saw (the grid the scans were cast in);
* ``world_solid.yaml`` / ``world_solid.pgm``: what stopped the robot (adds glass and the
  parts of furniture above the scan plane);
* ``agents.npz`` (with humans): ``stamps`` (the scan stamps), ``xy`` (S, A, 2), ``yaw``
  (S, A), ``phase`` (S, A) of every human at every scan.

:data:`SUITE` lists the paper's six sequences (worlds 1 empty, 2 reality, 3 disaster; x-1
without, x-2 with humans); :func:`run_suite` writes them into ``<dir>/<name>/``.  A sequence
of world ``w`` and seed ``s`` is generated in the same world, with or without humans.

Randomness: the world, the humans, the odometry noise and the scan noise each draw from
their own stream derived from ``seed``; the same configuration gives identical files.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import se2
from .._version import __version__
from ..configfiles import from_mapping, read_config
from ..errors import ParameterError
from ..maps.grid import OccupancyGrid
from ..maps.io import save_map
from ..sensors.lidar import HOKUYO_UST10LX, LidarSpec
from .agents import AGENT_MODES, AgentPlan, AgentSpec, agent_shapes, plan_agents
from .motion import Motion, RobotRoute, RobotSpec, simulate_motion
from .odometry import OdometryNoise, synthesize_odometry
from .scans import DEFAULT_CHUNK, LidarNoise, overlap_map, simulate_scans
from .sequence import Sequence, make_sequence_dir, save_sequence, write_npz
from .world import WORLDS, World, WorldConfig, make_world, overlap_mask, world_summary

# name, world, with humans
SUITE = (
    ("1-1", "empty", False), ("1-2", "empty", True),
    ("2-1", "reality", False), ("2-2", "reality", True),
    ("3-1", "disaster", False), ("3-2", "disaster", True),
)
#: Humans in the suite's x-2 sequences: 5 walking to their room's exit in worlds 1 and 2,
#: 6 faster ones heading for the main door in world 3.
SUITE_AGENTS = {"empty": (5, "exit"), "reality": (5, "exit"), "disaster": (6, "evacuate")}
DEFAULT_START_TIME = 1_700_000_000
_SCAN_STREAM = 0x5C
OVERLAP_TOLERANCE = 0.10


@dataclass(frozen=True)
class SimConfig:
    """Everything a simulated sequence depends on (units: metres, seconds, radians).

    Attributes:
        world: one of ``empty``, ``reality``, ``disaster``.
        num_agents: walking humans.
        agent_mode: ``auto`` (``evacuate`` in ``disaster``, else ``exit``), ``exit`` or
            ``evacuate``.
        duration: seconds (> 0).
        seed: integer >= 0.
        rate: simulation (ground-truth) rate in Hz; must be a multiple of the LiDAR, odometry
            and IMU rates.
        lidar, lidar_noise: the scanner (default Hokuyo UST-10LX, 40 Hz) and its noise.
        robot, odometry, agents, world_config: see their classes.
        T_base_laser: the LiDAR's pose on the base.
        start_time: Unix time of stamp 0 (whole seconds).
        chunk: scans per ray-casting call (tuning only).
    """

    world: str = "empty"
    num_agents: int = 0
    agent_mode: str = "auto"
    duration: float = 120.0
    seed: int = 0
    rate: float = 200.0
    lidar: LidarSpec = HOKUYO_UST10LX
    lidar_noise: LidarNoise = field(default_factory=LidarNoise)
    robot: RobotSpec = field(default_factory=RobotSpec)
    odometry: OdometryNoise = field(default_factory=OdometryNoise)
    agents: AgentSpec = field(default_factory=AgentSpec)
    world_config: WorldConfig = field(default_factory=WorldConfig)
    T_base_laser: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_time: int = DEFAULT_START_TIME
    chunk: int = DEFAULT_CHUNK

    def __post_init__(self) -> None:
        if self.world not in WORLDS:
            raise ParameterError(f"unknown world {self.world!r}; expected one of "
                                 f"{', '.join(WORLDS)}")
        if self.agent_mode not in ("auto",) + AGENT_MODES:
            raise ParameterError(f"agent mode must be auto, exit or evacuate, got "
                                 f"{self.agent_mode!r}")
        d = self.duration
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) \
                or d <= 0:
            raise ParameterError(f"duration must be a number of seconds > 0, got {d!r}")
        for name in ("num_agents", "seed", "start_time", "chunk"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0 \
                    or (name == "chunk" and v < 1):
                raise ParameterError(f"{name} must be an integer >= {int(name == 'chunk')}, "
                                     f"got {v!r}")
        if not (isinstance(self.rate, (int, float)) and self.rate > 0):
            raise ParameterError(f"rate must be > 0 Hz, got {self.rate!r}")
        for what, hz in (("LiDAR", 1.0 / self.lidar.scan_time), ("odometry", self.odometry.rate),
                         ("IMU", self.odometry.imu_rate)):
            q = self.rate / hz
            if abs(q - round(q)) > 1e-6 or round(q) < 1:
                raise ParameterError(f"simulation rate {self.rate:g} Hz must be a multiple of the "
                                     f"{what} rate {hz:g} Hz")
        tbl = tuple(float(v) for v in self.T_base_laser)
        if len(tbl) != 3 or not all(math.isfinite(v) for v in tbl):
            raise ParameterError(f"T_base_laser must be three finite numbers, got "
                                 f"{self.T_base_laser!r}")
        object.__setattr__(self, "T_base_laser", tbl)

    @property
    def resolved_agent_mode(self) -> str:
        if self.agent_mode != "auto":
            return self.agent_mode
        return "evacuate" if self.world == "disaster" else "exit"

    def replace(self, **changes: Any) -> SimConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return {
            "world": self.world, "num_agents": self.num_agents, "agent_mode": self.agent_mode,
            "duration": self.duration, "seed": self.seed, "rate": self.rate,
            "lidar": self.lidar.to_dict(), "lidar_noise": self.lidar_noise.to_dict(),
            "robot": self.robot.to_dict(), "odometry": self.odometry.to_dict(),
            "agents": self.agents.to_dict(), "world_config": self.world_config.to_dict(),
            "T_base_laser": list(self.T_base_laser), "start_time": self.start_time,
            "chunk": self.chunk,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "config") -> SimConfig:
        return from_mapping(cls, d, where, "simulation field")

    @classmethod
    def from_yaml(cls, path: str | os.PathLike) -> SimConfig:
        """Read a YAML file of these fields, or a built-in config by name (``"sim"``)."""
        path, data = read_config(path, "simulation config")
        return cls.from_dict(data or {}, where=str(path))


@dataclass(frozen=True, eq=False)
class SimResult:
    """A simulated sequence and what produced it.

    Attributes:
        sequence: the sensor data and ground truth.
        world: the world it was simulated in.
        motion: ground truth and the humans at the simulation rate.
        agents: the humans' walks.
        scan_steps: (S,) index of each scan's instant in ``motion``.
        overlap: the sequence's Scan-BIM overlap.
        timings: seconds per stage (not written to any file: they differ run to run).
    """

    sequence: Sequence
    world: World
    motion: Motion
    agents: AgentPlan
    scan_steps: np.ndarray
    overlap: float
    timings: dict[str, float]
    config: SimConfig


def _stage(timings: dict[str, float], name: str, t0: float) -> float:
    now = time.perf_counter()
    timings[name] = timings.get(name, 0.0) + now - t0
    return now


def simulate(bim: OccupancyGrid, config: SimConfig | None = None, *, map_name: str = "map",
             world: World | None = None, name: str | None = None,
             progress: Callable[[str, float], None] | None = None) -> SimResult:
    """Simulate one sequence in the world ``config.world`` generated from ``bim``.

    Args:
        bim: the BIM map.
        config: what to simulate (default :class:`SimConfig`).
        map_name: the map's name in messages and metadata.
        world: a world generated before from the same map, name and seed (reused).
        name: the sequence's name (default ``<world>-<seed>``).
        progress: called as ``progress(stage, fraction)``.

    Raises:
        ParameterError: bad configuration, or a map where the robot reaches no room.
    """
    import jax

    cfg = config or SimConfig()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if world is None or world.name != cfg.world or world.seed != cfg.seed:
        world = make_world(bim, cfg.world, cfg.seed, cfg.world_config, cfg.robot.radius,
                           where=map_name)
    t0 = _stage(timings, "world", t0)
    route = RobotRoute(world, cfg.robot)
    t0 = _stage(timings, "route", t0)
    plan = plan_agents(world, cfg.num_agents, cfg.resolved_agent_mode, cfg.agents, cfg.seed,
                       avoid_xy=world.start_xy)
    t0 = _stage(timings, "agents", t0)
    cb = (lambda f: progress("motion", f)) if progress else None
    if cb:
        cb(0.0)  # the stage starts (its first report may come late)
    motion = simulate_motion(world, cfg.robot, plan, cfg.agents, cfg.duration, cfg.rate,
                             route=route, progress=cb)
    t0 = _stage(timings, "motion", t0)
    odom_t, odom_p, imu_t, imu_w = synthesize_odometry(motion, cfg.odometry, cfg.seed, cfg.rate)
    t0 = _stage(timings, "odometry", t0)

    scan_step = int(round(cfg.rate * cfg.lidar.scan_time))
    num_scans = int(math.floor(cfg.duration / cfg.lidar.scan_time + 1e-9))
    steps = np.arange(num_scans) * scan_step
    steps = steps[steps < len(motion.poses)]
    scan_stamps = motion.stamps[steps]   # k / rate: the ground-truth stamps of the scans
    laser = np.asarray(se2.compose(motion.poses[steps], np.asarray(cfg.T_base_laser)))
    # Shape slots padded to a multiple of 16 (at least 16, even without humans): one
    # compiled scan kernel serves every sequence of the suite (a compilation costs seconds,
    # 16 idle slots a fraction of one).
    k_slots = plan.num_agents * cfg.agents.shapes_per_agent
    pad = max(16, -(-k_slots // 16) * 16)
    shapes = agent_shapes(motion.agent_xy[steps], motion.agent_yaw[steps],
                          motion.agent_phase[steps], cfg.agents, pad_to=pad)
    ovm = overlap_map(bim, overlap_mask(bim, OVERLAP_TOLERANCE))
    key = jax.random.fold_in(jax.random.key(cfg.seed), _SCAN_STREAM)
    cb = (lambda f: progress("scans", f)) if progress else None
    if cb:
        cb(0.0)
    ranges, valid, inlier = simulate_scans(key, world.lidar, ovm, laser, cfg.lidar, shapes,
                                           cfg.lidar_noise, cfg.chunk, progress=cb)
    t0 = _stage(timings, "scans", t0)
    overlap = float(inlier.sum() / max(valid.sum(), 1))

    meta = {
        "simulator": f"ogm2pgbm_jax {__version__}",
        "map": map_name,
        "world": world_summary(world),
        "seed": cfg.seed,
        "duration_s": cfg.duration,
        "overlap": overlap,
        "overlap_tolerance_m": OVERLAP_TOLERANCE,
        "valid_beams": int(valid.sum()),
        "drive": "holonomic",
        "robot": {**cfg.robot.to_dict(), "goals_reached": motion.goals,
                  "rooms_visited": motion.visited, "path_length_m": motion.path_length,
                  "wait_time_s": motion.wait_time, "emergency_stops": motion.emergency_stops},
        "agents": {"count": plan.num_agents, "mode": plan.mode,
                   "speeds": plan.speeds, "start_rooms": plan.rooms, **cfg.agents.to_dict()},
        "noise": {"lidar": cfg.lidar_noise.to_dict(), "odometry": cfg.odometry.to_dict()},
        "rates_hz": {"groundtruth": cfg.rate, "odometry": cfg.odometry.rate,
                     "imu": cfg.odometry.imu_rate, "scan": 1.0 / cfg.lidar.scan_time},
        "frames": {"groundtruth": "T_map_base", "odometry": "T_odom_base (identity at t = 0)"},
        "config": cfg.to_dict(),
    }
    seq = Sequence(
        lidar=cfg.lidar, scan_stamps=scan_stamps, ranges=ranges, odom_stamps=odom_t,
        odom_poses=odom_p, gt_stamps=motion.stamps, gt_poses=motion.poses, imu_stamps=imu_t,
        imu_yaw_rate=imu_w, T_base_laser=np.asarray(cfg.T_base_laser),
        start_time=cfg.start_time, name=name or f"{cfg.world}-{cfg.seed}", metadata=meta,
    )
    _stage(timings, "sequence", t0)
    return SimResult(seq, world, motion, plan, steps, overlap, timings, cfg)


def save_simulation(result: SimResult, path: str | os.PathLike, name: str | None = None,
                    preview: str | os.PathLike | None = None) -> Path:
    """Write ``result`` as a sequence directory (module docstring); returns ``path``."""
    path = Path(path)
    seq = result.sequence
    extra = ["map.yaml", "map.pgm", "world.yaml", "world.pgm", "world_solid.yaml",
             "world_solid.pgm"]
    if result.agents.num_agents:
        extra.append("agents.npz")
    meta = dict(seq.metadata)
    meta["files"] = extra
    seq = seq.replace(metadata=meta, name=name or seq.name)
    make_sequence_dir(path)
    save_map(result.world.bim, path / "map.yaml")
    save_map(result.world.lidar, path / "world.yaml")
    save_map(result.world.solid, path / "world_solid.yaml")
    if result.agents.num_agents:
        m = result.motion
        st = result.scan_steps
        write_npz(path / "agents.npz", {
            "stamps": seq.scan_stamps, "xy": m.agent_xy[st].astype(np.float32),
            "yaw": m.agent_yaw[st].astype(np.float32),
            "phase": m.agent_phase[st].astype(np.float32)})
    if preview is not None:
        render_preview(dataclasses.replace(result, sequence=seq), preview)
    save_sequence(seq, path)
    return path


def render_preview(result: SimResult, path: str | os.PathLike, title: str | None = None,
                   dpi: int = 130) -> Path:
    """The paper's sequence figure: the world map, the BIM map over it in blue, the humans'
    paths in grey and the robot's trajectory coloured by time (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    from .._fileio import atomic_write

    world = result.world
    grid = world.lidar
    img = np.ones((*grid.shape, 3))
    img[grid.unknown] = 0.82
    img[world.solid.occupied & ~grid.occupied] = 0.70   # glass, table tops
    img[grid.occupied] = 0.15
    overlay = np.zeros((*grid.shape, 4))
    overlay[world.bim.occupied] = (0.1, 0.35, 1.0, 0.55)
    x0, y0 = grid.origin[0], grid.origin[1]
    w, h = grid.size_m
    fig, ax = plt.subplots(figsize=(8, max(4.0, min(12.0, 8 * h / max(w, 1e-9)))))
    ext = (x0, x0 + w, y0, y0 + h)
    ax.imshow(img, origin="lower", extent=ext, interpolation="nearest")
    ax.imshow(overlay, origin="lower", extent=ext, interpolation="nearest")
    m = result.motion
    st = result.scan_steps
    for a in range(result.agents.num_agents):
        xy = m.agent_xy[st, a]
        ax.plot(xy[:, 0], xy[:, 1], "-", color="0.45", lw=0.8, alpha=0.8)
    xy = m.poses[:, :2]
    segs = np.stack([xy[:-1], xy[1:]], 1)
    # The tour comes back along its way: earlier passes are drawn wider, so that they show
    # as a band around the later ones.
    widths = np.linspace(4.5, 1.2, len(segs)) if len(segs) else 1.5
    lc = LineCollection(segs, cmap="viridis", linewidths=widths)
    lc.set_array(m.stamps[:-1])
    ax.add_collection(lc)
    cbar = fig.colorbar(lc, ax=ax, fraction=0.035, pad=0.02)
    cbar.set_label("time [s]")
    ax.plot(*xy[0], "o", color="tab:green", ms=6, mec="k", label="start")
    ax.plot(*xy[-1], "s", color="tab:red", ms=6, mec="k", label="end")
    # Legend entries for what the images show (proxies: images have no legend handles).
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [
        Patch(color=(0.1, 0.35, 1.0, 0.55), label="BIM map"),
        Patch(color="0.15", label="world (LiDAR plane)"),
        Patch(color="0.70", label="glass, table tops"),
        Patch(color="0.82", label="outside (unknown)"),
        Line2D([], [], color=plt.get_cmap("viridis")(0.6), lw=2.5, label="robot (colour = time)"),
        Line2D([], [], color="0.45", lw=0.8, label="humans' paths"),
        Line2D([], [], marker="o", ls="", color="tab:green", mec="k", label="start"),
        Line2D([], [], marker="s", ls="", color="tab:red", mec="k", label="end"),
    ]
    seq = result.sequence
    ax.set_title(title or (f"{seq.name}: world {world.name}, {result.agents.num_agents} humans, "
                           f"{seq.duration:.0f} s, Scan-BIM overlap {result.overlap:.2f}"),
                 fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    # Crop to the building.
    inside = np.argwhere(~grid.unknown)
    if len(inside):
        lo = grid.cell_centers(*inside.min(0)) - 1.0
        hi = grid.cell_centers(*inside.max(0)) + 1.0
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0.0, 0.06, 1.0, 1.0))
    path = Path(path)
    with atomic_write(path) as f:
        fig.savefig(f, format="png", dpi=dpi, metadata={"Software": None})
    plt.close(fig)
    return path


def suite_configs(base: SimConfig) -> list[tuple[str, SimConfig]]:
    """The six sequences of the paper, from ``base`` (its world, agents are replaced)."""
    out = []
    for name, world, humans in SUITE:
        n, mode = SUITE_AGENTS[world]
        out.append((name, base.replace(world=world, num_agents=n if humans else 0,
                                       agent_mode=mode)))
    return out


def run_suite(bim: OccupancyGrid, out_dir: str | os.PathLike, base: SimConfig | None = None,
              map_name: str = "map", preview_dir: str | os.PathLike | None = None,
              previews: bool = False, progress=None, on_done=None) -> list[dict[str, Any]]:
    """Simulate and write the six sequences into ``out_dir/<name>/``; returns one summary
    per sequence (name, world, agents, overlap, rooms visited, timings)."""
    base = base or SimConfig()
    out_dir = Path(out_dir)
    summaries = []
    worlds: dict[str, World] = {}
    for name, cfg in suite_configs(base):
        t0 = time.perf_counter()
        res = simulate(bim, cfg, map_name=map_name, world=worlds.get(cfg.world), name=name,
                       progress=(lambda s, f, n=name: progress(n, s, f)) if progress else None)
        worlds[cfg.world] = res.world
        png = None
        if preview_dir is not None:
            png = Path(preview_dir) / f"{name}.png"
        elif previews:
            png = out_dir / name / "preview.png"
        save_simulation(res, out_dir / name, name=name, preview=png)
        s = summarize(res, name)
        s["total_s"] = time.perf_counter() - t0
        if png is not None:
            s["preview"] = str(png)
        summaries.append(s)
        if on_done:
            on_done(s)
    return summaries


def summarize(res: SimResult, name: str | None = None) -> dict[str, Any]:
    seq = res.sequence
    reachable = set(res.world.reachable)
    return {
        "name": name or seq.name, "world": res.world.name, "agents": res.agents.num_agents,
        "scans": seq.num_scans, "beams": seq.num_beams, "duration_s": seq.duration,
        "overlap": res.overlap, "rooms": res.world.rooms.num_rooms,
        "rooms_visited": len(set(res.motion.visited) & reachable),
        "rooms_reachable": len(reachable), "path_length_m": res.motion.path_length,
        "emergency_stops": res.motion.emergency_stops, "timings": dict(res.timings),
    }

