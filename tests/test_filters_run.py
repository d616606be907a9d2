"""run_filter: compile once, determinism, seeds = a Python loop of ``step``, accuracy on a
synthetic sequence of the built-in office, kidnapping, bad input."""

import dataclasses

import jax
import numpy as np
import pytest

import ogm2pgbm_jax as og
from ogm2pgbm_jax.errors import MapError, ParameterError
from ogm2pgbm_jax.filters import amcl, run_filter, run_filter_arrays, sequence_arrays
from ogm2pgbm_jax.filters.runner import trace_count
from ogm2pgbm_jax.localize import SequenceArrays
from ogm2pgbm_jax.filters.synthetic import route_poses, synthetic_sequence

LIDAR = og.LidarSpec.from_fov(181, 270.0, 10.0, range_min=0.06)
PAPER = dict(odom_model_type="omni", alpha1=0.2, alpha2=0.2, alpha3=0.8, alpha4=0.2, alpha5=0.1,
             max_beams=30, laser_likelihood_max_dist=2.5, pf_err=0.01, update_min_d=0.2,
             update_min_a=0.5)


@pytest.fixture(scope="module")
def grid():
    return og.builtin_map()


@pytest.fixture(scope="module")
def seq(grid):
    return synthetic_sequence(grid, LIDAR, rate=10.0, seed=1)


@pytest.fixture(scope="module")
def small():
    return amcl(max_particles=400, min_particles=100, **PAPER)


@pytest.fixture(scope="module")
def tracking(grid, seq, small):
    return run_filter(jax.random.key(0), small, grid, seq, num_seeds=10)


def test_tracking_is_accurate(tracking):
    m = tracking.metrics()
    assert m["method"] == "amcl" and m["num_seeds"] == 10
    assert all(s["converged"] and not s["failed"] for s in m["seeds"])
    # Paper-like settings on a noise-free map with 1 cm range noise: a few centimetres.
    assert m["summary"]["trans_rmse_m"]["median"] < 0.08
    assert m["summary"]["rot_rmse_deg"]["median"] < 1.0
    info = tracking.info
    assert info.pose.shape == (10, len(tracking.stamps), 3)
    assert info.covariance.shape == (10, len(tracking.stamps), 3, 3)
    # Updates happen on the odometry gate only, identically for all seeds.
    assert np.all(info.updated == info.updated[:1])
    assert 0.1 < info.updated.mean() < 0.6
    assert np.all((info.num_active >= 100) & (info.num_active <= 400))


def test_compiles_once_for_new_seeds_and_numbers(grid, seq, small, tracking):
    before = trace_count()
    fmap = small.prepare(grid, LIDAR)
    r1 = run_filter(jax.random.key(5), small, grid, seq, num_seeds=10, fmap=fmap)
    p2 = small.params._replace(z_hit=np.float32(0.7), alphas=small.params.alphas * 2,
                               pf_err=np.float32(0.02), min_particles=np.int32(120))
    r2 = run_filter(jax.random.key(5), small, grid, seq, num_seeds=10, params=p2, fmap=fmap)
    other = amcl(max_particles=400, min_particles=150, **{**PAPER, "sigma_hit": 0.3})
    run_filter(jax.random.key(6), other, grid, seq, num_seeds=10, fmap=fmap)
    assert trace_count() == before
    assert not np.array_equal(r1.poses, r2.poses)  # the new numbers were used
    # A new shape does compile.
    run_filter(jax.random.key(5), small, grid, seq, num_seeds=3, fmap=fmap)
    assert trace_count() == before + 1


def test_same_key_gives_identical_results(grid, seq, small, tracking):
    again = run_filter(jax.random.key(0), small, grid, seq, num_seeds=10)
    np.testing.assert_array_equal(again.poses, tracking.poses)
    np.testing.assert_array_equal(again.info.num_active, tracking.info.num_active)
    other = run_filter(jax.random.key(1), small, grid, seq, num_seeds=10)
    assert not np.array_equal(other.poses, tracking.poses)


