"""Ray casting on an occupancy grid in JAX: sphere tracing on a clearance field, finished by
an exact grid traversal.

Every cell stores its *clearance*: the radius of a disc that is free of obstacle squares
around **any** point of the cell (see :func:`~ogm2pgbm_jax.maps.distance.clearance_field`).
A ray may jump that far from wherever it is in the cell without touching an obstacle.  Near
obstacles the clearance falls to zero and the ray advances cell by cell (Amanatides & Woo
traversal with an explicit cell index), so it never slips through a corner: a one-cell-thick
diagonal wall stops it.  The reported range is the distance to the boundary of the first
obstacle cell the ray enters.

Speed on the CPU comes from avoiding lock-step divergence (REFERENCE section 8):

1. *Phase A* (all rays): pure jumps, state = one float per ray, a few cheap steps.  A ray
   "parks" once its clearance is below half a cell or it has passed its end.
2. *Phase B* (rays still short of their end): jumps + exact traversal until a hit.
Each phase runs a fixed number of steps for every ray, then only the stragglers, compacted
into arrays of a quarter of the size (and so on), so no ray waits for the slowest one.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ParameterError
from ..maps.distance import clearance_field
from ..maps.grid import OccupancyGrid, world_to_grid

# Clearance is shrunk by this many cells so that float32 rounding of a landing point cannot
# touch the obstacle that bounds the disc.
_MARGIN = 1e-3
# A ray keeps jumping (phase A) while the clearance of its cell is at least this (cells).
_PARK = 0.5
# Value of the one-cell frame around the map: zero clearance, so a ray entering the map from
# outside crosses it cell by cell.  Rays leaving the map are past their end already.
_FRAME = 0.0
_MAX_CLEARANCE = 1e6
# An extra row of this value past the frame: phase B parks a ray there once it has jumped
# past its end (its cell index alone could no longer tell).
_PAST_END = -2.0
_OBSTACLE = -1.0
# Float state holds the flat cell index exactly only below 2**24.
_MAX_PADDED_CELLS = 1 << 24

UNKNOWN_MODES = ("pass", "stop")


class RayCastMap(NamedTuple):
    """Device-side map for :func:`cast_rays` (a pytree: jit- and vmap-friendly).

    Attributes:
        field: (H + 3, W + 2) float32: clearance in cells for free cells, -1 for cells that
            stop rays, 0 in the one-cell frame outside the map, and one last row of -2 where
            rays that went past their end are parked.
        origin: (3,) map origin ``(x, y, yaw)``.
        resolution: () metres per cell.
    """

    field: jax.Array
    origin: jax.Array
    resolution: jax.Array

    @property
    def height(self) -> int:
        return self.field.shape[0] - 3

    @property
    def width(self) -> int:
        return self.field.shape[1] - 2


def ray_cast_map(grid: OccupancyGrid, unknown: str = "pass") -> RayCastMap:
    """Precompute the clearance field of ``grid`` (host side, once per map).

    Args:
        grid: the map; cells of value 100 stop rays.
        unknown: ``"pass"``: unknown cells are see-through; ``"stop"``: they stop rays as
            obstacles do.
    """
    if unknown not in UNKNOWN_MODES:
        raise ParameterError(f"unknown must be 'pass' or 'stop', got {unknown!r}")
    h, w = grid.shape
    if (h + 3) * (w + 2) >= _MAX_PADDED_CELLS:
        raise ParameterError(
            f"map of {w} x {h} cells is too large for ray casting (at most {_MAX_PADDED_CELLS - 1}"
            " cells with a one-cell frame): crop it or use a coarser resolution"
        )
    stop = grid.occupied | grid.unknown if unknown == "stop" else grid.occupied
    clearance = clearance_field(stop)
    inner = np.where(stop, _OBSTACLE, np.maximum(clearance - _MARGIN, 0.0))
    field = np.full((h + 3, w + 2), _FRAME, dtype=np.float32)
    field[1 : h + 1, 1 : w + 1] = np.minimum(inner, _MAX_CLEARANCE)
    field[h + 2] = _PAST_END
    return RayCastMap(
        field=jnp.asarray(field),
        origin=jnp.asarray(grid.origin, dtype=jnp.float32),
        resolution=jnp.asarray(grid.resolution, dtype=jnp.float32),
    )


# --------------------------------------------------------------------------------------
# Rays.  A batch of rays is described by broadcasting arrays
#   Rays(u, v, cp, sp, cb, sb, t_end)
# with the origin (u, v) in padded grid cells and the direction (cp cb - sp sb,
# sp cb + cp sb): at the top level u, v, cp, sp are (P, 1) per pose, cb, sb (1, B) per beam
# and t_end (P, B), so that no per-ray origin or direction is ever stored; compacted
# stragglers carry flat (n,) arrays with cb = 1, sb = 0.  Directions are rebuilt inside each
# step, where they cost a few multiplies instead of memory traffic.
# --------------------------------------------------------------------------------------
class _Rays(NamedTuple):
    u: jax.Array
    v: jax.Array
    cp: jax.Array
    sp: jax.Array
    cb: jax.Array
    sb: jax.Array
    t_end: jax.Array

    def direction(self) -> tuple[jax.Array, jax.Array]:
        return (
            _nonzero(self.cp * self.cb - self.sp * self.sb),
            _nonzero(self.sp * self.cb + self.cp * self.sb),
        )

    def take(self, idx: jax.Array) -> _Rays:
        """The rays ``idx`` of the flattened batch as flat arrays (index n: a ray that is done)."""
        num_beams = self.cb.shape[-1] if self.cb.ndim else 1
        row = idx // num_beams
        col = idx - row * num_beams

        def get(a, i):
            return a.reshape(-1).at[i].get(mode="fill", fill_value=0)

        if self.cb.ndim:
            dx, dy = self.direction()
            cp = jnp.broadcast_to(dx, self.t_end.shape).reshape(-1).at[idx].get(mode="fill", fill_value=0)
            sp = jnp.broadcast_to(dy, self.t_end.shape).reshape(-1).at[idx].get(mode="fill", fill_value=0)
            u, v = get(self.u, row), get(self.v, row)
        else:
            cp, sp = get(self.cp, idx), get(self.sp, idx)
            u, v = get(self.u, idx), get(self.v, idx)
        del col
        one = jnp.ones((), self.t_end.dtype)
        return _Rays(u, v, cp, sp, one, 0 * one, get(self.t_end, idx))


def _nonzero(x: jax.Array) -> jax.Array:
    # Keep direction components off zero so 1/dx stays finite (1e-12: no visible change).
    return jnp.where(jnp.abs(x) < 1e-12, jnp.where(x < 0, -1e-12, 1e-12), x)


def _flat_index(wp: int, u: jax.Array, v: jax.Array) -> jax.Array:
    """Flat index (as float32) of the padded cell holding (u, v)."""
    # Positions off the padded grid give a wrong but in-range cell through the clipping
    # gather; they only occur past a ray's end, where the cell no longer matters.
    return jnp.floor(v) * wp + jnp.floor(u)


# --------------------------------------------------------------------------------------
# Phase A: jumps only; state = t, the distance travelled (cells).
# --------------------------------------------------------------------------------------
def _phase_a_step(flat: jax.Array, wp: int, rays: _Rays, t: jax.Array) -> jax.Array:
    dx, dy = rays.direction()
    k = _flat_index(wp, rays.u + t * dx, rays.v + t * dy).astype(jnp.int32)
    f = flat.at[k].get(mode="clip")
    return jnp.where((f >= _PARK) & (t < rays.t_end), t + f, t)


# --------------------------------------------------------------------------------------
# Phase B: jumps + exact traversal.  The state is only the flat padded cell index k (held
# exactly in a float32); the distance travelled is re-derived as the distance at which the
# ray entered that cell, so every step has a single output.
# --------------------------------------------------------------------------------------
class _PhaseB(NamedTuple):
    flat: jax.Array
    wp: int
    past_end: float

    def cell(self, rays: _Rays, k: jax.Array):
        """Entry distance of the ray into cell k, and its exits along x and y."""
        wp = self.wp
        dx, dy = rays.direction()
        inv_dx, inv_dy = 1.0 / dx, 1.0 / dy
        row = jnp.floor((k + 0.5) * np.float32(1.0 / wp))
        # Rounding of the product may put row off by one on large maps: correct it exactly.
        rest = k - row * wp
        row = row + (rest >= wp).astype(k.dtype) - (rest < 0).astype(k.dtype)
        col = k - row * wp
        # The ray enters column col at its near edge, col + [dx < 0], and leaves it at the far
        # edge one cell later; (col - u) is a difference of nearby numbers, exact in float32.
        tx_in = (col - rays.u + (dx < 0).astype(k.dtype)) * inv_dx
        ty_in = (row - rays.v + (dy < 0).astype(k.dtype)) * inv_dy
        # (Clamped at 0 for the cell the ray starts in.)
        t = jnp.maximum(jnp.maximum(tx_in, ty_in), 0.0)
        return t, tx_in + jnp.abs(inv_dx), ty_in + jnp.abs(inv_dy), dx, dy

    def value(self, k: jax.Array) -> jax.Array:
        return self.flat.at[k.astype(jnp.int32)].get(mode="clip")

    def step(self, rays: _Rays, k: jax.Array) -> jax.Array:
        f = self.value(k)
        t, tx, ty, dx, dy = self.cell(rays, k)
        # Jump from the cell's entry point when the clearance reaches past the cell's exit,
        # otherwise step into the neighbour through the face the ray leaves by.  The jump
        # must clear the exit by more than float32 rounding: then the landing cell lies
        # strictly ahead along the ray, cell indices only move forward, and no ray can cycle
        # (a 45-degree ray through lattice corners otherwise could).
        t_jump = t + f
        jump = t_jump > jnp.minimum(tx, ty) + 1e-3
        k_jump = _flat_index(self.wp, rays.u + t_jump * dx, rays.v + t_jump * dy)
        k_jump = jnp.where(t_jump < rays.t_end, k_jump, self.past_end)
        k_cell = k + jnp.where(tx < ty, jnp.sign(dx), jnp.where(dy > 0, 1.0, -1.0) * self.wp)
        live = (f >= 0) & (t < rays.t_end)
        return jnp.where(live, jnp.where(jump, k_jump, k_cell), k)

    def done(self, rays: _Rays, k: jax.Array) -> jax.Array:
        return (self.value(k) < 0) | (self.cell(rays, k)[0] >= rays.t_end)

    def hit_distance(self, rays: _Rays, k: jax.Array) -> jax.Array:
        t = self.cell(rays, k)[0]
        return jnp.where((self.value(k) == _OBSTACLE) & (t <= rays.t_end), t, jnp.inf)

    def start(self, rays: _Rays, t: jax.Array) -> jax.Array:
        """Cell index of phase A's end point t (the past-end row once t >= t_end)."""
        dx, dy = rays.direction()
        k = _flat_index(self.wp, rays.u + t * dx, rays.v + t * dy)
        return jnp.where(t < rays.t_end, k, self.past_end)


