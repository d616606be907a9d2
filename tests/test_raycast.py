import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import shared_map_params
from reference.raycast_ref import cast_rays_ref

import ogm2pgbm_jax as og


def diagonal_walls_map():
    """One-cell-thick diagonal walls in both directions, a few blocks, unknown border."""
    data = np.zeros((60, 80), np.int8)
    for i in range(5, 55):
        data[i, i + 10] = 100  # "/" wall
        data[i, 75 - i] = 100  # "\" wall
    data[20:24, 5:9] = 100
    data[:3, :] = -1
    data[:, -3:] = -1
    return og.OccupancyGrid(data, 0.1, (-2.0, 1.5, 0.0))


def poses_in(grid, n, rng, at_centres=False):
    free = np.argwhere(grid.data == 0)
    cells = free[rng.integers(0, len(free), n)]
    xy = grid.cell_centers(cells[:, 0], cells[:, 1])
    if not at_centres:
        xy = xy + rng.uniform(-0.5, 0.5, (n, 2)) * grid.resolution
    return np.c_[xy, rng.uniform(-np.pi, np.pi, n)]


def f32(a):
    """The values float32 inputs hold: both casters then see the same rays."""
    return np.asarray(a, np.float32).astype(np.float64)


def check_against_reference(grid, poses, angles, max_range, unknown="pass", min_agree=0.999):
    poses, angles = f32(poses), f32(angles)
    ranges = np.asarray(og.cast_rays(grid, poses, angles, max_range, unknown))
    strict, robust = cast_rays_ref(grid.data, grid.resolution, grid.origin, poses, angles, max_range, unknown)
    agree = np.mean(np.abs(ranges - strict) <= grid.resolution * (1 + 1e-4))
    assert agree >= min_agree, agree
    # Never beyond the inside of an obstacle cell the ray crosses (see traverse()).
    assert np.all(ranges <= robust + 1e-6), np.max(ranges - robust)
    assert np.all((ranges >= 0) & (ranges <= max_range))
    return ranges, strict


@pytest.mark.parametrize("unknown", ["pass", "stop"])
def test_diagonal_walls_random_rays(unknown):
    grid = diagonal_walls_map()
    rng = np.random.default_rng(0)
    check_against_reference(grid, poses_in(grid, 300, rng), np.linspace(-np.pi, np.pi, 360, endpoint=False), 6.0, unknown)


def test_diagonal_walls_rays_through_lattice_corners():
    # Cell-centre origins and 45-degree rays cross the diagonal walls exactly at the corner
    # shared by two wall cells: the ray must stop there, not slip through.  (Which of the
    # touching cells a tie picks is a convention, so only the robust bound is compared.)
    grid = diagonal_walls_map()
    rng = np.random.default_rng(1)
    poses = poses_in(grid, 400, rng, at_centres=True)
    poses[:, 2] = 0.0
    angles = np.array([math.pi / 4, 3 * math.pi / 4, -math.pi / 4, -3 * math.pi / 4])
    ranges = np.asarray(og.cast_rays(grid, poses, angles, 20.0))
    _, robust = cast_rays_ref(grid.data, grid.resolution, grid.origin, f32(poses), f32(angles), 20.0)
    assert np.all(ranges <= robust + 1e-6)
    # Independent check: the wall cells are col - row = 10 ("/") and col + row = 75 ("")
    # for rows 5..54; start and end of each ray must lie on the same side of both.
    crossed = 0
    for p, r_row in zip(poses, ranges):
        r0, c0 = grid.world_to_cell(p[:2])
        for a, r in zip(angles, r_row):
            end = p[:2] + max(r - 0.02, 0.0) * np.array([math.cos(a), math.sin(a)])
            r1, c1 = grid.world_to_cell(end)
            for side0, side1, rows in (
                (c0 - r0 - 10, c1 - r1 - 10, (r0, r1)),
                (c0 + r0 - 75, c1 + r1 - 75, (r0, r1)),
            ):
                if side0 * side1 < 0 and 5 <= min(rows) and max(rows) <= 54:
                    crossed += 1
    assert crossed == 0


def test_open_map_and_simple_geometry():
    data = np.zeros((50, 50), np.int8)
    data[:, 40] = 100  # a wall at x = 4.0 .. 4.1 m
    grid = og.OccupancyGrid(data, 0.1)
    poses = np.array([[1.05, 2.55, 0.0], [1.05, 2.55, math.pi], [1.05, 2.55, math.pi / 6]])
    r = np.asarray(og.cast_rays(grid, poses, np.array([0.0]), 10.0))[:, 0]
    assert r[0] == pytest.approx(4.0 - 1.05, abs=1e-4)
    assert r[1] == pytest.approx(10.0)  # leaves the map: max range
    assert r[2] == pytest.approx((4.0 - 1.05) / math.cos(math.pi / 6), abs=1e-3)


