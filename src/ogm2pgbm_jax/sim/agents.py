"""Walking humans: where they walk, what the LiDAR sees of them, and the ray kernel.

Behaviour (the paper's actors): each human starts at a random place of a random room and
walks to a target and back, forever:

* mode ``exit`` (worlds 1 and 2): the target is the nearest exit of its room (the door with
  the shortest walk), 1.0-1.4 m/s;
* mode ``evacuate`` (world 3): the target is the building's main door, 1.5-2.5 m/s.

Paths are shortest paths for the human's footprint (radius 0.25 m) in the world's solid
grid, smoothed like the robot's, so a human never crosses a wall or a piece of furniture.
Humans do not avoid each other (as Gazebo's actors); they give way to the robot: they do not walk
into the space it claims ahead, and get out of it when it comes to them (:mod:`.motion`).

Cross-section at the scan plane (shape ``legs``, the default): two leg discs of radius
``leg_radius``, ``leg_spread`` left and right of the walking line, swinging
``+-swing * sin(phase)`` fore and aft in opposition; the gait phase advances by 2 pi per
``stride`` metres walked.  Shape ``ellipse``: one ellipse of semi-axes ``half_depth``
(along the heading) and ``half_width`` (across).  Both fit in the body radius.

The kernel :func:`ray_shapes_distance` intersects rays with ellipses (a disc is an ellipse
with equal axes): for a ray ``o + t d`` and an ellipse of centre ``c``, rotation ``R`` and
semi-axes ``(a, b)``, with ``m = diag(1/a, 1/b) R^T (o - c)`` and ``e = diag(1/a, 1/b) R^T d``
the entry distance is the smaller root of ``|m + t e|^2 = 1``:
``t = (-m.e - sqrt((m.e)^2 - |e|^2 (|m|^2 - 1))) / |e|^2`` when real and positive, evaluated
as ``(|m|^2 - 1) / (-m.e + sqrt(...))`` (the same number without float32 cancellation).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..configfiles import from_mapping
from ..errors import ParameterError
from .planning import (
    Planner,
    clearance_checker,
    inflated_cost,
    lethal_clearance,
    nearest_passable,
    smooth_path,
)
from .rooms import free_clearance
from .world import World

AGENT_MODES = ("exit", "evacuate")
AGENT_SHAPES = ("legs", "ellipse")
_AGENT_STREAM = 0xA6
# Parameters of a shape slot: centre x, y, cos and sin of its heading, 1/a, 1/b.
SHAPE_FIELDS = 6
# A padding slot: far away and tiny, so no ray meets it.
_FAR = 1e6


@dataclass(frozen=True)
class AgentSpec:
    """Humans' size, shape and gait (metres, seconds, m/s).

    Attributes:
        radius: body radius: the robot keeps its distance from this disc; paths keep it
            off walls.
        shape: ``legs`` or ``ellipse`` (module docstring).
        leg_radius, leg_spread, swing, stride: leg geometry and gait.
        half_depth, half_width: the ellipse's semi-axes along / across the heading.
        speed: (min, max) walking speed of mode ``exit``.
        evacuate_speed: (min, max) of mode ``evacuate``.
        turn_after: seconds a human waits for the robot before turning back.
    """

    radius: float = 0.25
    shape: str = "legs"
    leg_radius: float = 0.065
    leg_spread: float = 0.11
    swing: float = 0.14
    stride: float = 1.3
    half_depth: float = 0.14
    half_width: float = 0.24
    speed: tuple[float, float] = (1.0, 1.4)
    evacuate_speed: tuple[float, float] = (1.5, 2.5)
    turn_after: float = 1.5

    def __post_init__(self) -> None:
        if self.shape not in AGENT_SHAPES:
            raise ParameterError(f"agent shape must be one of {', '.join(AGENT_SHAPES)}, got "
                                 f"{self.shape!r}")
        for f in fields(self):
            if f.name == "shape":
                continue
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            if not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                       and math.isfinite(x) and x > 0 for x in vals):
                raise ParameterError(f"agent {f.name} must be > 0, got {v!r}")
        for name in ("speed", "evacuate_speed"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ParameterError(f"agent {name} must be (min, max), got {(lo, hi)!r}")
        if math.hypot(self.leg_spread, self.swing) + self.leg_radius > self.radius + 1e-9:
            raise ParameterError("agent legs must fit in the body radius "
                                 "(hypot(leg_spread, swing) + leg_radius <= radius)")
        if max(self.half_depth, self.half_width) > self.radius:
            raise ParameterError("agent ellipse must fit in the body radius")

    @property
    def shapes_per_agent(self) -> int:
        return 2 if self.shape == "legs" else 1

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "agents") -> AgentSpec:
        return from_mapping(cls, d, where, "agent field")


@dataclass(frozen=True)
class AgentPlan:
    """The walks of the humans of a sequence.

    Attributes:
        paths: one (N_i, 2) path per human, ``spacing`` metres between points, from its
            start to its target.
        speeds: (A,) m/s.
        rooms: (A,) start room of each human.
        mode: ``exit`` or ``evacuate``.
        spacing: metres between path points.
    """

    paths: tuple[np.ndarray, ...]
    speeds: np.ndarray
    rooms: np.ndarray
    mode: str
    spacing: float

    @property
    def num_agents(self) -> int:
        return len(self.paths)


def plan_agents(world: World, num_agents: int, mode: str, spec: AgentSpec, seed: int,
                avoid_xy: np.ndarray | None = None, avoid_radius: float = 2.0,
                spacing: float = 0.01, min_walk: float = 3.0) -> AgentPlan:
    """Start places, targets and smoothed paths of ``num_agents`` humans (module docstring).

    Args:
        world: the world they walk in (its solid grid and the BIM rooms).
        mode: ``exit`` or ``evacuate`` (falls back to ``exit`` without a main door).
        avoid_xy: a point no human starts within ``avoid_radius`` of (the robot's start).
        min_walk: metres; shorter walks are redrawn (accepted after many tries: tiny rooms).
    """
    if mode not in AGENT_MODES:
        raise ParameterError(f"agent mode must be one of {', '.join(AGENT_MODES)}, got {mode!r}")
    if isinstance(num_agents, bool) or not isinstance(num_agents, (int, np.integer)) \
            or num_agents < 0:
        raise ParameterError(f"number of agents must be an integer >= 0, got {num_agents!r}")
    if num_agents == 0:
        return AgentPlan((), np.zeros(0), np.zeros(0, np.int64), mode, spacing)
    rooms = world.rooms
    if mode == "evacuate" and rooms.main_door is None:
        mode = "exit"
    grid = world.solid
    res = grid.resolution
    clearance = free_clearance(grid.free, res)
    need = lethal_clearance(spec.radius, res)
    cost = inflated_cost(clearance, res, spec.radius)
    planner = Planner(cost)
    ok = clearance_checker(grid, clearance, need)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _AGENT_STREAM]))
    lo, hi = spec.evacuate_speed if mode == "evacuate" else spec.speed
    labels = rooms.labels
    if mode == "evacuate":
        door_cells = [rooms.doors[rooms.main_door].cell]
    # Room choice weighted by area; start cells: room cells where the body fits, away from
    # the robot's start.
    start_ok = np.isfinite(cost) & (labels >= 0)
    if avoid_xy is not None:
        rows, cols = np.nonzero(start_ok)
        xy = grid.cell_centers(rows, cols)
        far = np.hypot(*(xy - np.asarray(avoid_xy)).T) >= avoid_radius
        start_ok[rows[~far], cols[~far]] = False
    candidates = [np.argwhere(start_ok & (labels == k)) for k in range(rooms.num_rooms)]
    weights = np.array([rooms.areas[k] if len(candidates[k]) else 0.0
                        for k in range(rooms.num_rooms)])
    # Targets must be reachable: try rooms until one works.
    paths, speeds, start_rooms = [], [], []
    attempts = 0
    while len(paths) < num_agents:
        attempts += 1
        if attempts > 50 * num_agents or weights.sum() <= 0:
            raise ParameterError(
                f"cannot place {num_agents} walking humans: no room has a reachable "
                f"{'main door' if mode == 'evacuate' else 'exit'} for a body of radius "
                f"{spec.radius:g} m"
            )
        room = int(rng.choice(rooms.num_rooms, p=weights / weights.sum()))
        cells = candidates[room]
        start = tuple(cells[rng.integers(len(cells))])
        if mode == "exit":
            targets = [rooms.doors[i].cell for i in rooms.room_doors(room)]
        else:
            targets = door_cells
        reach = int(np.ceil(1.0 / res))
        targets = [t for t in (nearest_passable(cost, t, reach) for t in targets) if t]
        if not targets:
            weights[room] = 0.0
            continue
        cum, trace = planner.from_source(start, targets, first_only=(mode == "exit"))
        reached = [t for t in targets if np.isfinite(cum[t])]
        if not reached:
            continue
        target = min(reached, key=lambda t: (cum[t], t))
        cells_path = trace(target)
        xy = grid.cell_centers(cells_path[:, 0], cells_path[:, 1])
        path = smooth_path(xy, ok, spacing=spacing, sigma=0.3)
        # A walk of a few metres at least (a human pacing right at a door is no walk), unless
        # the rooms are too small for one.
        if (len(path) - 1) * spacing < (min_walk if attempts < 30 * num_agents else 0.5):
            continue
        paths.append(path)
        speeds.append(rng.uniform(lo, hi))
        start_rooms.append(room)
    return AgentPlan(tuple(paths), np.asarray(speeds), np.asarray(start_rooms, np.int64),
                     mode, spacing)


# --------------------------------------------------------------------------------------
# Cross-sections
# --------------------------------------------------------------------------------------
def agent_shapes(xy: np.ndarray, yaw: np.ndarray, phase: np.ndarray, spec: AgentSpec,
                 pad_to: int | None = None) -> np.ndarray:
    """Shape slots (..., K, 6) of humans at (..., A) states (module docstring).

    Args:
        xy: (..., A, 2) body centres; yaw: (..., A) headings; phase: (..., A) gait phase.
        pad_to: total number of slots K (padded with far-away slots); default
            ``A * spec.shapes_per_agent``.

    Returns:
        (..., K, 6) float32 ``[cx, cy, cos(heading), sin(heading), 1/a, 1/b]`` with ``a``
        the semi-axis along the heading.
    """
    xy = np.asarray(xy, np.float64)
    yaw = np.asarray(yaw, np.float64)
    phase = np.asarray(phase, np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    if spec.shape == "legs":
        slots = []
        for side in (1.0, -1.0):
            fore = side * spec.swing * np.sin(phase)
            lat = side * spec.leg_spread
            cx = xy[..., 0] + c * fore - s * lat
            cy = xy[..., 1] + s * fore + c * lat
            inv = np.full(cx.shape, 1.0 / spec.leg_radius)
            slots.append(np.stack([cx, cy, c, s, inv, inv], -1))
        out = np.stack(slots, -2).reshape(*xy.shape[:-2], -1, SHAPE_FIELDS)
    else:
        out = np.stack([xy[..., 0], xy[..., 1], c, s, np.full(c.shape, 1 / spec.half_depth),
                        np.full(c.shape, 1 / spec.half_width)], -1)
    k = out.shape[-2]
    if pad_to is not None and pad_to > k:
        pad = np.zeros((*out.shape[:-2], pad_to - k, SHAPE_FIELDS))
        pad[..., 0] = _FAR
        pad[..., 2] = 1.0
        pad[..., 4:] = 1e3
        out = np.concatenate([out, pad], -2)
    return out.astype(np.float32)


def ray_shape_distance(origin: jax.Array, direction: jax.Array, shape: jax.Array) -> jax.Array:
    """Distance along one ray (origin (2,), unit direction (2,)) to one shape slot (6,);
    ``inf`` when the ray misses it or starts inside it."""
    cx, cy, ch, sh, ia, ib = (shape[i] for i in range(SHAPE_FIELDS))
    ox, oy = origin[0] - cx, origin[1] - cy
    mx = (ch * ox + sh * oy) * ia
    my = (-sh * ox + ch * oy) * ib
    ex = (ch * direction[0] + sh * direction[1]) * ia
    ey = (-sh * direction[0] + ch * direction[1]) * ib
    ee = ex * ex + ey * ey
    me = mx * ex + my * ey
    mm = mx * mx + my * my - 1.0
    # (m.e)^2 - |e|^2 (|m|^2 - 1) = |e|^2 - (m x e)^2 (Lagrange's identity): no difference of
    # two large numbers when the shape is far.
    cross = mx * ey - my * ex
    disc = ee - cross * cross
    # The smaller root as mm / (-me + sqrt(disc)) (= (-me - sqrt(disc)) / ee): no
    # cancellation in float32 when the shape is ahead (me < 0) and the origin outside.
    t = mm / (-me + jnp.sqrt(jnp.maximum(disc, 0.0)))
    return jnp.where((disc >= 0) & (mm > 0) & (me < 0), t, jnp.inf)


def ray_shapes_distance(origins: jax.Array, yaws: jax.Array, angles: jax.Array,
                        shapes: jax.Array) -> jax.Array:
    """Nearest shape along every beam of every scan.

    Args:
        origins: (S, 2) sensor positions; yaws: (S,) sensor headings (map frame).
        angles: (B,) beam angles in the sensor frame.
        shapes: (S, K, 6) shape slots at each scan's instant.

    Returns:
        (S, B) float32 distances (``inf`` where no shape is hit).
    """
    theta = yaws[:, None] + angles[None, :]
    dirs = jnp.stack([jnp.cos(theta), jnp.sin(theta)], -1)              # (S, B, 2)
    one = jax.vmap(ray_shape_distance, in_axes=(None, None, 0))         # over shapes
    per_beam = jax.vmap(one, in_axes=(None, 0, None))                   # over beams
    per_scan = jax.vmap(per_beam, in_axes=(0, 0, 0))                    # over scans
    return jnp.min(per_scan(origins, dirs, shapes), axis=-1)
