"""GMCL's pieces: scan energy and the SER, the optimal filter, crossover / mutation on the
circle, the odometry-jump guard, and a GMCL run."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ogm2pgbm_jax as og
from ogm2pgbm_jax.filters import gmcl, run_filter_arrays
from ogm2pgbm_jax.filters import energy, gmcl_filters
from ogm2pgbm_jax.filters.synthetic import synthetic_sequence

CAST = jax.jit(og.cast_rays, static_argnames=("max_range",))


def room_map():
    """An L-shaped flat with a pillar: energies differ from place to place."""
    data = np.full((100, 140), -1, np.int8)
    data[5:95, 5:135] = 0
    data[5:95, 5] = data[5:95, 134] = 100
    data[5, 5:135] = data[94, 5:135] = 100
    data[50:95, 70] = 100
    data[50, 70:135] = 100
    data[20:26, 30:36] = 100
    data[50:52, 90:100] = 0  # a door
    return og.OccupancyGrid(data, 0.05, (-0.5, 1.0, 0.0))


def test_scan_energy_by_hand():
    r = jnp.array([1.0, 5.0, 10.0, jnp.inf, jnp.nan, 0.02, 12.0])
    rr, ok = energy.energy_valid(r, 0.05)
    np.testing.assert_array_equal(np.asarray(ok), [True, True, True, True, False, False, True])
    # (1 - 0.1) + (1 - 0.5) + 0 + 0 (no return) + 0 (beyond range_max), over 5 beams.
    assert float(energy.scan_energy(rr, ok, 10.0)) == pytest.approx(1.4 / 5)


@pytest.fixture(scope="module")
def emaps():
    grid = room_map()
    lidar = og.LidarSpec.from_fov(90, 270.0, 4.0)
    ring = og.LidarSpec.from_fov(90, 360.0, 4.0)
    return grid, lidar, ring, {
        "270": energy.build_energy_map(grid, lidar.angles, 4.0, (0.1, 0.0, 0.0), 0.25, 12),
        "360": energy.build_energy_map(grid, ring.angles, 4.0, (0.0, 0.0, 0.0), 0.25, 1),
    }


def test_energy_map_is_the_ray_cast_energy_of_free_cells(emaps):
    grid, lidar, ring, maps = emaps
    em = maps["270"]
    e, poses = np.asarray(em.energy), np.asarray(em.poses)
    assert np.all(np.diff(e) >= 0)
    cells = grid.world_to_cell(poses[:, :2])
    assert np.all(grid.free[cells[0], cells[1]])  # only free cells (GMCL also takes others)
    headings = np.unique(np.round(poses[:, 2], 5))
    assert len(headings) == 12
    pick = np.random.default_rng(0).choice(len(e), 25, replace=False)
    laser = np.asarray(og.se2.compose(poses[pick], np.array([0.1, 0.0, 0.0])), np.float32)
    r = np.asarray(CAST(og.ray_cast_map(grid), laser, lidar.angles.astype(np.float32), 4.0))
    want = np.mean(np.where(r >= 4.0, 0.0, 1.0 - r / 4.0), axis=1)
    np.testing.assert_allclose(e[pick], want, atol=1e-5)
    # A 270-degree scan's energy depends on the heading: headings of one cell differ.
    key = np.round(poses[:, :2], 4)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    spread = np.array([np.ptp(e[inv.ravel() == c]) for c in range(inv.max() + 1)])
    assert np.median(spread) > 0.02


def test_ser_is_the_energy_band_and_samples_stay_in_it(emaps):
    grid, lidar, ring, maps = emaps
    em = maps["360"]
    e = np.asarray(em.energy)
    target, thr = float(np.median(e)), 0.03
    lo, hi = (int(v) for v in energy.ser_range(em, target, thr))
    inside = np.flatnonzero(np.abs(e - target) < thr)
    assert (lo, hi) == (inside.min(), inside.max() + 1)
    poses, ok = energy.sample_ser(jax.random.key(0), em, target, thr, 4000)
    assert bool(ok)
    poses = np.asarray(poses)
    centres = np.asarray(em.poses)[lo:hi, :2]
    d = np.abs(poses[:, None, :2] - centres[None]).max(-1).min(-1)
    assert np.all(d <= 0.125 + 1e-5)  # within a quarter-metre cell of an SER entry
    assert np.all(np.abs(poses[:, 2]) <= np.pi + 1e-6)
    _, ok = energy.sample_ser(jax.random.key(0), em, 5.0, thr, 10)
    assert not bool(ok)  # no cell has energy 5: empty SER


def test_optimal_proposal_takes_the_best_sample_and_mean_weight():
    rng = np.random.default_rng(1)
    aux = jnp.asarray(rng.normal(0, 1, (50, 10, 3)), jnp.float32)
    target = jnp.array([0.3, -0.2, 0.1])
    loglik = lambda p: -jnp.sum((p - target) ** 2, -1)  # noqa: E731
    particles, mean_ll, best = gmcl_filters.optimal_proposal(aux, loglik)
    ll = -np.sum((np.asarray(aux) - np.asarray(target)) ** 2, -1)
    np.testing.assert_array_equal(np.asarray(best), ll.argmax(1))
    np.testing.assert_allclose(np.asarray(particles), np.asarray(aux)[np.arange(50), ll.argmax(1)])
    np.testing.assert_allclose(np.asarray(mean_ll), np.log(np.exp(ll).mean(1)), rtol=1e-5)


def test_crossover_mixes_yaws_on_the_circle_and_replaces_a_third_of_the_low():
    n = 30
    particles = np.zeros((n, 3), np.float32)
    particles[:, 2] = np.where(np.arange(n) < 12, 3.0, -3.0)  # low ones at 3.0 rad
    particles[:, 0] = np.arange(n)
    log_w = np.where(np.arange(n) < 12, -5.0, 0.0).astype(np.float32)
    active = jnp.ones(n, bool)
    calls = {}

    def loglik(p, counted):
        calls["n"] = int(np.sum(np.asarray(counted)))
        return jnp.zeros(p.shape[0])

    for p_mut, want_yaw in ((0.0, math.pi), (1.0, -3.0 + 0.5 * (-3.0 - 3.0 + 2 * math.pi))):
        new, new_w, replaced = gmcl_filters.crossover_mutation(
            jax.random.key(0), jnp.asarray(particles), jnp.asarray(log_w), jnp.zeros(n), active,
            loglik, 0.5, p_mut)
        new, replaced = np.asarray(new), np.asarray(replaced)
        assert replaced.sum() == 4 == calls["n"]  # every third of the 12 low particles
        assert np.all(replaced <= (np.arange(n) < 12))
        yaw = new[replaced, 2]
        # Shorter arc: the child of 3.0 and -3.0 points near +-pi, not at 0.
        assert np.all(np.abs(np.remainder(yaw - want_yaw + np.pi, 2 * np.pi) - np.pi) < 1e-5)
        # x is mixed with a partner from the high particles (x >= 12).
        if p_mut == 0.0:
            assert np.all((new[replaced, 0] >= 6) & (new[replaced, 0] <= 0.5 * 11 + 0.5 * 29))
        np.testing.assert_array_equal(np.asarray(new_w)[replaced], 0.0)  # prior 0 + loglik 0
        np.testing.assert_array_equal(new[~replaced], particles[~replaced])


def test_odometry_jump_is_dropped_and_gmcl_tracks():
    grid = room_map()
    lidar = og.LidarSpec.from_fov(90, 270.0, 4.0)
    route = np.array([[1.0, 2.0], [5.0, 2.0], [5.0, 4.0], [1.5, 4.0]])
    seq = synthetic_sequence(grid, lidar, route, rate=10.0, seed=4)
    odom = seq.odom_poses.copy()
    k = 60
    odom[k:, 0] += 3.0  # a 3 m glitch in the odometry (the robot did not move)
    f = gmcl(max_particles=300, min_particles=100, N_aux_particles=4, max_beams=30,
             energy_map_resolution=0.25, energy_headings=8)
    fmap = f.prepare(grid, lidar)
    info = run_filter_arrays(jax.random.key(0), f, fmap, odom, seq.ranges, 4,
                             initial_pose=seq.gt_poses[0])
    jumped = np.asarray(info.jumped)
    assert jumped[:, k].all() and jumped.sum() == 4
    err = np.linalg.norm(np.asarray(info.pose)[:, :, :2] - seq.gt_poses[None, :, :2], axis=-1)
    assert np.median(err) < 0.1 and err.max() < 0.5  # the glitch never reaches the estimate
    # Without the guard (same compiled program: the threshold is a number) the glitch
    # shows in the estimate.
    g = gmcl(f.config, max_odom_jump=math.inf)
    assert g.kernel == f.kernel
    info_g = run_filter_arrays(jax.random.key(0), g, fmap, odom, seq.ranges, 4,
                               initial_pose=seq.gt_poses[0])
    window = slice(k, k + 10)
    err_g = np.linalg.norm(np.asarray(info_g.pose)[:, window, :2] - seq.gt_poses[None, window, :2], axis=-1)
    assert not np.asarray(info_g.jumped).any()
    assert err_g.mean() > 3 * err[:, window].mean()