def test_special_poses():
    grid = diagonal_walls_map()
    inside_wall = grid.cell_centers(20, 30)  # data[20, 30] is on the "/" wall
    outside_left = [grid.origin[0] - 1.0, grid.origin[1] + 2.2]
    poses = np.array([[*inside_wall, 0.3], [*outside_left, 0.0], [np.nan, 1.0, 0.0], [*outside_left, math.pi]])
    r = np.asarray(og.cast_rays(grid, poses, np.array([0.0]), 30.0))[:, 0]
    assert r[0] == 0.0
    strict, _ = cast_rays_ref(grid.data, grid.resolution, grid.origin, poses[1:2], np.array([0.0]), 30.0)
    assert r[1] == pytest.approx(strict[0, 0], abs=1e-3) and r[1] > 1.0  # enters the map, hits a wall
    assert np.isnan(r[2])
    assert r[3] == 30.0  # points away from the map


def test_origin_yaw_is_honoured():
    grid = diagonal_walls_map()
    rotated = grid.replace(origin=(3.0, -1.0, 0.7))
    rng = np.random.default_rng(2)
    poses = poses_in(grid, 50, rng)
    angles = np.linspace(-2, 2, 40)
    # The same poses expressed in the rotated map's world frame see the same ranges.
    c, s = math.cos(0.7), math.sin(0.7)
    rel = poses[:, :2] - np.array(grid.origin[:2])
    moved = np.c_[3.0 + c * rel[:, 0] - s * rel[:, 1], -1.0 + s * rel[:, 0] + c * rel[:, 1], poses[:, 2] + 0.7]
    a = np.asarray(og.cast_rays(grid, poses, angles, 8.0))
    b = np.asarray(og.cast_rays(rotated, moved, angles, 8.0))
    np.testing.assert_allclose(a, b, atol=2e-3)
    check_against_reference(rotated, moved, angles, 8.0)


def test_shapes_jit_vmap_and_determinism():
    grid = diagonal_walls_map()
    rcm = og.ray_cast_map(grid)
    rng = np.random.default_rng(3)
    poses = jnp.asarray(poses_in(grid, 24, rng).reshape(2, 3, 4, 3), jnp.float32)
    angles = jnp.linspace(-1.0, 1.0, 7)
    f = jax.jit(chex.assert_max_traces(og.cast_rays, n=1), static_argnames="max_range")
    out = f(rcm, poses, angles, max_range=5.0)
    assert out.shape == (2, 3, 4, 7) and out.dtype == jnp.float32
    again = f(rcm, poses + 0.0, angles, max_range=5.0)  # new values, same shapes: no retrace
    assert np.array_equal(np.asarray(out), np.asarray(again))
    # Other programs (flattened batch, vmap) may round differently by float32 ulps only.
    flat = np.asarray(jax.jit(og.cast_rays, static_argnames="max_range")(rcm, poses.reshape(-1, 3), angles, max_range=5.0))
    np.testing.assert_allclose(np.asarray(out).reshape(-1, 7), flat, rtol=0, atol=1e-5)
    vm = jax.jit(jax.vmap(lambda p: og.cast_rays(rcm, p, angles, 5.0)))(poses.reshape(2, 12, 3))
    np.testing.assert_allclose(np.asarray(vm).reshape(-1, 7), flat, rtol=0, atol=1e-5)


def test_ranges_do_not_depend_on_blocks_or_schedule(monkeypatch):
    # The blocks of phase 1, the rounds and the compaction levels only decide when a ray
    # takes its steps, never which: every schedule gives the same ranges bit for bit.  Tiny
    # blocks with one step per round force the per-block extra rounds, several phase-2
    # levels and a padded last block.
    from ogm2pgbm_jax.sensors import raycast

    grid = diagonal_walls_map()
    rcm = og.ray_cast_map(grid)
    rng = np.random.default_rng(5)
    poses = jnp.asarray(poses_in(grid, 301, rng), jnp.float32)
    angles = jnp.linspace(-np.pi, np.pi, 101, endpoint=False)
    run = lambda **kw: np.asarray(jax.jit(lambda p, a: og.cast_rays(rcm, p, a, 6.0, **kw))(poses, angles))
    default = run()
    monkeypatch.setattr(raycast, "_BLOCK", 256)
    for kw in ({}, {"rounds": ((1, 1),), "sub_rounds": ((1, 1),), "shrink": 2}, {"rounds": ((0, 3), (2, 0))}):
        assert np.array_equal(run(**kw), default, equal_nan=True), kw


def test_sharded_casting_equals_one_device():
    # Two host devices in a fresh process: the poses split over both, an odd count (padded)
    # and a batch shape; equal bit for bit to the one-device program.
    script = """
import jax, numpy as np
jax.config.update("jax_num_cpu_devices", 2)
import ogm2pgbm_jax as og
assert len(jax.devices()) == 2
grid = og.builtin_map()
rng = np.random.default_rng(0)
free = np.argwhere(grid.free)
cells = free[rng.integers(0, len(free), 1001)]
poses = np.c_[grid.cell_centers(cells[:, 0], cells[:, 1]), rng.uniform(-3, 3, 1001)]
angles = np.linspace(-2.0, 2.0, 37)
rcm = og.ray_cast_map(grid)
one = np.asarray(jax.jit(og.cast_rays, static_argnames="max_range")(rcm, poses, angles, max_range=8.0))
two = np.asarray(og.cast_rays_sharded(grid, poses.reshape(7, 143, 3), angles, 8.0))
assert two.shape == (7, 143, 37), two.shape
assert np.array_equal(one, two.reshape(1001, 37), equal_nan=True)
print("ok")
"""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


