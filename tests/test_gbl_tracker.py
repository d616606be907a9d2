"""Sliding-window tracking on a PGBM: a synthetic drive through the built-in office."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ogm2pgbm_jax as og
from ogm2pgbm_jax import se2
from ogm2pgbm_jax.errors import ParameterError
from ogm2pgbm_jax.gbl.tracker import GBLConfig, make_tracker, probability_field, scan_points


@pytest.fixture(scope="module")
def drive():
    grid = og.builtin_map()
    pgbm = og.ogm_to_pgbm(grid)
    lidar = og.LidarSpec()
    rng = np.random.default_rng(0)
    truth = pgbm.path[:800:2]                      # 10 cm steps along the coverage walk
    ranges = np.asarray(og.cast_rays(grid, truth, lidar.angles, lidar.range_max))
    ranges = np.where(ranges < lidar.range_max, ranges + rng.normal(0, 0.02, ranges.shape), np.inf)
    inc = se2.between(truth[:-1], truth[1:])
    noisy = inc * (1 + rng.normal(0, 0.05, inc.shape)) + rng.normal(0, 0.005, inc.shape)
    odom = [np.zeros(3)]
    for d in noisy:
        odom.append(se2.compose(odom[-1], d))
    pts, valid = scan_points(ranges, lidar.angles, lidar.range_min, lidar.range_max, 360)
    return grid, pgbm, truth, np.asarray(odom), pts, valid


def rmse(est, truth, skip=20):
    e = np.hypot(*(np.asarray(est)[skip:, :2] - truth[skip:, :2]).T)
    return float(np.sqrt(np.mean(e ** 2))), float(e.max())


def test_tracks_a_drive_far_better_than_odometry(drive):
    _, pgbm, truth, odom, pts, valid = drive
    track = make_tracker(probability_field(pgbm), GBLConfig())
    init = truth[0] + np.array([0.2, -0.2, 0.1])
    est, info = track(jnp.asarray(init, jnp.float32), jnp.asarray(pts), jnp.asarray(valid),
                      jnp.asarray(odom, jnp.float32))
    t_rmse, t_max = rmse(est, truth)
    dead = se2.compose(np.broadcast_to(truth[0], odom.shape), odom)
    o_rmse, _ = rmse(dead, truth)
    assert t_rmse < 0.03 and t_max < 0.5     # the divergence rule: never 0.5 m off
    assert o_rmse > 5 * t_rmse
    yaw = np.degrees(np.abs(se2.wrap_angle(np.asarray(est)[20:, 2] - truth[20:, 2])))
    assert np.sqrt(np.mean(yaw ** 2)) < 0.5
    assert np.asarray(info.node).sum() > 50
    # Deterministic.
    again, _ = track(jnp.asarray(init, jnp.float32), jnp.asarray(pts), jnp.asarray(valid),
                     jnp.asarray(odom, jnp.float32))
    assert np.array_equal(np.asarray(est), np.asarray(again))


def test_distance_field_mode_and_vmap_over_starts(drive):
    grid, pgbm, truth, odom, pts, valid = drive
    from ogm2pgbm_jax.align import distance_target

    # Under vmap every lax.cond runs both branches: keep the global search out of it.
    track = make_tracker(distance_target(grid, 1.0), GBLConfig(window=5, relocalize=False),
                         mode="distance")
    rng = np.random.default_rng(1)
    starts = truth[0] + np.c_[rng.uniform(-0.2, 0.2, (3, 2)), rng.uniform(-0.1, 0.1, 3)]
    batched = jax.vmap(track, in_axes=(0, None, None, None))
    est, _ = batched(jnp.asarray(starts, jnp.float32), jnp.asarray(pts), jnp.asarray(valid),
                     jnp.asarray(odom, jnp.float32))
    for e in np.asarray(est):
        assert rmse(e, truth)[0] < 0.05


def test_bad_window_is_an_error():
    with pytest.raises(ParameterError, match="window"):
        GBLConfig(window=0)


def test_kidnapped_robot_is_detected_and_relocalized():
    grid = og.builtin_map()
    pgbm = og.ogm_to_pgbm(grid)
    lidar = og.LidarSpec()
    rng = np.random.default_rng(3)
    a = pgbm.path[0:400:2]
    b = pgbm.path[2000:2400:2]     # far away along the walk
    assert np.hypot(*(a[-1, :2] - b[0, :2])) > 3.0
    truth = np.concatenate([a, b])
    ranges = np.asarray(og.cast_rays(grid, truth, lidar.angles, lidar.range_max))
    ranges = np.where(ranges < lidar.range_max, ranges + rng.normal(0, 0.02, ranges.shape), np.inf)
    inc = se2.between(truth[:-1], truth[1:])
    inc[len(a) - 1] = [0.1, 0.0, 0.0]           # odometry knows nothing of the jump
    odom = [np.zeros(3)]
    for d in inc * (1 + rng.normal(0, 0.03, inc.shape)):
        odom.append(se2.compose(odom[-1], d))
    pts, valid = scan_points(ranges, lidar.angles, lidar.range_min, lidar.range_max, 360)
    track = make_tracker(probability_field(pgbm), GBLConfig())
    est, info = track(jnp.asarray(truth[0], jnp.float32), jnp.asarray(pts), jnp.asarray(valid),
                      jnp.asarray(np.asarray(odom), jnp.float32))
    err = np.hypot(*(np.asarray(est)[:, :2] - truth[:, :2]).T)
    reloc = np.flatnonzero(np.asarray(info.relocalized))
    assert err[: len(a)].max() < 0.3 and not (reloc < len(a)).any()   # no false alarm before
    assert len(reloc) >= 1 and reloc[0] - len(a) <= 20                 # detected within 2 m
    assert err[reloc[0] + 5:].max() < 0.3                              # and tracked after


def test_odometry_factor_yaw_sigma_grows_with_distance():
    from ogm2pgbm_jax.gbl.residuals import _odom_residual

    a = jnp.zeros((1, 3))
    meas = jnp.array([[2.0, 0.0, 0.3]])                 # 2 m ahead, turning 0.3 rad
    b = jnp.array([[2.0, 0.0, 0.3 + 0.01]])             # the yaw off by 0.01 rad
    base = GBLConfig(odom_sigma_xy=(0.01, 0.05), odom_sigma_yaw=(0.02, 0.1))
    per_m = GBLConfig(odom_sigma_xy=(0.01, 0.05), odom_sigma_yaw=(0.02, 0.1),
                      odom_sigma_yaw_per_m=0.04)
    r0 = np.asarray(_odom_residual(a, b, meas, base))[0]
    r1 = np.asarray(_odom_residual(a, b, meas, per_m))[0]
    # sin(0.01) / (0.02 + 0.1 * 0.3) and / (0.02 + 0.1 * 0.3 + 0.04 * 2); x, y unchanged.
    np.testing.assert_allclose(r0[2], np.sin(0.01) / 0.05, rtol=1e-5)
    np.testing.assert_allclose(r1[2], np.sin(0.01) / 0.13, rtol=1e-5)
    np.testing.assert_array_equal(r0[:2], r1[:2])
