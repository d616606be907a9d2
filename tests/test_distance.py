import numpy as np
import pytest

import ogm2pgbm_jax as og
from ogm2pgbm_jax.maps.distance import clearance_field


def random_grid(seed, shape=(23, 31), p=0.08):
    rng = np.random.default_rng(seed)
    data = np.where(rng.random(shape) < p, 100, 0).astype(np.int8)
    data[rng.random(shape) < 0.05] = -1
    return og.OccupancyGrid(data, 0.1, (0.0, 0.0, 0.0))


@pytest.mark.parametrize("seed", range(3))
def test_distance_field_is_exact_euclidean(seed):
    grid = random_grid(seed)
    d = og.distance_field(grid, max_dist=1.0)
    occ = np.argwhere(grid.data == 100)
    rr, cc = np.indices(grid.shape)
    brute = np.sqrt(((rr[..., None] - occ[:, 0]) ** 2 + (cc[..., None] - occ[:, 1]) ** 2).min(-1))
    np.testing.assert_allclose(d, np.minimum(brute * 0.1, 1.0), atol=1e-5)
    assert d.dtype == np.float32 and d.shape == grid.shape


def test_distance_field_without_obstacles_is_max_dist():
    grid = og.OccupancyGrid(np.zeros((5, 7), np.int8), 0.05)
    assert np.all(og.distance_field(grid, 2.5) == np.float32(2.5))


def test_distance_field_rejects_bad_max_dist():
    with pytest.raises(og.ParameterError):
        og.distance_field(random_grid(0), max_dist=0)


@pytest.mark.parametrize("seed", range(3))
def test_clearance_is_square_to_square_distance(seed):
    obst = random_grid(seed).data == 100
    c = clearance_field(obst)
    occ = np.argwhere(obst)
    rr, cc = np.indices(obst.shape)
    gap_r = np.maximum(np.abs(rr[..., None] - occ[:, 0]) - 1, 0)
    gap_c = np.maximum(np.abs(cc[..., None] - occ[:, 1]) - 1, 0)
    brute = np.sqrt(gap_r**2 + gap_c**2).min(-1)
    np.testing.assert_allclose(c, brute, atol=1e-5)
