"""Differentiable alignment: recovery of known offsets, gradients, deviation maps, bad input."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from conftest import SHARED_DATA

import ogm2pgbm_jax as og
from ogm2pgbm_jax import se2
from ogm2pgbm_jax.align import (Field, align_maps, align_points, deviation_map, distance_target,
                                face_points, occupied_points, points_loss, sample, start_grid)
from ogm2pgbm_jax.errors import ParameterError
from ogm2pgbm_jax.maps import OccupancyGrid

OGM_EMPTY = SHARED_DATA / "maps" / "ogm2pgbm_office" / "OGM_empty.yaml"


def moved_copy(grid: OccupancyGrid, T: np.ndarray, rng: np.random.Generator,
               furniture: int = 40, noise: float = 0.002):
    """The grid's world as seen from a frame F with ``T_grid_F = T``: resampled (nearest) onto
    an axis-aligned grid of F, plus furniture rectangles and salt noise in free space.
    Returns the copy and the mask of the furniture cells."""
    h, w = grid.shape
    res = grid.resolution
    centre = np.array([grid.origin[0] + w * res / 2, grid.origin[1] + h * res / 2])
    centre_f = se2.transform_points(se2.inverse(T), centre[None])[0]
    origin_f = np.r_[centre_f - np.array([w, h]) * res / 2, 0.0]
    rows, cols = np.mgrid[0:h, 0:w]
    xy_f = np.stack([origin_f[0] + (cols + 0.5) * res, origin_f[1] + (rows + 0.5) * res], -1)
    r, c = grid.world_to_cell(se2.transform_points(T, xy_f.reshape(-1, 2)).reshape(h, w, 2))
    ok = (r >= 0) & (r < h) & (c >= 0) & (c < w)
    data = np.full((h, w), -1, np.int8)
    data[ok] = grid.data[r[ok], c[ok]]
    furn = np.zeros((h, w), bool)
    free = np.argwhere(data == 0)
    for _ in range(furniture):
        r0, c0 = free[rng.integers(len(free))]
        fh, fw = rng.integers(5, 25, 2)
        furn[r0:r0 + fh, c0:c0 + fw] |= data[r0:r0 + fh, c0:c0 + fw] == 0
    data[furn] = 100
    salt = (rng.random((h, w)) < noise) & (data == 0)
    data[salt] = 100
    return OccupancyGrid(data, res, tuple(origin_f)), furn


def pose_error(truth, found):
    e = se2.between(np.asarray(truth), np.asarray(found))
    return math.hypot(e[0], e[1]), abs(math.degrees(e[2]))


def check_recovery(grid, seed, trials):
    rng = np.random.default_rng(seed)
    for _ in range(trials):
        T = np.r_[rng.uniform(-2, 2, 2), math.radians(rng.uniform(-30, 30))]
        source, _ = moved_copy(grid, T, rng)
        m = align_maps(source, grid)
        assert len(m.result.starts) <= 64
        dt, dyaw = pose_error(T, m.pose)
        assert dt <= 0.02 and dyaw <= 0.2, (T, m.pose)


def test_align_maps_recovers_a_known_offset_on_the_builtin_map():
    check_recovery(og.builtin_map(), seed=0, trials=2)


@pytest.mark.skipif(not OGM_EMPTY.exists(), reason="../shared/data not present")
def test_align_maps_recovers_a_known_offset_on_ogm_empty():
    check_recovery(og.load_map(OGM_EMPTY), seed=1, trials=3)


def test_start_grid_keeps_the_guess_and_covers_the_range():
    init = np.array([0.5, -0.2, 0.1])
    starts = start_grid(init, 63, 2.0, 30.0)
    assert len(starts) <= 63
    assert np.isclose(starts, init).all(axis=1).any()
    off = se2.compose(starts, se2.inverse(init)[None])
    assert np.isclose(np.abs(off[:, :2]).max(), 2.0) and np.isclose(np.degrees(np.abs(off[:, 2]).max()), 30.0)


def test_lm_alone_and_scale_estimation_on_points():
    grid = og.builtin_map()
    pts = occupied_points(grid)[::7]
    truth = np.array([0.12, -0.08, math.radians(2.0)])
    s = 1.03
    # Source points: target points mapped by the inverse similarity.
    c, sn = math.cos(truth[2]), math.sin(truth[2])
    rot_t = np.array([[c, sn], [-sn, c]])
    src = ((pts - truth[:2]) @ rot_t.T) / s
    res = align_points(src, grid, optimizer="lm", with_scale=True, lm_iterations=60)
    assert res.scale == pytest.approx(s, abs=2e-3)
    dt, dyaw = pose_error(truth, res.pose)
    assert dt < 0.01 and dyaw < 0.05
    res = align_points(src, grid, optimizer=optax.sgd(1e-3), steps=5, with_scale=False)
    assert res.scale == 1.0


# --------------------------------------------------------------------------------------
# gradients
# --------------------------------------------------------------------------------------
def _field64(grid):
    f = distance_target(grid, 2.0)
    return Field(jnp.asarray(np.asarray(f.values), jnp.float64), jnp.asarray(grid.origin, jnp.float64),
                 jnp.float64(grid.resolution), jnp.float64(2.0))


def test_gradients_agree_with_finite_differences():
    grid = og.builtin_map()
    with jax.enable_x64(True):
        field = _field64(grid)
        rng = np.random.default_rng(2)
        pts = jnp.asarray(occupied_points(grid)[::40] + rng.normal(0, 0.1, (1, 2)))
        w = jnp.ones(len(pts))
        params = jnp.array([0.03, -0.05, 0.01, 0.02])

        def f_params(p):
            return points_loss(p, pts, w, field, "cauchy", 0.2)

        def f_map(origin, res):
            return points_loss(params, pts, w, field._replace(origin=origin, resolution=res),
                               "huber", 0.2)

        g = jax.grad(f_params)(params)
        eps = 1e-6
        for k in range(4):
            e = jnp.zeros(4).at[k].set(eps)
            fd = (f_params(params + e) - f_params(params - e)) / (2 * eps)
            assert float(g[k]) == pytest.approx(float(fd), rel=1e-4, abs=1e-8)
        go, gr = jax.grad(f_map, argnums=(0, 1))(field.origin, field.resolution)
        for k in range(3):
            e = jnp.zeros(3).at[k].set(eps)
            fd = (f_map(field.origin + e, field.resolution) - f_map(field.origin - e, field.resolution)) / (2 * eps)
            assert float(go[k]) == pytest.approx(float(fd), rel=1e-4, abs=1e-8)
        fd = (f_map(field.origin, field.resolution + eps) - f_map(field.origin, field.resolution - eps)) / (2 * eps)
        assert float(gr) == pytest.approx(float(fd), rel=1e-4, abs=1e-8)
        assert float(jnp.abs(gr)) > 0


@pytest.mark.parametrize("offset", [0.0, 1e3, 1e9])
def test_gradients_are_finite_at_the_border_and_far_outside(offset):
    grid = og.builtin_map()
    field = distance_target(grid, 2.0)
    h, w = grid.shape
    # Points on the border lines of the map and beyond, shifted out by `offset` metres.
    border = np.array([[grid.origin[0], grid.origin[1] + 3.0], [grid.origin[0] + w * grid.resolution, 5.0],
                       [10.0, grid.origin[1]], [7.0, grid.origin[1] + h * grid.resolution]])
    pts = jnp.asarray(border + offset, jnp.float32)
    val, g = jax.value_and_grad(points_loss)(jnp.zeros(4), pts, jnp.ones(4), field, "cauchy", 0.2)
    assert np.isfinite(float(val)) and np.isfinite(np.asarray(g)).all()
    go = jax.grad(lambda o: points_loss(jnp.zeros(4), pts, jnp.ones(4), field._replace(origin=o)))(field.origin)
    assert np.isfinite(np.asarray(go)).all()
    if offset >= 1e3:   # far outside: the field is constant there
        assert float(sample(field, pts).min()) == pytest.approx(2.0)


# --------------------------------------------------------------------------------------
# deviation map
# --------------------------------------------------------------------------------------
def test_deviation_map_flags_furniture_not_walls():
    grid = og.builtin_map()
    rng = np.random.default_rng(5)
    T = np.array([0.7, -0.4, math.radians(12.0)])
    source, furn = moved_copy(grid, T, rng, furniture=30, noise=0.0)
    m = align_maps(source, grid)
    dev = m.deviation
    # Furniture cells, mapped into the target grid with the true transform.
    rows, cols = np.nonzero(furn)
    r, c = grid.world_to_cell(se2.transform_points(T, source.cell_centers(rows, cols)))
    flagged = dev.unexplained[r, c]
    # Cells within the tolerance of a wall cannot be told apart from the wall.
    far = og.distance_field(grid)[r, c] > 0.1 + grid.resolution
    assert flagged[far].mean() >= 0.95
    walls = grid.occupied
    assert dev.unexplained[walls].mean() <= 0.05
    # The unseen walls are where the furniture hides them or the copy does not reach.
    assert dev.unseen.sum() < 0.05 * walls.sum()


# --------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------
def test_different_resolutions_need_permission():
    grid = og.builtin_map()
    coarse = og.builtin_map(resolution=0.1)
    with pytest.raises(ParameterError, match="resolution .* differs .* allow_resample"):
        align_maps(coarse, grid)
    m = align_maps(coarse, grid, allow_resample=True, num_starts=1, steps=20)
    dt, dyaw = pose_error(np.zeros(3), m.pose)
    assert dt < 0.05 and dyaw < 0.5


def test_unknown_source_points_is_an_error():
    grid = og.builtin_map()
    with pytest.raises(ParameterError, match="source_points must be one of .*'corners'"):
        align_maps(grid, grid, source_points="corners")


def test_face_points_are_the_occupied_cells_next_to_free_space():
    data = np.zeros((9, 9), np.int8)
    data[2:7, 2:7] = 100                      # a 5 x 5 block: 16 border cells, 9 inside
    grid = OccupancyGrid(data, 0.1)
    faces = face_points(grid)
    assert len(faces) == 16
    r, c = grid.world_to_cell(faces)
    assert ((r == 2) | (r == 6) | (c == 2) | (c == 6)).all()


def test_empty_source_is_an_error():
    grid = og.builtin_map()
    empty = OccupancyGrid(np.zeros((50, 50), np.int8), grid.resolution, (0.0, 0.0, 0.0))
    with pytest.raises(ParameterError, match="empty source"):
        align_maps(empty, grid)
    with pytest.raises(ParameterError, match="empty source"):
        align_points(np.zeros((0, 2)), grid)
    with pytest.raises(ParameterError, match="empty source"):
        align_points(np.full((3, 2), np.nan), grid)


@pytest.mark.parametrize("bad", ["adam", 0.01, object()])
def test_optimizer_must_be_optax(bad):
    with pytest.raises(ParameterError, match="optax GradientTransformation"):
        align_points(np.ones((5, 2)), og.builtin_map(), optimizer=bad)
