"""Ray casting on an occupancy grid in JAX: sphere tracing on a clearance field, finished by
an exact grid traversal.

Every cell stores its *clearance*: the radius of a disc that is free of obstacle squares
around **any** point of the cell (see :func:`~ogm2pgbm_jax.maps.distance.clearance_field`).
A ray may jump that far from wherever it is in the cell without touching an obstacle.  The
field holds one clearance per direction quadrant (signs of dx, dy): a ray can only meet the
obstacles ahead of it, so it only needs the clearance to those
(:func:`~ogm2pgbm_jax.sensors._raycast_fields.quadrant_clearance`); rays along walls they do
not approach then jump instead of walking cell by cell.  Near
obstacles the clearance falls to zero and the ray advances cell by cell (Amanatides & Woo
traversal with an explicit cell index), so it never slips through a corner: a one-cell-thick
diagonal wall stops it.  The reported range is the distance to the boundary of the first
obstacle cell the ray enters.

Speed on the CPU comes from avoiding lock-step divergence (REFERENCE section 8) and from
keeping the working arrays in cache:

* *phase A* steps only jump; their state is one float per ray and they are cheap.  A ray
  parks once its cell is next to an obstacle (clearance below half a cell);
* *phase B* steps jump or walk cell by cell; their state is the cell index;
* *blocks*: the rays are taken 16384 at a time (``lax.map``), each block building its rays
  from the poses and running the first round (a few A steps, then a few B steps) while its
  arrays stay in cache; passes over all 10^6 rays at once are bound by memory, not by the
  marching.  Each block compacts its stragglers (at most a quarter of it: more rounds run
  until then);
* the stragglers of all blocks then go on together in rounds of A and B steps, compacted
  again into arrays of a quarter of the size (and so on), so no ray waits for the slowest.

A ray's steps never depend on the blocks, rounds or levels it runs in: every schedule
gives the same ranges bit for bit.  :func:`cast_rays_sharded` splits the poses over
several devices (one JAX CPU device per core on a CPU).

The field is int16 in 1/64 cells (rounded down, so never larger than the true clearance): half
the float32 memory per plane, so the four planes of a large map stay in cache.
Direction cosines use a polynomial sincos (XLA's CPU sin / cos cost as much as the whole
setup).
"""

from __future__ import annotations

import functools
import weakref
from typing import Any, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from .._sharding import shard_map
from ..errors import ParameterError
from ..maps.distance import clearance_field
from ..maps.grid import OccupancyGrid, world_to_grid
from ._raycast_fields import QUADRANTS, quadrant_clearance, sincos

# Clearance is shrunk by this many cells so that float32 rounding of a landing point cannot
# touch the obstacle that bounds the disc.
_MARGIN = 1e-3
# A ray keeps jumping (phase A) while the clearance of its cell is at least this (cells).
_PARK = 0.5
# Value of the one-cell frame around the map: zero clearance, so a ray entering the map from
# outside crosses it cell by cell.  Rays leaving the map are past their end already.
_FRAME = 0.0
# The field is stored as int16 in units of 1 / _SCALE cells.
_SCALE = 64
_MAX_CLEARANCE = 32767 // _SCALE - 1
# Quadrant clearance is computed exactly up to this many cells (the isotropic clearance
# takes over beyond).
_QUADRANT_REACH = 16
# An extra row of this value past the frame: phase B parks a ray there once it has jumped
# past its end (its cell index alone could no longer tell).
_PAST_END = -2.0
_OBSTACLE = -1.0
# Stored value of _PAST_END (fill value of gathers outside the field).
_PAST_FILL = int(_PAST_END * _SCALE)
# Float state holds the flat cell index exactly only below 2**24.
_MAX_PADDED_CELLS = 1 << 24

UNKNOWN_MODES = ("pass", "stop")


