"""Laser models against the plain numpy port of nav2_amcl's (tests/reference/nav2_laser_ref.py).

Same particles, same scan, float32 tolerance.  Endpoints that fall within 1e-4 cells of a
cell boundary (where float32 and float64 may pick different cells) are excluded: float32
rounding of an endpoint is below 3e-5 cells for these maps and ranges.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import nav2_laser_ref as ref
from reference.raycast_ref import cast_rays_ref, world_to_grid_ref

import ogm2pgbm_jax as og
from ogm2pgbm_jax.errors import ParameterError
from ogm2pgbm_jax.filters import sensor

T_BL = np.array([0.2, -0.1, 0.3])
PARAMS = sensor.LaserParams(z_hit=0.6, z_short=0.1, z_max=0.05, z_rand=0.3, sigma_hit=0.25,
                            lambda_short=0.2, laser_likelihood_max_dist=1.5,
                            beam_skip_distance=0.4, beam_skip_threshold=0.3,
                            beam_skip_error_threshold=0.9)


def make_map():
    """Walls, blocks and unknown cells; a rotated, shifted origin."""
    rng = np.random.default_rng(3)
    data = np.zeros((90, 120), np.int8)
    data[0, :] = data[-1, :] = 100
    data[:, 0] = data[:, -1] = 100
    data[40:44, 20:90] = 100
    for _ in range(12):
        r, c = rng.integers(5, 85), rng.integers(5, 115)
        data[r:r + 3, c:c + 3] = 100
    data[70:, 100:] = -1
    return og.OccupancyGrid(data, 0.05, (1.0, -2.0, 0.3))


@pytest.fixture(scope="module")
def setup():
    grid = make_map()
    lmap = sensor.laser_map(grid, beam=True)
    rng = np.random.default_rng(0)
    free = np.argwhere(grid.free)
    cells = free[rng.integers(0, len(free), 300)]
    xy = grid.cell_centers(cells[:, 0], cells[:, 1]) + rng.uniform(-0.02, 0.02, (300, 2))
    particles = np.c_[xy, rng.uniform(-np.pi, np.pi, 300)].astype(np.float32)
    lidar = og.LidarSpec.from_fov(181, 270.0, 4.0, range_min=0.05)
    angles = lidar.angles
    ranges = rng.uniform(0.1, 4.5, lidar.num_beams)  # some beyond range_max (4.0)
    ranges[::17] = 4.0  # exactly max range
    ranges[3], ranges[40], ranges[77], ranges[120] = np.nan, np.inf, 0.0, 0.03  # ignored
    ranges = ranges.astype(np.float32)
    dist = np.asarray(lmap.dist, np.float64)
    return grid, lmap, particles, lidar, angles, ranges, dist


def dist_lookup(grid, dist):
    def at(x, y):
        u, v = world_to_grid_ref(np.array([x, y]), grid.origin, grid.resolution)
        c, r = math.floor(u), math.floor(v)
        if 0 <= r < grid.height and 0 <= c < grid.width:
            return dist[r, c], True
        return 0.0, False
    return at


def ambiguous(grid, particles, ranges, angles, idx):
    """Particles with a used endpoint within 1e-4 cells of a cell boundary (float64)."""
    r = np.asarray(ranges, np.float64)[idx]
    a = np.asarray(angles, np.float64)[idx]
    ok = np.isfinite(r)
    p = particles.astype(np.float64)
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    lx = p[:, 0] + c * T_BL[0] - s * T_BL[1]
    ly = p[:, 1] + s * T_BL[0] + c * T_BL[1]
    lt = p[:, 2] + T_BL[2]
    hx = lx[:, None] + r[None] * np.cos(lt[:, None] + a[None])
    hy = ly[:, None] + r[None] * np.sin(lt[:, None] + a[None])
    u, v = world_to_grid_ref(np.stack([hx, hy], -1), grid.origin, grid.resolution)
    fu, fv = u - np.floor(u), v - np.floor(v)
    near = (np.minimum(fu, 1 - fu) < 1e-4) | (np.minimum(fv, 1 - fv) < 1e-4)
    return np.any(near & ok[None], axis=1)


def scan_for(lidar, ranges, max_beams=60):
    idx = sensor.beam_indices(lidar.num_beams, max_beams)
    rmin, rmax = sensor.range_limits(lidar.range_min, lidar.range_max, -1.0, 100.0)
    return idx, sensor.prepare_scan(ranges[idx], lidar.angles[idx], rmin, rmax)


def ref_data(lidar, ranges):
    return ref.laser_data(ranges, lidar.angles, lidar.range_min, lidar.range_max)


def test_beam_indices_follow_amcl_subsampling():
    for n, m in [(1081, 60), (1081, 30), (360, 60), (10, 60), (181, 2), (2, 2), (1, 5)]:
        step = ref.subsample_step(n, m)
        np.testing.assert_array_equal(sensor.beam_indices(n, m), np.arange(0, n, step))
    assert len(sensor.beam_indices(1081, 60)) == 61  # as in nav2: one more than max_beams
    assert len(sensor.beam_indices(1081, 30)) == 30
    with pytest.raises(ParameterError, match="max_beams"):
        sensor.beam_indices(100, 1)


def test_likelihood_field_matches_nav2(setup):
    grid, lmap, particles, lidar, angles, ranges, dist = setup
    idx, scan = scan_for(lidar, ranges)
    table = sensor.field_table(lmap, PARAMS, scan.range_max, "cube")
    got = np.exp(np.asarray(sensor.likelihood_field(lmap, table, jnp.asarray(particles), scan, T_BL),
                            np.float64))
    r, b, rmax = ref_data(lidar, ranges)
    want = ref.likelihood_field(particles.astype(np.float64), T_BL, r, b, rmax, 60,
                                dist_lookup(grid, dist), PARAMS.z_hit, PARAMS.z_rand,
                                PARAMS.sigma_hit, PARAMS.laser_likelihood_max_dist)
    keep = ~ambiguous(grid, particles, ranges, angles, idx)
    assert keep.mean() > 0.9
    np.testing.assert_allclose(got[keep], want[keep], rtol=2e-5)
    # The benchmark's vectorised numpy reference is the same model.
    vec = ref.likelihood_field_vectorized(particles, T_BL, r, b, rmax, 60, dist, grid.origin,
                                          grid.resolution, PARAMS.z_hit, PARAMS.z_rand,
                                          PARAMS.sigma_hit, PARAMS.laser_likelihood_max_dist)
    np.testing.assert_allclose(vec[keep], want[keep], rtol=1e-12)
    # The weights do discriminate: the comparison is not between constants.
    assert np.std(want) > 0.1 * np.mean(want - 1)


def test_likelihood_field_ignores_unusable_beams(setup):
    grid, lmap, particles, lidar, angles, ranges, dist = setup
    idx, scan = scan_for(lidar, ranges)
    table = sensor.field_table(lmap, PARAMS, scan.range_max, "cube")
    f = lambda sc: np.asarray(sensor.likelihood_field(lmap, table, jnp.asarray(particles), sc, T_BL))
    base = f(scan)
    # Changing an ignored or max-range beam's range to another unusable value changes nothing.
    bad = ~np.asarray(scan.valid) | np.asarray(scan.max_range)
    assert bad.sum() >= 4
    r2 = np.asarray(ranges).copy()
    sub = r2[idx]
    sub[bad] = np.where(np.isnan(sub[bad]), np.inf, np.nan)
    r2[idx] = sub
    _, scan2 = scan_for(lidar, r2)
    np.testing.assert_array_equal(f(scan2), base)


def test_likelihood_field_prob_matches_nav2(setup):
    grid, lmap, particles, lidar, angles, ranges, dist = setup
    idx, scan = scan_for(lidar, ranges)
    logt = sensor.field_table(lmap, PARAMS, scan.range_max, "log")
    near = sensor.field_table(lmap, PARAMS, scan.range_max, "near")
    r, b, rmax = ref_data(lidar, ranges)
    keep = ~ambiguous(grid, particles, ranges, angles, idx)
    # Beam skipping votes over all particles: compare on (150 of) the unambiguous ones only.
    p = particles[keep][:150]
    for skip in (False, True):
        got = np.asarray(sensor.likelihood_field_prob(lmap, logt, near, jnp.asarray(p), scan, T_BL,
                                                      PARAMS, None, skip), np.float64)
        want = ref.likelihood_field_prob(p.astype(np.float64), T_BL, r, b, rmax, 60,
                                         dist_lookup(grid, dist), PARAMS.z_hit, PARAMS.z_rand,
                                         PARAMS.sigma_hit, PARAMS.laser_likelihood_max_dist,
                                         skip, PARAMS.beam_skip_distance,
                                         PARAMS.beam_skip_threshold,
                                         PARAMS.beam_skip_error_threshold)
        np.testing.assert_allclose(got, np.log(want), atol=2e-4, rtol=1e-5)


def test_beam_skipping_keeps_agreed_beams_and_falls_back():
    """Particles at the true pose agree on every beam but those that hit an unmapped
    obstacle: skipping drops exactly those; when most beams disagree all are used."""
    grid = make_map()
    lmap = sensor.laser_map(grid)
    lidar = og.LidarSpec.from_fov(61, 360.0, 4.0)
    # The free point farthest from obstacles: a person 0.3 m away is far from any wall.
    d = og.distance_field(grid, 10.0)
    r, c = np.unravel_index(np.argmax(np.where(grid.free, d, 0)), d.shape)
    assert d[r, c] > 0.8
    pose = np.c_[grid.cell_centers(r, c)[None], [[0.4]]].astype(np.float32)
    laser = np.asarray(og.se2.compose(pose.astype(np.float64), T_BL))
    truth = cast_rays_ref(grid.data, grid.resolution, grid.origin, laser, lidar.angles, 4.0)[0][0]
    truth = np.minimum(truth, 4.0).astype(np.float32)
    particles = np.repeat(pose, 50, 0) + np.random.default_rng(1).normal(0, 0.01, (50, 3)).astype(np.float32)
    short = truth.copy()
    short[:6] = 0.3  # a person close to the laser on six beams
    rmin, rmax = sensor.range_limits(0.0, 4.0, -1.0, 100.0)
    scan_t = sensor.prepare_scan(truth, lidar.angles, rmin, rmax)
    scan_s = sensor.prepare_scan(short, lidar.angles, rmin, rmax)
    logt = sensor.field_table(lmap, PARAMS, 4.0, "log")
    near = sensor.field_table(lmap, PARAMS, 4.0, "near")
    lf = lambda sc, skip: np.asarray(sensor.likelihood_field_prob(
        lmap, logt, near, jnp.asarray(particles), sc, T_BL, PARAMS, None, skip))
    hits = np.asarray(scan_t.valid & ~scan_t.max_range)
    assert hits[:6].all() and hits.sum() > 20
    # Without skipping the person lowers every weight; with skipping those beams are gone,
    # so the weights equal the ones of the scan without the six beams.
    assert np.all(lf(scan_s, False) < lf(scan_t, False))
    without = scan_t._replace(valid=scan_t.valid.at[:6].set(False))
    np.testing.assert_allclose(lf(scan_s, True), lf(without, False), rtol=1e-6)
    # A scan no beam of which agrees with the map (everything 0.3 m away, in the open):
    # more than beam_skip_error_threshold would be skipped, so all beams are used.
    scan_c = sensor.prepare_scan(np.full_like(truth, 0.3), lidar.angles, rmin, rmax)
    np.testing.assert_array_equal(lf(scan_c, True), lf(scan_c, False))
    # Skipping needs the votes of the particles that count (the active ones).
    active = jnp.arange(50) < 10
    fewer = np.asarray(sensor.likelihood_field_prob(lmap, logt, near, jnp.asarray(particles),
                                                    scan_s, T_BL, PARAMS, active, True))
    np.testing.assert_allclose(fewer, lf(scan_s, True), rtol=1e-6)


@pytest.fixture(scope="module")
def expected(setup):
    grid, lmap, particles, lidar, angles, ranges, dist = setup
    _, scan = scan_for(lidar, ranges)
    return np.asarray(jax.jit(sensor.expected_ranges)(lmap, jnp.asarray(particles), scan, T_BL))


def test_beam_model_matches_nav2(setup, expected):
    grid, lmap, particles, lidar, angles, ranges, dist = setup
    idx, scan = scan_for(lidar, ranges)
    got = np.exp(np.asarray(sensor.beam_model(lmap, jnp.asarray(particles), scan, T_BL, PARAMS,
                                              jnp.asarray(expected)), np.float64))
    r, b, rmax = ref_data(lidar, ranges)
    col = {int(i): k for k, i in enumerate(idx)}
    cur = {}

    def map_range(pose, bearing, range_max):
        return float(expected[cur["j"], col[cur["i"]]])

    want = np.empty(len(particles))
    step = ref.subsample_step(lidar.num_beams, 60)
    for j in range(len(particles)):
        cur["j"] = j
        # The port calls map_range beam by beam in order; track the beam index it is on.
        order = iter(range(0, lidar.num_beams, step))

        def mr(pose, bearing, range_max, order=order):
            cur["i"] = next(order)
            while np.isnan(r[cur["i"]]):
                cur["i"] = next(order)
            return map_range(pose, bearing, range_max)

        want[j] = ref.beam_model(particles[j:j + 1].astype(np.float64), T_BL, r, b, rmax, 60, mr,
                                 PARAMS.z_hit, PARAMS.z_short, PARAMS.z_max, PARAMS.z_rand,
                                 PARAMS.sigma_hit, PARAMS.lambda_short)[0]
    np.testing.assert_allclose(got, want, rtol=2e-5)
    assert np.std(want) > 0.05 * np.mean(want - 1)


def test_beam_model_expected_ranges_are_the_ray_cast(setup, expected):
    """The expected ranges are cast from the laser pose (particle o T_base_laser) with
    unknown cells stopping the rays (nav2's map_calc_range): compare with the exact
    float64 traversal of tests/reference/raycast_ref.py."""
    grid, lmap, particles, lidar, angles, ranges, dist = setup
    idx = sensor.beam_indices(lidar.num_beams, 60)
    p = particles[:40].astype(np.float64)
    laser = np.asarray(og.se2.compose(p, T_BL))
    strict, _ = cast_rays_ref(grid.data, grid.resolution, grid.origin,
                              laser.astype(np.float32).astype(np.float64),
                              lidar.angles[idx].astype(np.float32).astype(np.float64), 4.0, "stop")
    agree = np.abs(expected[:40] - strict) <= grid.resolution * (1 + 1e-4)
    assert agree.mean() > 0.99


def test_sensor_models_are_jittable_and_vmappable(setup):
    grid, lmap, particles, lidar, angles, ranges, dist = setup
    idx, scan = scan_for(lidar, ranges)
    table = sensor.field_table(lmap, PARAMS, scan.range_max, "cube")
    f = jax.jit(lambda p: sensor.likelihood_field(lmap, table, p, scan, T_BL))
    batch = jnp.asarray(particles[:60]).reshape(3, 20, 3)
    np.testing.assert_allclose(np.asarray(jax.vmap(f)(batch)).reshape(-1),
                               np.asarray(f(jnp.asarray(particles[:60]))), rtol=1e-6)


def test_range_limits_follow_nav2():
    rmin, rmax = sensor.range_limits(0.06, 10.0, -1.0, 100.0)
    assert (float(rmin), float(rmax)) == (np.float32(0.06), 10.0)
    rmin, rmax = sensor.range_limits(0.06, 10.0, 0.5, 8.0)
    assert (float(rmin), float(rmax)) == (0.5, 8.0)
    rmin, rmax = sensor.range_limits(0.06, 10.0, 0.01, 0.0)
    assert (float(rmin), float(rmax)) == (np.float32(0.06), 10.0)
