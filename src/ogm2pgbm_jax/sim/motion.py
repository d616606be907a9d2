"""The robot's run through the world among walking humans (ground truth at the simulation
rate); its odometry and IMU are :func:`~.odometry.synthesize_odometry`'s.

Robot (a holonomic base): navigation goals visit every reachable room (the middle of each
room), in the order of :func:`~.planning.tour_order`, then back in reverse, and so on until
the sequence ends.  Each leg is a shortest path on the costmap of the world's solid grid
inflated by the robot's radius, smoothed, and followed exactly along its arc length with
a speed limited by ``max_speed``, ``max_accel`` (tangential) and ``max_lateral_accel``
(curvature); the robot stops at each goal, waits ``dwell`` seconds and drives on.  Its heading
follows the direction of travel (``max_yaw_rate``, ``max_yaw_accel``); as the base is
holonomic, it may lag, e.g. while it turns round at a goal.

Humans and robot share every step (``rate`` Hz, 200 by default: a multiple of the 40 Hz LiDAR
and the 50 Hz odometry), the humans first.  The robot *claims* a *zone*: the disc of ``zone``
metres around itself and around the next ``zone_ahead`` metres of its path (while it waits
at a goal: of its next leg).

* A human outside the zone walks on unless its step would enter the zone; then it stands and
  waits, and turns back after ``turn_after`` seconds.  A human inside the zone (the robot
  came to it) walks along its own path away from the robot; cornered (at the end of its
  path), it walks a planned way aside (Dijkstra for its footprint, never within reach of the
  robot) to the nearest spot 0.4 m outside the zone, waits there while the zone covers its
  way back, and retraces it to its path.
* The robot brakes to a stop when a human is within ``zone`` of the zone's path points over
  its braking distance plus ``lookahead`` and that stretch of path comes closer to the human
  than the robot is now (a human beside or behind it, e.g. one that stepped aside for it and
  waits for it to leave, does not stop it driving away).
  Neither takes a step that brings them closer than ``robot radius + human radius +
  safety_margin``; the robot would stop dead (counted as an ``emergency_stop``).
* A robot held ``patience`` seconds (and standing) plans round the humans in its way (discs
  of the zone's radius on its costmap).  In its goal's room and less than ``goal_tolerance``
  metres short of the goal, it takes the goal as reached; with no way round, it goes on to
  the next goal and tries this one again after that.

So robot and humans never touch, nobody crosses the world's obstacles (the robot keeps to
its planned paths, the humans to theirs and to their planned ways aside), and humans in a
doorway hold the robot for a few seconds at most (rarely longer: a stream of humans through
the only door of a room can keep it out of that room).  When every human is far from the
robot (beyond ``zone_ahead + zone + 0.3`` m, minus what robot and humans can close in the
meantime), the humans' next steps are computed in one go (:func:`_free_walk`): the same
walk, fewer Python steps.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..errors import ParameterError
from ._checks import positive_fields as _positive_fields
from .agents import AgentPlan, AgentSpec
from .planning import (
    Planner,
    clearance_checker,
    inflated_cost,
    lethal_clearance,
    nearest_passable,
    resample,
    smooth_path,
    speed_profile,
    tour_order,
)
from .rooms import free_clearance
from .world import World

@dataclass(frozen=True)
class RobotSpec:
    """The holonomic base and its navigation (metres, seconds, radians).

    Defaults: a Robotnik SUMMIT-XL-like base driven at about 1 m/s.

    Attributes:
        radius: footprint radius (the costmap's inflation).
        max_speed, max_accel, max_lateral_accel: speed limit, tangential acceleration and
            the curvature limit ``v^2 kappa <= max_lateral_accel``.
        max_yaw_rate, max_yaw_accel: heading limits.
        dwell: seconds standing at each room goal.
        safety_margin, zone, zone_ahead, lookahead, patience, goal_tolerance: the rules with
            humans (module docstring).
    """

    radius: float = 0.35
    max_speed: float = 1.0
    max_accel: float = 0.8
    max_lateral_accel: float = 0.8
    max_yaw_rate: float = 1.2
    max_yaw_accel: float = 2.5
    dwell: float = 0.3
    safety_margin: float = 0.05
    zone: float = 0.9
    zone_ahead: float = 1.5
    lookahead: float = 0.3
    patience: float = 4.0
    goal_tolerance: float = 2.0

    def __post_init__(self) -> None:
        _positive_fields(self, "robot", allow_zero=("dwell", "lookahead"))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Motion:
    """Ground truth of a run at the simulation rate.

    Attributes:
        stamps: (G,) seconds, ``k / rate``.
        poses: (G, 3) ``T_map_base``.
        agent_xy: (G, A, 2), agent_yaw: (G, A), agent_phase: (G, A): the humans.
        goals: room ids in the order their goals were reached.
        visited: room ids the robot's centre has been in.
        emergency_stops: times the robot stopped dead for a human.
        wait_time: seconds the robot was held by humans (stopped or braking for them).
        replans: detours planned around humans; skipped: goals given up for a while (or
            taken as reached from within their room).
        path_length: metres driven.
    """

    stamps: np.ndarray
    poses: np.ndarray
    agent_xy: np.ndarray
    agent_yaw: np.ndarray
    agent_phase: np.ndarray
    goals: list[int]
    visited: list[int]
    emergency_stops: int
    wait_time: float
    replans: int
    skipped: int
    path_length: float


class RobotRoute:
    """The legs between room goals on the world's costmap, planned on demand."""

    def __init__(self, world: World, robot: RobotSpec, spacing: float = 0.01) -> None:
        grid = world.solid
        res = grid.resolution
        self.grid = grid
        self.spacing = spacing
        self.robot = robot
        clearance = free_clearance(grid.free, res)
        self.cost = inflated_cost(clearance, res, robot.radius)
        self.ok = clearance_checker(grid, clearance, lethal_clearance(robot.radius, res))
        self.planner = Planner(self.cost)
        rooms = world.rooms
        goals = [k for k in world.reachable if np.isfinite(self.cost[tuple(rooms.goals[k])])]
        if world.start_room not in goals:
            raise ParameterError("the robot's start is blocked in the generated world")
        self.goal_cells = {k: tuple(int(v) for v in rooms.goals[k]) for k in goals}
        self._traces: dict[int, Any] = {}
        self._legs: dict[tuple[int, int], np.ndarray] = {}
        n = len(goals)
        dist = np.zeros((n, n))
        for i, a in enumerate(goals):
            cum, trace = self.planner.from_source(self.goal_cells[a],
                                                  [self.goal_cells[b] for b in goals])
            self._traces[a] = trace
            for j, b in enumerate(goals):
                dist[i, j] = cum[self.goal_cells[b]]
        reach = np.isfinite(dist[goals.index(world.start_room)])
        self.rooms = [g for g, r in zip(goals, reach) if r]
        keep = np.flatnonzero(reach)
        dist = dist[np.ix_(keep, keep)]
        order = tour_order(dist, self.rooms.index(world.start_room))
        self.order = [self.rooms[i] for i in order]

    def leg(self, a: int, b: int) -> np.ndarray:
        """Smoothed path (N, 2) from the goal of room ``a`` to that of room ``b``."""
        if (a, b) in self._legs:
            return self._legs[(a, b)]
        if (b, a) in self._legs:
            return self._legs[(b, a)][::-1].copy()
        cells = self._traces[a](self.goal_cells[b])
        xy = self.grid.cell_centers(cells[:, 0], cells[:, 1])
        path = smooth_path(xy, self.ok, spacing=self.spacing, sigma=0.5)
        self._legs[(a, b)] = path
        return path

    def detour(self, xy: np.ndarray, b: int, blockers: np.ndarray, reach: float
               ) -> np.ndarray | None:
        """A path from the point ``xy`` to the goal of room ``b`` that keeps the robot's
        centre ``reach`` metres from each point of ``blockers`` (K, 2); None if none."""
        cost = self.cost.copy()
        grid = self.grid
        rr, cc = np.mgrid[0:grid.height, 0:grid.width]
        r_cells = reach / grid.resolution
        for p in blockers:
            r0, c0 = grid.world_to_cell(p)
            lo_r, hi_r = max(int(r0 - r_cells) - 1, 0), int(r0 + r_cells) + 2
            lo_c, hi_c = max(int(c0 - r_cells) - 1, 0), int(c0 + r_cells) + 2
            sub_r, sub_c = rr[lo_r:hi_r, lo_c:hi_c], cc[lo_r:hi_r, lo_c:hi_c]
            centres = grid.cell_centers(sub_r, sub_c)
            inside = np.hypot(*(centres - p).transpose(2, 0, 1)) < reach + grid.resolution
            cost[sub_r[inside], sub_c[inside]] = np.inf
        start = tuple(int(v) for v in grid.world_to_cell(xy))
        goal = self.goal_cells[b]
        if not np.isfinite(self.cost[start]):
            start = nearest_passable(self.cost, start, 3)
            if start is None:
                return None
        cost[start] = self.cost[start]   # the robot may start inside a blocker's disc
        if not np.isfinite(cost[goal]):
            return None
        cum, trace = Planner(cost).from_source(start, [goal])
        if not np.isfinite(cum[goal]):
            return None
        cells = trace(goal)
        pts = grid.cell_centers(cells[:, 0], cells[:, 1])
        pts = np.concatenate([np.asarray(xy, np.float64)[None], pts[1:]])
        path = smooth_path(pts, self.ok, spacing=self.spacing, sigma=0.3)
        return path if self.ok(path).all() else None

    def goal_queue(self) -> GoalQueue:
        return GoalQueue(self.order)


class GoalQueue:
    """Room goals in tour order, then back in reverse, and so on; a goal the robot could not
    reach is tried again after the next one."""

    def __init__(self, order: list[int]) -> None:
        self.order = list(order)
        self.todo: list[int] = list(order[1:])
        self.forward = False

    def next(self) -> int:
        if not self.todo:
            if len(self.order) < 2:
                return self.order[0]
            seq = self.order if self.forward else self.order[::-1]
            self.todo = list(seq[1:])
            self.forward = not self.forward
        return self.todo.pop(0)

    def postpone(self, room: int) -> None:
        self.todo.insert(min(1, len(self.todo)), room)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _tangents(path: np.ndarray) -> np.ndarray:
    d = np.gradient(path, axis=0) if len(path) > 1 else np.array([[1.0, 0.0]])
    return np.arctan2(d[:, 1], d[:, 0])


class _MakeWay:
    """Plans a cornered human's way out of the robot's zone: Dijkstra in a window around the
    human on the costmap of its footprint, cells within reach of the robot forbidden and cells
    in the zone expensive, to the cheapest cell ``margin`` metres outside the zone."""

    def __init__(self, world: World, radius: float, zone: float, d_safe: float,
                 window: float = 3.5, margin: float = 0.4) -> None:
        grid = world.solid
        res = grid.resolution
        self.grid = grid
        self.cost = inflated_cost(free_clearance(grid.free, res), res, radius)
        self.zone, self.d_safe, self.margin = zone, d_safe, margin
        self.half = int(math.ceil(window / res))

    def plan(self, xy: np.ndarray, robot_xy: tuple[float, float], zpts: np.ndarray,
             step: float) -> np.ndarray | None:
        """Points (K, 2) ``step`` apart from ``xy`` (excluded) to the spot aside, or None."""
        from skimage.graph import MCP_Geometric

        grid = self.grid
        r, c = (int(v) for v in grid.world_to_cell(xy))
        r0, c0 = max(r - self.half, 0), max(c - self.half, 0)
        r1, c1 = min(r + self.half + 1, grid.height), min(c + self.half + 1, grid.width)
        rr, cc = np.mgrid[r0:r1, c0:c1]
        centres = grid.cell_centers(rr, cc)
        dz = np.full(rr.shape, np.inf)
        for px, py in zpts:
            dz = np.minimum(dz, np.hypot(centres[..., 0] - px, centres[..., 1] - py))
        d_rob = np.hypot(centres[..., 0] - robot_xy[0], centres[..., 1] - robot_xy[1])
        cost = self.cost[r0:r1, c0:c1] * np.where(dz < self.zone, 30.0, 1.0)
        cost = np.where(d_rob < self.d_safe + 0.05, np.inf, cost)
        start = (r - r0, c - c0)
        if not np.isfinite(cost[start]):
            cost[start] = 1.0    # where it stands
        mcp = MCP_Geometric(cost, fully_connected=True)
        cum, _ = mcp.find_costs([start])
        ok = np.isfinite(cum) & (dz >= self.zone + self.margin)
        if not ok.any():
            return None
        goal = divmod(int(np.argmin(np.where(ok, cum, np.inf))), cum.shape[1])
        cells = np.asarray(mcp.traceback(goal), np.int64)
        pts = grid.cell_centers(cells[:, 0] + r0, cells[:, 1] + c0)
        pts = np.concatenate([np.asarray(xy, np.float64)[None], pts[1:]])
        way = resample(pts, step)
        return way[1:] if len(way) > 1 else None


def _free_walk(pts, last, s0, dir0, step, xy0, yaw0, phase0, gait, n):
    """The humans' next ``n`` steps when nobody meets the robot: back and forth along their
    paths, in closed form.  Unfolding ``[0, L]`` forth and back into ``[0, 2L)``, a walker is
    at ``u = u0 + k step``; its place on the path is the triangle wave of ``u``.

    Returns the states 0..n ((n + 1, A, 2) positions, (n + 1, A) headings and gait phases;
    state 0 is the current one) and the path coordinate and direction after step n.
    """
    a = np.arange(len(last))
    u0 = np.where(dir0 > 0, s0, 2 * last - s0)
    u = np.mod(u0[None, :] + step[None, :] * np.arange(1, n + 1)[:, None], 2 * last[None, :])
    sk = np.where(u <= last, u, 2 * last - u)
    i0 = np.minimum(sk.astype(np.int64), last.astype(np.int64))
    i1 = np.minimum(i0 + 1, last.astype(np.int64))
    f = (sk - i0)[..., None]
    xy = np.concatenate([xy0[None], pts[a, i0] * (1 - f) + pts[a, i1] * f])
    moved = np.diff(xy, axis=0)
    dist = np.hypot(moved[..., 0], moved[..., 1])
    heading = np.arctan2(moved[..., 1], moved[..., 0])
    prev = np.concatenate([yaw0[None], heading[:-1]])
    yaw = np.concatenate([yaw0[None], np.where(dist > 1e-9, heading, prev)])
    phase = np.concatenate([phase0[None], phase0[None] + gait * np.cumsum(dist, axis=0)])
    dir_n = np.where(u[-1] < last, 1.0, -1.0)
    return xy, yaw, phase, sk[-1], dir_n


class _Leg:
    """A path being followed: points, speed limits, tangents."""

    def __init__(self, path: np.ndarray, robot: RobotSpec) -> None:
        self.path = path
        self.vlim = speed_profile(path, robot.max_speed, robot.max_accel,
                                  robot.max_lateral_accel)
        self.tang = _tangents(path)
        self.n = len(path)

    def at(self, s: float) -> tuple[float, float]:
        j = int(s)
        j1 = min(j + 1, self.n - 1)
        f = s - j
        p, q = self.path[j], self.path[j1]
        return p[0] * (1 - f) + q[0] * f, p[1] * (1 - f) + q[1] * f


def simulate_motion(world: World, robot: RobotSpec, agents: AgentPlan, spec: AgentSpec,
                    duration: float, rate: float = 200.0, route: RobotRoute | None = None,
                    progress=None) -> Motion:
    """Run the robot and the humans together for ``duration`` seconds (module docstring).

    Returns the ground truth at ``rate`` Hz: ``round(duration * rate)`` steps at ``k / rate``.
    """
    route = route or RobotRoute(world, robot)
    n_steps = int(round(duration * rate))
    dt = 1.0 / rate
    sp = route.spacing
    goals = route.goal_queue()
    cur_room = route.order[0]
    next_room = goals.next()
    reached = [cur_room]
    leg = _Leg(route.leg(cur_room, next_room), robot)
    x, y = leg.path[0]
    yaw = float(leg.tang[min(leg.n - 1, 50)])
    w = s = v = 0.0
    mode = "rotate"
    dwell_left = 0.0
    waited_now = clear_for = 0.0
    replans = skipped = 0
    pending: _Leg | None = None

    num_a = agents.num_agents
    d_safe = robot.radius + spec.radius + robot.safety_margin
    if num_a:
        n_max = max(len(p) for p in agents.paths)
        pts = np.zeros((num_a, n_max, 2))
        last = np.zeros(num_a)
        for i, p in enumerate(agents.paths):
            pts[i, :len(p)] = p
            pts[i, len(p):] = p[-1]
            last[i] = len(p) - 1
        a_idx = np.arange(num_a)
        a_s = np.zeros(num_a)
        a_dir = np.ones(num_a)
        a_wait = np.zeros(num_a)
        a_step = agents.speeds * dt / agents.spacing
        a_xy = pts[:, 0].copy()
        d0 = pts[:, min(1, n_max - 1)] - pts[:, 0]
        a_yaw = np.arctan2(d0[:, 1], d0[:, 0])
        a_phase = np.zeros(num_a)
        gait = 2 * math.pi / spec.stride
        make_way = _MakeWay(world, spec.radius, max(robot.zone, d_safe + 0.05), d_safe)
        aside: list[np.ndarray | None] = [None] * num_a   # the way still to walk aside
        stack: list[list[np.ndarray]] = [[] for _ in range(num_a)]   # the way walked aside
        depth = np.zeros(num_a, np.int64)
        retry_at = np.zeros(num_a)
    zone = max(robot.zone, d_safe + 0.05)
    zone_out = zone + 0.05   # hysteresis: a retreating human leaves the zone by this much
    ahead_n = 16
    ahead_frac = np.linspace(0.0, 1.0, ahead_n)

    # Beyond this distance from the robot nobody can interact with it (its zone reaches
    # ``zone_ahead + zone``); the gap closes by at most ``closing`` per step.
    reach_far = robot.zone_ahead + max(robot.zone, d_safe + 0.05) + 0.3
    closing = (robot.max_speed + (float(agents.speeds.max()) if num_a else 0.0)) * dt
    poses = np.zeros((n_steps, 3))
    out_xy = np.zeros((n_steps, num_a, 2))
    out_yaw = np.zeros((n_steps, num_a))
    out_phase = np.zeros((n_steps, num_a))
    emergency = 0
    waited = 0.0
    length = 0.0
    tick = max(n_steps // 100, 1)

    def agent_pos(sv: np.ndarray) -> np.ndarray:
        i0 = np.minimum(sv.astype(np.int64), last.astype(np.int64))
        i1 = np.minimum(i0 + 1, last.astype(np.int64))
        f = (sv - i0)[:, None]
        return pts[a_idx, i0] * (1 - f) + pts[a_idx, i1] * f

    batch_left = batch_i = 0
    for k in range(n_steps):
        poses[k] = (x, y, yaw)
        near_humans = False
        if num_a:
            out_xy[k] = a_xy
            out_yaw[k] = a_yaw
            out_phase[k] = a_phase
            if batch_left == 0 and not depth.any() and all(w_ is None for w_ in aside):
                # Everyone far from the robot: nothing can interact for the next ``free``
                # steps, so the humans walk them at once (closed form, same result).
                gap = float(np.min(np.hypot(a_xy[:, 0] - x, a_xy[:, 1] - y))) - reach_far
                free = min(int(gap / closing), n_steps - k, 400)
                if free >= 8:
                    bxy, byaw, bphase, a_s, a_dir = _free_walk(
                        pts, last, a_s, a_dir, a_step, a_xy, a_yaw, a_phase, gait, free)
                    a_wait[:] = 0.0
                    batch_left, batch_i = free, 0
        if num_a and batch_left > 0:
            batch_i += 1
            batch_left -= 1
            a_xy, a_yaw, a_phase = bxy[batch_i], byaw[batch_i], bphase[batch_i]
        elif num_a:
            near_humans = True
            # The zone: the robot and the next metres of its path (evenly spaced points).
            zleg, zs = (pending, 0.0) if (mode == "dwell" and pending is not None) else (leg, s)
            zidx = np.minimum((zs + robot.zone_ahead / sp * ahead_frac).astype(np.int64),
                              zleg.n - 1)
            zpts = np.concatenate([[(x, y)], zleg.path[zidx]])
            # Candidate moves: on, back, stay.
            s_fw = a_s + a_dir * a_step
            s_bw = a_s - a_dir * a_step
            cand_s = np.stack([s_fw, s_bw], 1)
            over = cand_s > last[:, None]
            cand_s = np.where(over, 2 * last[:, None] - cand_s, cand_s)
            under = cand_s < 0
            cand_s = np.where(under, -cand_s, cand_s)
            p_fw, p_bw = agent_pos(cand_s[:, 0]), agent_pos(cand_s[:, 1])
            allp = np.stack([a_xy, p_fw, p_bw], 1)                      # (A, 3, 2)
            dz = np.min(np.hypot(allp[..., None, 0] - zpts[:, 0],
                                 allp[..., None, 1] - zpts[:, 1]), axis=-1)   # (A, 3)
            d_rob = np.hypot(allp[..., 0] - x, allp[..., 1] - y)
            inside = dz[:, 0] < zone
            # Outside: walk on if that stays outside, else stand (and turn back in time).
            go_fw = ~inside & (dz[:, 1] >= zone)
            # Inside: walk along the path away from the robot (the zone ends ahead of it).
            back = inside & (d_rob[:, 2] > d_rob[:, 0]) & (d_rob[:, 2] >= d_rob[:, 1])
            go_fw |= inside & ~back & (d_rob[:, 1] > d_rob[:, 0])
            # Never within reach of the robot.
            go_fw &= (d_rob[:, 1] >= d_safe) | (d_rob[:, 1] >= d_rob[:, 0])
            back &= (d_rob[:, 2] >= d_safe) | (d_rob[:, 2] >= d_rob[:, 0])
            stand = ~(go_fw | back)
            # Off its path: a human cornered in the zone (at the end of its path) walks a
            # planned way aside, waits there while the zone covers its path, and retraces
            # the way back once it can.
            off = depth > 0
            go_fw &= ~off
            back &= ~off
            esc_xy = a_xy.copy()
            now = k * dt
            for i in np.flatnonzero(inside & (stand | off)):
                if aside[i] is None and now >= retry_at[i]:
                    aside[i] = make_way.plan(a_xy[i], (x, y), zpts, agents.speeds[i] * dt)
                    retry_at[i] = now + 0.5   # plans at most twice a second
                way = aside[i]
                if way is None:
                    continue
                if math.hypot(way[0, 0] - x, way[0, 1] - y) < d_safe:
                    aside[i] = None   # the robot moved into the way: plan another
                    continue
                stack[i].append(a_xy[i].copy())
                esc_xy[i] = way[0]
                aside[i] = way[1:] if len(way) > 1 else None
                depth[i] += 1
            for i in np.flatnonzero(off & ~inside):
                aside[i] = None
                prev = stack[i][-1]
                dzp = float(np.min(np.hypot(zpts[:, 0] - prev[0], zpts[:, 1] - prev[1])))
                if dzp >= zone and math.hypot(prev[0] - x, prev[1] - y) >= d_safe:
                    esc_xy[i] = stack[i].pop()
                    depth[i] -= 1
            stand &= ~(off | (depth > 0))
            a_wait = np.where(stand & ~inside, a_wait + dt, 0.0)
            turn = a_wait > spec.turn_after
            new_s = np.where(go_fw, cand_s[:, 0], np.where(back, cand_s[:, 1], a_s))
            # The walking direction flips at a path end and on turning back; a retreat keeps
            # the walker's intended direction.
            flip_end = go_fw & over[:, 0] | go_fw & under[:, 0]
            a_dir = np.where(flip_end | turn, -a_dir, a_dir)
            a_wait = np.where(turn, 0.0, a_wait)
            new_xy = np.where(go_fw[:, None], p_fw, np.where(back[:, None], p_bw, esc_xy))
            moved = new_xy - a_xy
            dist = np.hypot(moved[:, 0], moved[:, 1])
            a_phase = a_phase + gait * dist
            a_yaw = np.where(dist > 1e-9, np.arctan2(moved[:, 1], moved[:, 0]), a_yaw)
            a_s, a_xy = new_s, new_xy

        # --- robot
        desired = None
        if mode == "dwell":
            dwell_left -= dt
            if dwell_left <= 0:
                leg, pending = pending, None
                s, mode = 0.0, "rotate"
        if mode == "rotate":
            # A holonomic base need not face its way before it drives: it turns on the move.
            mode = "drive"
        if mode == "drive":
            # The profile's limit ahead, and a braking curve into the goal at 81 % of the
            # deceleration, which the discrete steps can follow to a standstill (the
            # profile's 1 cm samples alone leave the robot arriving at a few cm/s).
            remaining = (leg.n - 1 - s) * sp
            ahead = min(int(s) + 1, max(leg.n - 2, 0))   # (the last sample is the stop)
            target = min(float(leg.vlim[ahead]),
                         0.9 * math.sqrt(2.0 * robot.max_accel * remaining))
            blockers = None
            if near_humans:
                # The zone's path points within braking distance (the points the humans keep
                # out of, so a human waiting at the zone's edge never holds the robot; one
                # beside the robot does not stop it driving away).
                look = v * v / (2 * robot.max_accel) + robot.lookahead
                k_look = 2 + int(min(look, robot.zone_ahead) / robot.zone_ahead * (ahead_n - 1))
                zl = zpts[1:k_look]
                dd = np.hypot(zl[:, None, 0] - a_xy[None, :, 0], zl[:, None, 1] - a_xy[None, :, 1])
                near = dd.min(axis=0) < zone - 0.02
                if near.any() and len(zl) > 1:
                    # Only a human the path ahead comes closer to holds the robot: one it
                    # drives away from (e.g. one that stepped aside for it and waits for it
                    # to leave) does not, or the two would wait for each other for ever.
                    d_now = np.hypot(a_xy[:, 0] - x, a_xy[:, 1] - y)
                    near &= dd[1:].min(axis=0) < d_now - 1e-9
                if near.any():
                    target = 0.0
                    blockers = a_xy[near]
            if target >= v:
                v_new = min(target, v + robot.max_accel * dt)
            else:
                v_new = max(target, v - robot.max_accel * dt)
            s_new = min(s + v_new * dt / sp, leg.n - 1.0)
            nx, ny = leg.at(s_new)
            if num_a and v_new > 0:
                if np.min(np.hypot(a_xy[:, 0] - nx, a_xy[:, 1] - ny)) < d_safe:
                    emergency += v > 0   # count the stops, not the steps stood still
                    v_new, s_new, nx, ny = 0.0, s, x, y
            # Patience runs while humans hold the robot (stopped or creeping), and resets
            # after a second clear of them.
            if blockers is not None:
                waited += dt
                waited_now += dt
                clear_for = 0.0
            else:
                clear_for += dt
                if clear_for > 1.0:
                    waited_now = 0.0
            length += math.hypot(nx - x, ny - y)
            x, y, s, v = nx, ny, s_new, v_new
            if v > 1e-3:
                desired = float(leg.tang[min(int(s), leg.n - 1)])
            arrived = s >= leg.n - 1 - 1e-9
            give_up = False
            if not arrived and waited_now > robot.patience and blockers is not None \
                    and v == 0.0:   # (a new path only from rest: no kink at speed)
                waited_now = 0.0
                path = None
                goal_room = int(world.rooms.room_of(world.bim, np.array([x, y])))
                close = (leg.n - 1 - s) * sp <= robot.goal_tolerance and goal_room == next_room
                if not close:
                    path = route.detour(np.array([x, y]), next_room, blockers, zone + 0.1)
                if path is not None and len(path) > 1:
                    leg = _Leg(path, robot)
                    s, mode = 0.0, "rotate"
                    replans += 1
                else:
                    # In the goal's room already: take it as reached; else try it later.
                    give_up = True
                    skipped += 1
                    if not close:
                        goals.postpone(next_room)
            if arrived or give_up:
                mode, dwell_left, v = "dwell", robot.dwell, 0.0
                if arrived or close:
                    reached.append(next_room)
                cur_room, next_room = next_room, goals.next()
                if arrived:
                    pending = _Leg(route.leg(cur_room, next_room), robot)
                else:
                    # From here to the next goal that can be reached (normally the next).
                    for _ in range(len(route.order) + 1):
                        path = route.detour(np.array([x, y]), next_room, np.zeros((0, 2)), 0.0)
                        if path is not None and len(path) > 1:
                            break
                        next_room = goals.next()
                    else:
                        path = np.array([[x, y], [x + sp, y]])   # stuck: stand (never seen)
                    pending = _Leg(path, robot)
        if desired is not None:
            err = _wrap(desired - yaw)
            w_cmd = max(-robot.max_yaw_rate, min(robot.max_yaw_rate, 3.0 * err))
        else:
            w_cmd = 0.0
        dw = robot.max_yaw_accel * dt
        w = max(w - dw, min(w + dw, w_cmd))
        yaw = _wrap(yaw + w * dt)
        if progress is not None and k % tick == 0:
            progress(k / n_steps)

    stamps = np.arange(n_steps) / rate
    visited = sorted(set(int(r) for r in world.rooms.room_of(world.bim, poses[:, :2]).tolist())
                     - {-1})
    return Motion(stamps, poses, out_xy, out_yaw, out_phase, reached, visited, emergency,
                  waited, replans, skipped, length)


# --------------------------------------------------------------------------------------
# Odometry and IMU
# --------------------------------------------------------------------------------------