class RayCastMap(NamedTuple):
    """Device-side map for :func:`cast_rays` (a pytree: jit- and vmap-friendly).

    Attributes:
        field: (4, H + 3, W + 2) int16, in 1/64 cells, one plane per direction quadrant
            ``(dx < 0) + 2 (dy < 0)``: clearance for free cells, -1 for cells that stop rays,
            0 in the one-cell frame outside the map, and one last row of -2 where rays that
            went past their end are parked.
        origin: (3,) map origin ``(x, y, yaw)``.
        resolution: () metres per cell.
    """

    field: jax.Array
    origin: jax.Array
    resolution: jax.Array

    @property
    def height(self) -> int:
        return self.field.shape[-2] - 3

    @property
    def width(self) -> int:
        return self.field.shape[-1] - 2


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
    field = np.full((QUADRANTS, h + 3, w + 2), _FRAME, dtype=np.float32)
    # Both the isotropic and the quadrant clearance are valid bounds: take the larger.
    for q, quad in enumerate(quadrant_clearance(stop, _QUADRANT_REACH)):
        inner = np.where(stop, _OBSTACLE, np.maximum(np.maximum(clearance, quad) - _MARGIN, 0.0))
        field[q, 1 : h + 1, 1 : w + 1] = np.minimum(inner, _MAX_CLEARANCE)
    field[:, h + 2] = _PAST_END
    # Rounded down: the stored clearance never exceeds the true one; -1 and -2 stay exact.
    field = np.floor(field * _SCALE).astype(np.int16)
    return RayCastMap(
        field=jnp.asarray(field),
        origin=jnp.asarray(grid.origin, dtype=jnp.float32),
        resolution=jnp.asarray(grid.resolution, dtype=jnp.float32),
    )


# --------------------------------------------------------------------------------------
# Rays.  A batch of rays is flat (n,) arrays
#   Rays(cu, cv, u, v, dx, dy, t_end)
# with the origin (cu + u, cv + v) in padded grid cells, the direction (dx, dy) and the end
# t_end (cells along the ray).
# --------------------------------------------------------------------------------------
class _Rays(NamedTuple):
    # The origin is (cu + u, cv + v): integer cell coordinates cu, cv and a fraction u, v in
    # [0, 1).  Distances to cell faces are then computed from small numbers, which keeps
    # float32 exact where a face is nearly parallel to the ray (an error in u becomes an
    # error of u / dx in distance).
    cu: jax.Array
    cv: jax.Array
    u: jax.Array
    v: jax.Array
    dx: jax.Array
    dy: jax.Array
    t_end: jax.Array

    def direction(self) -> tuple[jax.Array, jax.Array]:
        # + 1e-30 keeps a component that cancels to exactly 0 (yaw = -beam angle) off zero,
        # so 1/dx stays finite; it changes no other value.
        return self.dx + 1e-30, self.dy + 1e-30

    def take(self, idx: jax.Array) -> _Rays:
        """Rays ``idx`` (index n: a ray that is done)."""
        return _Rays(*(a.at[idx].get(mode="fill", fill_value=0) for a in self))


def _flat_index(wp: int, rays: _Rays, t: jax.Array, dx: jax.Array, dy: jax.Array) -> jax.Array:
    """Flat index (as float32) of the padded cell at distance t along the rays."""
    # Positions off the padded grid give a wrong but in-range cell through the clipping
    # gather; they only occur past a ray's end, where the cell no longer matters.
    return (rays.cv + jnp.floor(rays.v + t * dy)) * wp + rays.cu + jnp.floor(rays.u + t * dx)


def _decode(stored: jax.Array) -> jax.Array:
    return stored.astype(jnp.float32) * np.float32(1 / _SCALE)