# --------------------------------------------------------------------------------------
# The cascade: a fixed number of steps for everyone, then only the stragglers.
# --------------------------------------------------------------------------------------
def _cascade(pb: _PhaseB, rays: _Rays, k: jax.Array, schedule: tuple[int, ...], shrink: int,
             max_steps: int) -> jax.Array:
    """Phase B steps until every ray is done; returns the final cell indices (shape of k).

    A level runs ``schedule[0]`` steps on all its rays and keeps stepping, ``schedule[0]`` at
    a time, until at most ``1 / shrink`` of them are left; those are compacted into arrays of
    that size and handed to the next level (``schedule[1:]``), whose result is scattered
    back.  Every ray is thus compacted at most once per level and no level waits for the
    slowest ray of a larger one.  The last level loops until done (``max_steps`` is a guard
    that no ray reaches: a ray crosses a map in far fewer).  Shapes are static.
    """
    num_steps = schedule[0]

    def steps(kk):
        return jax.lax.fori_loop(0, num_steps, lambda _, x: pb.step(rays, x), kk)

    def remaining(kk):
        return jnp.sum(~pb.done(rays, kk))

    n = k.size
    capacity = n // shrink
    if len(schedule) == 1 or capacity < 256:
        def cond_last(carry):
            i, kk = carry
            return (i < max_steps) & (remaining(kk) > 0)

        def body_last(carry):
            i, kk = carry
            return i + num_steps, steps(kk)

        return jax.lax.while_loop(cond_last, body_last, (0, k))[1]

    def cond(carry):
        i, kk = carry
        return (i < max_steps) & (remaining(kk) > capacity)

    def body(carry):
        i, kk = carry
        return i + num_steps, steps(kk)

    k = jax.lax.while_loop(cond, body, (num_steps, steps(k)))[1]
    (idx,) = jnp.nonzero(~pb.done(rays, k).reshape(-1), size=capacity, fill_value=n)
    sub_rays = rays.take(idx)
    sub_k = k.reshape(-1).at[idx].get(mode="fill", fill_value=0)
    sub_k = _cascade(pb, sub_rays, sub_k, schedule[1:], shrink, max_steps)
    return k.reshape(-1).at[idx].set(sub_k, mode="drop").reshape(k.shape)