def test_sharded_casting_on_one_device_is_cast_rays():
    grid = diagonal_walls_map()
    rcm = og.ray_cast_map(grid)
    poses = poses_in(grid, 20, np.random.default_rng(6))
    angles = np.linspace(-1.0, 1.0, 9)
    one = og.cast_rays_sharded(rcm, poses, angles, 5.0, devices=jax.devices()[:1])
    assert np.array_equal(np.asarray(one), np.asarray(og.cast_rays(rcm, poses, angles, 5.0)), equal_nan=True)
    with pytest.raises(og.ParameterError):
        og.cast_rays_sharded(grid, np.zeros((2, 2)), np.zeros(3), 5.0)
    with pytest.raises(og.ParameterError):
        og.cast_rays_sharded(grid, np.zeros((2, 3)), np.zeros(3), 0.0)


def test_bad_parameters():
    grid = diagonal_walls_map()
    with pytest.raises(og.ParameterError):
        og.cast_rays(grid, np.zeros((2, 2)), np.zeros(3), 5.0)
    with pytest.raises(og.ParameterError):
        og.cast_rays(grid, np.zeros((2, 3)), np.zeros(3), -1.0)
    with pytest.raises(og.ParameterError):
        og.cast_rays(grid, np.zeros((2, 3)), np.zeros(3), 5.0, unknown="maybe")
    assert og.cast_rays(grid, np.zeros((0, 3)), np.zeros(3), 5.0).shape == (0, 3)


def test_builtin_map_against_reference():
    grid = og.builtin_map()
    rng = np.random.default_rng(4)
    check_against_reference(grid, poses_in(grid, 200, rng), np.linspace(-np.pi, np.pi, 500, endpoint=False), 10.0)


@pytest.mark.parametrize("path", shared_map_params())
@pytest.mark.parametrize("unknown", ["pass", "stop"])
def test_shared_maps_against_reference(path, unknown):
    grid = og.load_map(path)
    rng = np.random.default_rng(5)
    check_against_reference(grid, poses_in(grid, 200, rng), np.linspace(-np.pi, np.pi, 500, endpoint=False) + 1e-3, 10.0, unknown)


def _quadrant_clearance_brute(stop, reach):
    """Square-to-square distance to the nearest stop cell ahead, per quadrant (loops)."""
    obs = np.argwhere(stop)
    out = np.empty((4, *stop.shape))
    for q in range(4):
        sx, sy = (-1 if q & 1 else 1), (-1 if q >> 1 else 1)  # q = (dx < 0) + 2 (dy < 0)
        for r in range(stop.shape[0]):
            for c in range(stop.shape[1]):
                ahead = obs[((obs[:, 0] - r) * sy >= 0) & ((obs[:, 1] - c) * sx >= 0)]
                gaps = np.maximum(np.abs(ahead - [r, c]) - 1, 0)
                d = np.hypot(gaps[:, 0], gaps[:, 1]).min() if len(ahead) else np.inf
                out[q, r, c] = min(d, reach + 1)
    return out


def test_quadrant_clearance_matches_brute_force():
    from ogm2pgbm_jax.sensors._raycast_fields import quadrant_clearance

    rng = np.random.default_rng(6)
    for density in (0.01, 0.05, 0.2):
        stop = rng.random((19, 27)) < density
        expected = _quadrant_clearance_brute(stop, 5)
        np.testing.assert_allclose(quadrant_clearance(stop, reach=5), expected, atol=1e-5)


def test_stored_field_never_exceeds_true_clearance():
    # The int16 field (rounded down, minus the margin) must stay a valid bound in every plane.
    grid = diagonal_walls_map()
    stop = grid.data == 100
    exact = _quadrant_clearance_brute(stop, 10**6)
    field = np.asarray(og.ray_cast_map(grid).field).astype(np.float64) / 64
    inner = field[:, 1:-2, 1:-1]
    assert np.all(inner[:, stop] == -1.0) and np.all(field[:, -1] == -2.0)
    assert np.all(inner[:, ~stop] <= exact[:, ~stop])
    assert np.all(inner[:, ~stop] >= 0)


def test_sincos_accuracy():
    from ogm2pgbm_jax.sensors._raycast_fields import sincos

    rng = np.random.default_rng(7)
    x = np.r_[rng.uniform(-1e4, 1e4, 20000), np.arange(-8, 9) * (np.pi / 4), 0.0, -0.0]
    x = x.astype(np.float32)
    s, c = (np.asarray(a, np.float64) for a in jax.jit(sincos)(x))
    np.testing.assert_allclose(s, np.sin(x.astype(np.float64)), rtol=0, atol=2e-7)
    np.testing.assert_allclose(c, np.cos(x.astype(np.float64)), rtol=0, atol=2e-7)