class _Marcher(NamedTuple):
    """The two kinds of step on one field, and the conversions between their states.

    Phase A: state t, the distance travelled (cells); it only jumps, and parks a ray whose
    cell has a clearance below half a cell.  Phase B: state k, the flat padded cell index,
    held exactly in a float32; the distance is re-derived as where the ray entered cell k,
    so each step has a single output.  It jumps where the clearance allows and otherwise
    walks cell by cell.
    """

    flat: jax.Array  # the field flattened: plane q starts at q * plane
    wp: int
    plane: int
    past_end: float
    large: bool  # more than 2**22 padded cells: row = k // wp needs an exact correction

    # --- phase A -------------------------------------------------------------------------
    def step_a(self, rays: _Rays, t: jax.Array) -> jax.Array:
        dx, dy = rays.direction()
        k = _flat_index(self.wp, rays, t, dx, dy).astype(jnp.int32) + self.quadrant(dx, dy)
        f = _decode(self.flat.at[k].get(mode="fill", fill_value=0))
        # No check against t_end here (one array less to stream): a ray past its end may
        # jump on through cells that no longer matter; to_cell() parks it past the end.
        return jnp.where(f >= _PARK, t + f, t)

    # --- phase B -------------------------------------------------------------------------
    def quadrant(self, dx: jax.Array, dy: jax.Array) -> jax.Array:
        """Offset (int32) of the field plane of the rays' direction quadrant."""
        return jnp.where(dx < 0, self.plane, 0) + jnp.where(dy < 0, 2 * self.plane, 0)

    def value(self, k: jax.Array) -> jax.Array:
        """Field value of cell k in plane 0 (enough to tell free / stop / past end)."""
        return _decode(self.flat.at[k.astype(jnp.int32)].get(mode="fill", fill_value=_PAST_FILL))

    def cell(self, rays: _Rays, k: jax.Array):
        """Entry distance of the ray into cell k, its exits along x and y, and 1/dx, 1/dy."""
        wp = self.wp
        dx, dy = rays.direction()
        inv_dx, inv_dy = 1.0 / dx, 1.0 / dy
        row = jnp.floor((k + 0.5) * np.float32(1.0 / wp))
        if self.large:  # rounding of the product may put row off by one: correct it
            rest = k - row * wp
            row = row + (rest >= wp).astype(k.dtype) - (rest < 0).astype(k.dtype)
        col = k - row * wp
        # The ray enters column col at its near edge, col + [dx < 0], and leaves it at the far
        # edge one cell later; col - cu is an exact small integer, u a fraction.
        tx_in = ((col - rays.cu) - rays.u + (dx < 0).astype(k.dtype)) * inv_dx
        ty_in = ((row - rays.cv) - rays.v + (dy < 0).astype(k.dtype)) * inv_dy
        # (Clamped at 0 for the cell the ray starts in.)
        t = jnp.maximum(jnp.maximum(tx_in, ty_in), 0.0)
        return t, tx_in + jnp.abs(inv_dx), ty_in + jnp.abs(inv_dy), dx, dy

    def step_b(self, rays: _Rays, k: jax.Array) -> jax.Array:
        t, tx, ty, dx, dy = self.cell(rays, k)
        k_q = k.astype(jnp.int32) + self.quadrant(dx, dy)
        f = _decode(self.flat.at[k_q].get(mode="fill", fill_value=_PAST_FILL))
        # Jump from the cell's entry point when the clearance reaches past the cell's exit,
        # otherwise step into the neighbour through the face the ray leaves by.  The jump
        # must clear the exit by more than float32 rounding: then the landing cell lies
        # strictly ahead along the ray, cell indices only move forward, and no ray can cycle
        # (a 45-degree ray through lattice corners otherwise could).
        t_jump = t + f
        jump = t_jump > jnp.minimum(tx, ty) + 1e-3
        k_jump = _flat_index(self.wp, rays, t_jump, dx, dy)
        k_jump = jnp.where(t_jump < rays.t_end, k_jump, self.past_end)
        k_cell = k + jnp.where(tx < ty, jnp.where(dx > 0, 1.0, -1.0), jnp.where(dy > 0, 1.0, -1.0) * self.wp)
        live = (f >= 0) & (t < rays.t_end)
        return jnp.where(live, jnp.where(jump, k_jump, k_cell), k)

    # --- conversions ---------------------------------------------------------------------
    def to_cell(self, rays: _Rays, t: jax.Array) -> jax.Array:
        """Phase A -> B: the cell at distance t (the past-end row once t >= t_end)."""
        dx, dy = rays.direction()
        k = _flat_index(self.wp, rays, t, dx, dy)
        return jnp.where(t < rays.t_end, k, self.past_end)

    def to_distance(self, rays: _Rays, k: jax.Array) -> jax.Array:
        """Phase B -> A: just past the entry into cell k (t_end for a ray past its end)."""
        t = self.cell(rays, k)[0] + 1e-4
        return jnp.where(k == self.past_end, rays.t_end, t)

    def round(self, rays: _Rays, k: jax.Array, steps_a: int, steps_b: int) -> jax.Array:
        """Cheap jumps for the rays in the open, then exact steps; rays that hit stay put."""
        if steps_a:
            hit = self.value(k) == _OBSTACLE
            t = self.to_distance(rays, k)
            t = jax.lax.fori_loop(0, steps_a, lambda _, x: self.step_a(rays, x), t, )
            k = jnp.where(hit, k, self.to_cell(rays, t))
        k = jax.lax.fori_loop(0, steps_b, lambda _, x: self.step_b(rays, x), k, unroll=True)
        # Materialize k: its consumers (masks, gathers, the next round) would otherwise each
        # get their own copy of the unrolled steps fused in.
        return jax.lax.optimization_barrier(k)

    def done(self, rays: _Rays, k: jax.Array) -> jax.Array:
        return (self.value(k) < 0) | (self.cell(rays, k)[0] >= rays.t_end)

    def hit_distance(self, rays: _Rays, k: jax.Array) -> jax.Array:
        t = self.cell(rays, k)[0]
        return jnp.where((self.value(k) == _OBSTACLE) & (t <= rays.t_end), t, jnp.inf)

    # --- the cascade ---------------------------------------------------------------------
    def until_at_most(self, rays: _Rays, k: jax.Array, limit: int, steps: tuple[int, int],
                      max_rounds: int) -> tuple[jax.Array, jax.Array]:
        """Rounds of ``steps`` while more than ``limit`` rays are left; returns the cell
        indices and the mask of the rays not done (``max_rounds`` is a guard no ray reaches)."""

        def cond(carry):
            i, _, left = carry
            return (i < max_rounds) & (jnp.sum(left) > limit)

        def body(carry):
            i, kk, _ = carry
            kk = self.round(rays, kk, *steps)
            return i + 1, kk, ~self.done(rays, kk)

        _, k, left = jax.lax.while_loop(cond, body, (0, k, ~self.done(rays, k)))
        return k, left

    def cascade(self, rays: _Rays, k: jax.Array, rounds, sub_rounds, shrink: int, max_rounds: int):
        """Rounds until every ray is done; returns the final cell indices (shape of k).

        The rounds ``rounds`` run on all rays; then, while more than ``1 / shrink`` of them
        are left, ``sub_rounds[-1]`` repeats; the rest are compacted into arrays of that size
        and handed to the next level (which runs ``sub_rounds``), whose result is scattered
        back.  Every ray is compacted at most once per level and no level waits for the
        slowest ray of a larger one.  The last level repeats its last round until done
        (``max_rounds`` is a guard that no ray reaches).  Shapes are static.
        """
        for steps_a, steps_b in rounds:
            k = self.round(rays, k, steps_a, steps_b)
        last = sub_rounds[-1]

        n = k.size
        capacity = n // shrink
        limit = capacity if capacity >= 256 else 0

        k, left = self.until_at_most(rays, k, limit, last, max_rounds)
        if not limit:
            return k
        idx = _compact(left.reshape(-1), capacity)
        sub_k = k.reshape(-1).at[idx].get(mode="fill", fill_value=0)
        sub_k = self.cascade(rays.take(idx), sub_k, sub_rounds, sub_rounds, shrink, max_rounds)
        return k.reshape(-1).at[idx].set(sub_k, mode="drop").reshape(k.shape)