def cast_rays(
    grid: OccupancyGrid | RayCastMap,
    poses: Any,
    angles: Any,
    max_range: float,
    unknown: str = "pass",
    *,
    steps_a: int = 10,
    schedule_b: tuple[int, ...] = (4, 6, 8, 8),
    shrink: int = 4,
) -> jax.Array:
    """Ranges of the beams ``angles`` cast from every pose.

    Args:
        grid: an :class:`OccupancyGrid` (its clearance field is computed on the host) or a
            :class:`RayCastMap` from :func:`ray_cast_map` (then the call is jit-able).
        poses: (..., 3) sensor poses ``(x, y, yaw)`` in the map frame, metres / radians.
        angles: (B,) beam angles in the sensor frame, radians.
        max_range: metres; returned where no stopping cell lies within it.
        unknown: ``"pass"`` or ``"stop"`` (only used when ``grid`` is an OccupancyGrid).
        steps_a, schedule_b, shrink: steps of phase A, steps of phase B per compaction level
            and the compaction factor (tuning only: results do not depend on them).

    Returns:
        (..., B) float32 ranges in metres: the distance from the pose to the boundary of the
        first cell that stops the ray (0 when the pose is inside one); NaN for a non-finite
        pose.  A pose outside the map sees whatever its rays meet once they enter it.
    """
    rcm = grid if isinstance(grid, RayCastMap) else ray_cast_map(grid, unknown)
    poses = jnp.asarray(poses, dtype=jnp.float32)
    angles = jnp.asarray(angles, dtype=jnp.float32)
    if poses.ndim < 1 or poses.shape[-1] != 3:
        raise ParameterError(f"poses must have shape (..., 3), got {poses.shape}")
    if angles.ndim != 1:
        raise ParameterError(f"angles must have shape (B,), got {angles.shape}")
    if isinstance(max_range, (int, float)) and not max_range > 0:
        raise ParameterError(f"max_range must be > 0 metres, got {max_range!r}")
    batch = poses.shape[:-1]
    flat_poses = poses.reshape(-1, 3)
    num_beams = angles.shape[0]
    if flat_poses.shape[0] == 0 or num_beams == 0:
        return jnp.zeros((*batch, num_beams), jnp.float32)

    h, w = rcm.height, rcm.width
    u, v, yaw = world_to_grid(flat_poses[:, :2], rcm.origin, rcm.resolution, flat_poses[:, 2])
    finite = (jnp.isfinite(u) & jnp.isfinite(v) & jnp.isfinite(yaw))[:, None]
    u = jnp.where(finite[:, 0], u, 0.0)[:, None]
    v = jnp.where(finite[:, 0], v, 0.0)[:, None]
    yaw = jnp.where(finite[:, 0], yaw, 0.0)[:, None]
    rays = _Rays(
        u + 1.0, v + 1.0, jnp.cos(yaw), jnp.sin(yaw),
        jnp.cos(angles)[None, :], jnp.sin(angles)[None, :], jnp.zeros((), jnp.float32),
    )
    # Clip each ray to the map rectangle [0, w] x [0, h] (slab test).
    dx, dy = rays.direction()
    ax, bx = -u / dx, (w - u) / dx
    ay, by = -v / dy, (h - v) / dy
    t_in = jnp.maximum(jnp.maximum(jnp.minimum(ax, bx), jnp.minimum(ay, by)), 0.0)
    t_out = jnp.minimum(jnp.maximum(ax, bx), jnp.maximum(ay, by))
    max_cells = jnp.asarray(max_range, jnp.float32) / rcm.resolution
    # The end stops 1e-3 cells short of the map's far edge, so that a ray's last cell is in
    # the map or its frame, never beyond.  A ray that starts outside the map starts at its
    # entry point; one that never meets it, or has no finite pose, is done at once.
    t_end = jnp.where(finite, jnp.minimum(t_out - 1e-3, max_cells), 0.0)
    rays = rays._replace(t_end=t_end)
    t = jnp.minimum(t_in, t_end)

    # Phase A for everyone, then phase B with compaction of the stragglers.
    flat = rcm.field.reshape(-1)
    wp = rcm.field.shape[1]
    t = jax.lax.fori_loop(0, steps_a, lambda _, x: _phase_a_step(flat, wp, rays, x), t)
    pb = _PhaseB(flat, wp, float((rcm.field.shape[0] - 1) * wp))
    max_steps = 2 * (rcm.field.shape[0] + rcm.field.shape[1]) + 64
    k = _cascade(pb, rays, pb.start(rays, t), schedule_b, shrink, max_steps)
    t_hit = pb.hit_distance(rays, k)
    ranges = jnp.where(t_hit <= t_end, t_hit * rcm.resolution, max_range)
    ranges = jnp.where(finite, ranges, jnp.nan)
    return ranges.astype(jnp.float32).reshape(*batch, num_beams)