def test_seeds_equal_a_python_loop_of_step(grid, seq, small):
    """run_filter's vmap over seeds and scan over time = calling filter.step scan by scan."""
    t = 60
    arr = sequence_arrays(seq)
    short = SequenceArrays(arr.stamps[:t], arr.ranges[:t], arr.odom[:t], arr.ground_truth[:t],
                           arr.lidar, arr.T_base_laser, "short")
    key = jax.random.key(11)
    res = run_filter(key, small, grid, short, num_seeds=3)
    fmap = small.prepare(grid, LIDAR)
    step = jax.jit(small.step)
    init = jax.jit(small.init)
    for i, k in enumerate(jax.random.fold_in(key, i) for i in range(3)):   # seed i's key
        keys = jax.random.split(k, t + 1)
        state = init(keys[0], fmap, small.params, arr.ground_truth[0], small.config.initial_cov)
        poses = []
        for j in range(t):
            state, info = step(keys[j + 1], state, fmap, small.params, arr.odom[j], arr.ranges[j])
            poses.append(np.asarray(info.pose))
        np.testing.assert_allclose(np.array(poses), res.poses[i], atol=2e-4)


def west_wing():
    """The built-in office's west part (rooms, pillar, diagonal wall), closed at x = 13.4 m."""
    full = og.builtin_map()
    data = full.data[:, :290].copy()
    data[20:381, 288] = 100
    return og.OccupancyGrid(data, 0.05, full.origin)


WEST_ROUTE = np.array([[1.5, 9.4], [11.0, 9.4], [11.95, 8.2], [11.95, 4.0], [11.95, 8.2],
                       [3.45, 8.2], [3.45, 4.0], [3.45, 8.2], [8.95, 9.4], [8.95, 13.0]])


def test_kidnapped_robot_is_recovered():
    """At 20 s the robot is carried 5 m along its route (the odometry notices nothing):
    AMCL with recovery (alpha_slow 0.001, alpha_fast 0.1) gets back within 0.5 m in the
    remaining 26 s in at least half of the runs; without recovery in none."""
    grid = west_wing()
    truth = route_poses(WEST_ROUTE, rate=10.0)
    k = 200
    d = np.linalg.norm(truth[:, :2] - truth[k, :2], axis=1)
    j = k + 1 + int(np.argmax(d[k + 1:] >= 5.0))
    seq = synthetic_sequence(grid, LIDAR, WEST_ROUTE, rate=10.0, seed=3, kidnap_time=20.0,
                             kidnap_to_time=j / 10)
    assert np.linalg.norm(seq.gt_poses[k, :2] - seq.gt_poses[k - 1, :2]) >= 5.0
    t = seq.scan_stamps
    assert t[-1] - 20.0 < 30.0

    def recovered(res):
        err = np.linalg.norm(res.poses[:, :, :2] - seq.gt_poses[None, :, :2], axis=-1)
        return ((err < 0.5) & (t >= 20.0)[None]).any(axis=1), err

    on = amcl(max_particles=2000, min_particles=500, recovery_alpha_slow=0.001,
              recovery_alpha_fast=0.1, **PAPER)
    res = run_filter(jax.random.key(3), on, grid, seq, num_seeds=8)
    ok, err = recovered(res)
    assert np.all(err[:, 150:199] < 0.5)   # tracked before the kidnapping
    assert np.all(err[:, 200:205] > 3.0)   # lost right after
    assert ok.mean() >= 0.5, ok
    assert res.info.num_injected.sum() > 0
    # Recovery off: the same program with both averages' rates at zero (w_fast = w_slow).
    off = on.params._replace(recovery_alpha_slow=np.float32(0), recovery_alpha_fast=np.float32(0))
    res_off = run_filter(jax.random.key(3), on, grid, seq, num_seeds=8, params=off)
    assert recovered(res_off)[0].mean() <= 0.125
    assert res_off.info.num_injected.sum() == 0