# Steps (phase A, phase B) per round: the first in the blocks of phase 1, then on each level
# of stragglers.  (Tuned on the Willow Garage map; A steps are not unrolled: XLA duplicates
# the chain of an unrolled A loop into every gather.  With the quadrant clearance three
# quarters of random rays are done after the first round.)
_ROUNDS = ((6, 2),)
_SUB_ROUNDS = ((4, 2),)
# Rays per block of phase 1.
_BLOCK = 16384


# The clearance fields of the grids cast_rays was called with, by id(grid) and unknown mode:
# computed once per grid (a grid's data is read-only), dropped when the grid is.
_FIELDS: dict[int, dict[str, RayCastMap]] = {}


def _ray_cast_map_of(grid: OccupancyGrid | RayCastMap, unknown: str) -> RayCastMap:
    if isinstance(grid, RayCastMap):
        return grid
    if not isinstance(grid, OccupancyGrid):
        raise ParameterError(f"grid must be an OccupancyGrid or a RayCastMap, got "
                             f"{type(grid).__name__}")
    per_mode = _FIELDS.get(id(grid))
    if per_mode is None:
        per_mode = _FIELDS[id(grid)] = {}
        weakref.finalize(grid, _FIELDS.pop, id(grid), None)
    if unknown not in per_mode:
        per_mode[unknown] = ray_cast_map(grid, unknown)
    return per_mode[unknown]


