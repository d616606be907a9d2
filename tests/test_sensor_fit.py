"""fit_sensor_model recovers the noise level and the LiDAR mounting yaw a sequence was simulated
with; the log-likelihood is differentiable in every model parameter."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ogm2pgbm_jax as og
from ogm2pgbm_jax import se2
from ogm2pgbm_jax.maps.field import surface_distance_target
from ogm2pgbm_jax.align.sensor import SensorModel, fit_sensor_model, sequence_log_likelihood
from ogm2pgbm_jax.errors import ParameterError
from ogm2pgbm_jax.sensors.lidar import LidarSpec

SIGMA_RANGE = 0.03  # well below half the wall thickness (0.075 m), so no endpoint crosses a wall
MOUNT = np.array([0.10, 0.0, math.radians(4.0)])


@pytest.fixture(scope="module")
def recording():
    grid = og.builtin_map(resolution=0.025)
    lidar = LidarSpec.from_fov(271, 270.0, 10.0)
    rng = np.random.default_rng(7)
    dist = og.distance_field(grid)
    cells = np.argwhere(grid.free & (dist > 0.6))
    cells = cells[rng.choice(len(cells), 120, replace=False)]
    poses = np.c_[grid.cell_centers(cells[:, 0], cells[:, 1]), rng.uniform(-np.pi, np.pi, 120)]
    sensor = se2.compose(poses, MOUNT[None])
    true = np.asarray(og.cast_rays(grid, sensor, lidar.angles, lidar.range_max), np.float64)
    hit = true < lidar.range_max
    ranges = np.where(hit, true + rng.normal(0, SIGMA_RANGE, true.shape), np.inf)
    # The likelihood field measures the endpoint's distance to the wall, i.e. the range error
    # projected on the wall normal.  Walls are cell faces: a hit lies on a vertical face when
    # its grid x is (nearly) an integer.
    a = sensor[:, 2:3] + lidar.angles[None]
    u = (sensor[:, 0:1] + true * np.cos(a) - grid.origin[0]) / grid.resolution
    v = (sensor[:, 1:2] + true * np.sin(a) - grid.origin[1]) / grid.resolution
    vertical = np.abs(u - np.round(u)) < np.abs(v - np.round(v))
    cos_n = np.where(vertical, np.abs(np.cos(a)), np.abs(np.sin(a)))
    sigma_expected = SIGMA_RANGE * math.sqrt(np.mean(cos_n[hit] ** 2))
    return grid, lidar, poses, ranges, sigma_expected


def test_fit_recovers_sigma_hit_and_mount_yaw(recording):
    grid, lidar, poses, ranges, sigma_expected = recording
    fit = fit_sensor_model(grid, poses, ranges, lidar, beam_step=2, steps=500)
    assert fit.model.sigma_hit == pytest.approx(sigma_expected, rel=0.10)
    assert fit.model.mount[2] == pytest.approx(MOUNT[2], rel=0.10)
    assert fit.model.mount[0] == pytest.approx(MOUNT[0], abs=0.02)
    assert fit.model.z_hit > 0.9           # no random outliers were simulated
    assert fit.history[-1] > fit.history[0]


def test_log_likelihood_gradients_match_finite_differences(recording):
    grid, lidar, poses, ranges, _ = recording
    with jax.enable_x64(True):
        f32 = surface_distance_target(grid, 2.0)
        field = f32._replace(values=jnp.asarray(np.asarray(f32.values), jnp.float64),
                             origin=jnp.asarray(grid.origin, jnp.float64),
                             resolution=jnp.float64(grid.resolution), outside=jnp.float64(2.0))
        P = jnp.asarray(poses[:10])
        R = jnp.asarray(np.where(np.isfinite(ranges[:10]), ranges[:10], np.inf))
        A = jnp.asarray(lidar.angles)

        def f(x):
            m = SensorModel(x[0], x[1], x[2], x[3:6])
            return sequence_log_likelihood(m, field, P, R, A, lidar.range_min, lidar.range_max)

        x = jnp.array([0.1, 0.7, 0.3, 0.05, -0.02, 0.03])
        g = jax.grad(f)(x)
        assert np.isfinite(np.asarray(g)).all()
        for k in range(6):
            e = jnp.zeros(6).at[k].set(1e-6)
            fd = (f(x + e) - f(x - e)) / 2e-6
            assert float(g[k]) == pytest.approx(float(fd), rel=1e-4, abs=1e-7)


def test_fit_bad_input(recording):
    grid, lidar, poses, ranges, _ = recording
    with pytest.raises(ParameterError, match="ranges must have shape"):
        fit_sensor_model(grid, poses, ranges[:, :10], lidar)
    with pytest.raises(ParameterError, match="NaN"):
        fit_sensor_model(grid, np.full_like(poses, np.nan), ranges, lidar)
    with pytest.raises(ParameterError, match="no usable beam"):
        fit_sensor_model(grid, poses, np.full_like(ranges, np.inf), lidar)
    with pytest.raises(ParameterError, match="optax"):
        fit_sensor_model(grid, poses, ranges, lidar, optimizer="adam")