# --------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------
def test_scan_with_wrong_beam_count(grid, seq, small):
    bad = dataclasses.replace(seq, ranges=seq.ranges[:, :-1])
    with pytest.raises(ParameterError) as e:
        run_filter(jax.random.key(0), small, grid, bad, num_seeds=2)
    assert "180 beams but the lidar spec has 181" in str(e.value) and "\n" not in str(e.value)
    fmap = small.prepare(grid, LIDAR)
    with pytest.raises(ParameterError, match="181"):
        run_filter_arrays(jax.random.key(0), small, fmap, seq.odom_poses, seq.ranges[:, :90], 2)
    state = jax.eval_shape(small.init, jax.random.key(0), fmap, small.params, np.zeros(3))
    with pytest.raises(ParameterError, match="beams"):
        jax.eval_shape(small.step, jax.random.key(0), state, fmap, small.params, np.zeros(3),
                       np.zeros(90))


def test_sequence_without_odometry(grid, seq, small):
    bad = dataclasses.replace(seq, odom_stamps=np.zeros(0), odom_poses=np.zeros((0, 3)))
    with pytest.raises(ParameterError) as e:
        run_filter(jax.random.key(0), small, grid, bad, num_seeds=2)
    assert "has no odometry" in str(e.value) and "\n" not in str(e.value)


def test_map_without_free_space_for_global_localization(seq, small):
    walls = og.OccupancyGrid(np.where(np.arange(400).reshape(20, 20) % 3 == 0, 100, -1).astype(np.int8),
                             0.5, (-1.0, -1.0, 0.0))
    with pytest.raises(MapError) as e:
        run_filter(jax.random.key(0), small, walls, seq, num_seeds=2, global_localization=True)
    assert "no free cell" in str(e.value) and "\n" not in str(e.value)


def test_a_list_of_seeds_runs_those_seeds_of_the_count(grid, seq, small, tracking):
    # Seed i's run depends on its index only: seeds [7, 2] are rows 7 and 2 of the 10.
    some = run_filter(jax.random.key(0), small, grid, seq, num_seeds=[7, 2])
    np.testing.assert_array_equal(some.poses, tracking.poses[[7, 2]])


def test_one_initial_pose_per_seed(grid, seq, small):
    # Three seeds from three starts = each seed run alone from its own start.
    gt0 = sequence_arrays(seq).ground_truth[0]
    starts = gt0 + np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.05], [-0.25, 0.1, -0.08]])
    key = jax.random.key(4)
    both = run_filter(key, small, grid, seq, num_seeds=3, initial_pose=starts)
    for i in range(3):
        alone = run_filter(key, small, grid, seq, num_seeds=[i], initial_pose=starts[i])
        np.testing.assert_array_equal(both.poses[i], alone.poses[0])
    assert not np.array_equal(both.poses[0], both.poses[1])
    with pytest.raises(ParameterError, match="one such row per seed"):
        run_filter(key, small, grid, seq, num_seeds=2, initial_pose=starts)


def test_bad_seed_count_and_filter(grid, seq, small):
    for bad in (0, -1, [], [1, 1], [-2], [0.5], True):
        with pytest.raises(ParameterError, match="num_seeds"):
            run_filter(jax.random.key(0), small, grid, seq, num_seeds=bad)
    with pytest.raises(ParameterError, match="Filter"):
        run_filter_arrays(jax.random.key(0), "amcl", None, seq.odom_poses, seq.ranges)


def test_kidnapped_sequence_jumps_the_truth_not_the_odometry(seq):
    from ogm2pgbm_jax.filters.synthetic import kidnapped_sequence

    k_seq, k, jump = kidnapped_sequence(seq, 20.0, 5.0)
    assert jump >= 5.0 and k == 200
    gt, odom = k_seq.ground_truth, k_seq.odom
    assert len(gt) == len(odom) == len(k_seq.ranges) == len(k_seq.stamps) < len(seq.gt_poses)
    step = np.linalg.norm(np.diff(odom[:, :2], axis=0), axis=1)
    assert step.max() < 0.2  # 1 m/s at 10 Hz: no jump in the odometry
    np.testing.assert_array_equal(gt[:k], seq.gt_poses[:k])
    with pytest.raises(ParameterError, match="never gets"):
        kidnapped_sequence(seq, 20.0, 500.0)