def _inputs(grid, poses, angles, max_range, unknown):
    """The checked inputs of :func:`cast_rays`: (RayCastMap, float32 poses, float32 angles)."""
    rcm = _ray_cast_map_of(grid, unknown)
    poses = jnp.asarray(poses, dtype=jnp.float32)
    angles = jnp.asarray(angles, dtype=jnp.float32)
    if poses.ndim < 1 or poses.shape[-1] != 3:
        raise ParameterError(f"poses must have shape (..., 3), got {poses.shape}")
    if angles.ndim != 1:
        raise ParameterError(f"angles must have shape (B,), got {angles.shape}")
    if isinstance(max_range, (int, float)) and not max_range > 0:
        raise ParameterError(f"max_range must be > 0 metres, got {max_range!r}")
    return rcm, poses, angles


def cast_rays(
    grid: OccupancyGrid | RayCastMap,
    poses: Any,
    angles: Any,
    max_range: float,
    unknown: str = "pass",
    *,
    rounds: tuple[tuple[int, int], ...] = _ROUNDS,
    sub_rounds: tuple[tuple[int, int], ...] = _SUB_ROUNDS,
    shrink: int = 4,
) -> jax.Array:
    """Ranges of the beams ``angles`` cast from every pose (jitted: call it as it is).

    Args:
        grid: an :class:`OccupancyGrid` (its clearance field is computed on the host on the
            first call and kept for the grid's lifetime, per ``unknown`` mode) or a
            :class:`RayCastMap` from :func:`ray_cast_map`.
        poses: (..., 3) sensor poses ``(x, y, yaw)`` in the map frame, metres / radians.
        angles: (B,) beam angles in the sensor frame, radians.
        max_range: metres; returned where no stopping cell lies within it (traced: a new
            value does not recompile).
        unknown: ``"pass"`` or ``"stop"`` (only used when ``grid`` is an OccupancyGrid).
        rounds, sub_rounds, shrink: the step schedule (tuning only: results do not depend
            on it).

    Returns:
        (..., B) float32 ranges in metres: the distance from the pose to the boundary of the
        first cell that stops the ray (0 when the pose is inside one); NaN for a non-finite
        pose.  A pose outside the map sees whatever its rays meet once they enter it.
        (Yaws and beam angles are meant in radians of modest size: beyond |1e5| their
        float32 cosines lose accuracy.)

    The kernel is compiled once per input shape and schedule; inside a ``jax.jit`` it is
    inlined.
    """
    rcm, poses, angles = _inputs(grid, poses, angles, max_range, unknown)
    return _cast_rays_jit(rcm, poses, angles, jnp.asarray(max_range, jnp.float32),
                          rounds=rounds, sub_rounds=sub_rounds, shrink=shrink)


@functools.partial(jax.jit, static_argnames=("rounds", "sub_rounds", "shrink"))
def _cast_rays_jit(rcm: RayCastMap, poses: jax.Array, angles: jax.Array, max_range: jax.Array,
                   *, rounds, sub_rounds, shrink) -> jax.Array:
    """The kernel of :func:`cast_rays` (checked float32 inputs)."""
    batch = poses.shape[:-1]
    flat_poses = poses.reshape(-1, 3)
    num_beams = angles.shape[0]
    if flat_poses.shape[0] == 0 or num_beams == 0:
        return jnp.zeros((*batch, num_beams), jnp.float32)

    h, w = rcm.height, rcm.width
    u, v, yaw = world_to_grid(flat_poses[:, :2], rcm.origin, rcm.resolution, flat_poses[:, 2])
    finite = jnp.isfinite(u) & jnp.isfinite(v) & jnp.isfinite(yaw)
    u, v, yaw = (jnp.where(finite, a, 0.0) for a in (u, v, yaw))
    (sp, cp), (sb, cb) = sincos(yaw), sincos(angles)
    max_cells = jnp.asarray(max_range, jnp.float32) / rcm.resolution
    num_rays = flat_poses.shape[0] * num_beams

    def rays_of(r: jax.Array):
        """The rays of flat indices r (pose r // B, beam r % B) as flat arrays; an index
        >= num_rays is a ray that is done before it starts."""
        # r // B without an integer division (which the CPU does one element at a time):
        # a float32 quotient, corrected by one where it rounded across a multiple of B.
        pose = jnp.floor((r.astype(jnp.float32) + 0.5) * np.float32(1 / num_beams)).astype(jnp.int32)
        beam = r - pose * num_beams
        pose = pose + (beam >= num_beams).astype(jnp.int32) - (beam < 0).astype(jnp.int32)
        beam = r - pose * num_beams

        def get(a, i):
            return a.at[i].get(mode="fill", fill_value=0)

        uu, vv, cpp, spp, ok = get(u, pose), get(v, pose), get(cp, pose), get(sp, pose), get(finite, pose)
        cbb, sbb = get(cb, beam), get(sb, beam)
        ok = ok & (r < num_rays)
        ray_dx, ray_dy = cpp * cbb - spp * sbb, spp * cbb + cpp * sbb
        dx, dy = ray_dx + 1e-30, ray_dy + 1e-30
        cu, cv = jnp.floor(uu), jnp.floor(vv)
        # Where each ray leaves the map rectangle [0, w] x [0, h]; the end stops 1e-3 cells
        # short of it, so that a ray's last cell is in the map or its frame, never beyond.
        t_out = jnp.minimum(((dx > 0) * w - uu) / dx, ((dy > 0) * h - vv) / dy)
        t_end = jnp.where(ok, jnp.minimum(t_out - 1e-3, max_cells), 0.0)
        rays = _Rays(cu + 1.0, cv + 1.0, uu - cu, vv - cv, ray_dx, ray_dy, t_end)
        # Rays from poses outside the map start where they enter it (or past their end).
        inside = (uu >= 0) & (uu <= w) & (vv >= 0) & (vv <= h)
        t_in = jnp.maximum(jnp.minimum(-uu / dx, (w - uu) / dx), jnp.minimum(-vv / dy, (h - vv) / dy))
        t0 = jnp.where(inside, 0.0, jnp.minimum(jnp.maximum(t_in, 0.0), t_end))
        return rays, t0, ok

    field = rcm.field
    hp, wp = field.shape[-2:]
    marcher = _Marcher(field.reshape(-1), wp, hp * wp, float((hp - 1) * wp), hp * wp > (1 << 22))
    max_rounds = 2 * (hp + wp) + 64

    def ranges_of(rays, k, ok):
        t_hit = marcher.hit_distance(rays, k)
        ranges = jnp.where(t_hit <= rays.t_end, t_hit * rcm.resolution, max_range)
        return jnp.where(ok, ranges, jnp.nan)

    # Phase 1, block by block (a block's arrays stay in cache): the first round on every
    # ray; the stragglers of each block (at most a 1 / shrink of it, more rounds run
    # until then) are compacted and carry on together in phase 2.
    block = min(_BLOCK, -(-num_rays // 256) * 256)
    num_blocks = -(-num_rays // block)
    cap = block // shrink
    first_a, first_b = rounds[0]
    last = sub_rounds[-1]

    def first_round(i):
        r = i * block + jnp.arange(block, dtype=jnp.int32)
        rays, t, ok = rays_of(r)
        t = jax.lax.fori_loop(0, first_a, lambda _, x: marcher.step_a(rays, x), t)
        k = marcher.to_cell(rays, t)
        k = jax.lax.fori_loop(0, first_b, lambda _, x: marcher.step_b(rays, x), k)
        for steps_a, steps_b in rounds[1:]:
            k = marcher.round(rays, k, steps_a, steps_b)
        k, left = marcher.until_at_most(rays, k, cap, last, max_rounds)
        local = _compact(left, cap)
        k_left = k.at[local].get(mode="fill", fill_value=0)
        r_left = jnp.where(local < block, i * block + local, num_blocks * block)
        return ranges_of(rays, k, ok), r_left, k_left

    ranges, r_left, k_left = jax.lax.map(first_round, jnp.arange(num_blocks, dtype=jnp.int32))
    # Phase 2: the stragglers of all blocks, compacted level by level.
    r_left, k_left = r_left.reshape(-1), k_left.reshape(-1)
    rays, _, ok = rays_of(r_left)
    k_left = marcher.cascade(rays, k_left, sub_rounds, sub_rounds, shrink, max_rounds)
    ranges = ranges.reshape(-1).at[r_left].set(ranges_of(rays, k_left, ok), mode="drop")
    return ranges[:num_rays].astype(jnp.float32).reshape(*batch, num_beams)


def _compact(mask: jax.Array, size: int) -> jax.Array:
    """Indices of the first ``size`` True entries of the 1-D ``mask``, in order, padded with
    ``len(mask)`` (a running count and a scatter: cheaper than ``jnp.nonzero`` on the CPU)."""
    n = mask.shape[0]
    count = jax.lax.associative_scan(jnp.add, mask.astype(jnp.int32))
    slot = jnp.where(mask, count - 1, size)
    return jnp.full(size, n, jnp.int32).at[slot].set(jnp.arange(n, dtype=jnp.int32), mode="drop")


def cast_rays_sharded(
    grid: OccupancyGrid | RayCastMap,
    poses: Any,
    angles: Any,
    max_range: float,
    unknown: str = "pass",
    *,
    devices: Sequence[jax.Device] | None = None,
) -> jax.Array:
    """:func:`cast_rays` with the poses split over several devices, one shard each.

    The poses are laid out over a 1-D mesh of ``devices`` (default: this process's devices)
    and every device casts the rays of its own poses under ``shard_map``; a ray's range
    does not depend on its shard, so the result equals the jitted :func:`cast_rays` bit for
    bit.  On
    a CPU this is how JAX uses several cores for one batch of rays: start JAX with one CPU
    device per core (``jax.config.update("jax_num_cpu_devices", os.cpu_count())`` before
    the first computation, or ``XLA_FLAGS=--xla_force_host_platform_device_count=N``).
    With one device, or fewer poses than devices, it is :func:`cast_rays`.

    Called on the host (not traceable): a jitted program is built once per device set.
    """
    rcm, poses, angles = _inputs(grid, poses, angles, max_range, unknown)
    devs = tuple(devices) if devices is not None else tuple(jax.local_devices())
    batch = poses.shape[:-1]
    flat = poses.reshape(-1, 3)
    n = flat.shape[0]
    if len(devs) < 2 or n < len(devs):
        return cast_rays(rcm, poses, angles, max_range)
    # Pad to a multiple of the device count with non-finite poses (done at once, dropped).
    pad = -n % len(devs)
    if pad:
        flat = jnp.concatenate([flat, jnp.full((pad, 3), jnp.nan, jnp.float32)])
    mesh, caster = _sharded_caster(devs)
    split, whole = NamedSharding(mesh, P("poses")), NamedSharding(mesh, P())
    args = (jax.device_put(flat, split),
            *jax.device_put((angles, rcm, jnp.asarray(max_range, jnp.float32)), whole))
    ranges = caster(*args)
    return (ranges[:n] if pad else ranges).reshape(*batch, angles.shape[0])


@functools.lru_cache(maxsize=8)
def _sharded_caster(devices: tuple[jax.Device, ...]):
    mesh = Mesh(np.asarray(devices), ("poses",))
    body = shard_map(lambda p, a, r, m: cast_rays(r, p, a, m), mesh,
                     (P("poses"), P(), P(), P()), P("poses"))
    return mesh, jax.jit(body)
