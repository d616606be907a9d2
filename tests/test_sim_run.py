"""Short simulated sequences on the built-in office: scans against a numpy reference at the
same instant, no collisions, motion limits, odometry, determinism, overlap."""

import math

import numpy as np
import pytest

import ogm2pgbm_jax as og
from ogm2pgbm_jax import se2
from ogm2pgbm_jax.errors import Ogm2PgbmError
from ogm2pgbm_jax.maps.distance import distance_field
from ogm2pgbm_jax.sim import LidarNoise, OdometryNoise, SimConfig, save_simulation, simulate
from ogm2pgbm_jax.sim.agents import plan_agents
from ogm2pgbm_jax.sim.motion import RobotRoute, simulate_motion
from ogm2pgbm_jax.sim.pipeline import SUITE_AGENTS, render_preview
from ogm2pgbm_jax.sim.world import make_world
from reference.raycast_ref import cast_rays_ref
from reference.sim_agents_ref import disc_clearance, ray_humans_ref

DURATION = 20.0


@pytest.fixture(scope="module")
def bim():
    return og.builtin_map()


@pytest.fixture(scope="module")
def exact(bim):
    """Reality with 5 humans, perfect sensors."""
    cfg = SimConfig(world="reality", num_agents=5, duration=DURATION, seed=3,
                    lidar_noise=LidarNoise(0.0, 0.0, 0.0),
                    odometry=OdometryNoise(**{k: 0.0 for k in (
                        "alpha1", "alpha2", "alpha3", "alpha4", "alpha5", "scale_std",
                        "yaw_bias_std", "yaw_bias_walk", "imu_bias_std", "imu_noise_std")}))
    return simulate(bim, cfg)


@pytest.fixture(scope="module")
def noisy(bim, exact):
    """The same run with the default sensor noise (same world, same humans)."""
    return simulate(bim, exact.config.replace(lidar_noise=LidarNoise(), odometry=OdometryNoise()),
                    world=exact.world)


def reference_ranges(res, idx):
    """Numpy ranges of scans ``idx``: exact grid traversal of the world's LiDAR grid and
    closest-approach hits on the humans, at the scans' instants; inf = no return."""
    seq, world, m = res.sequence, res.world, res.motion
    lidar = seq.lidar
    steps = res.scan_steps[idx]
    poses = np.asarray(se2.compose(m.poses[steps], seq.T_base_laser))
    grid = world.lidar
    static, _ = cast_rays_ref(grid.data, grid.resolution, grid.origin, poses, lidar.angles,
                              lidar.range_max + 0.2)
    static = np.where(static < lidar.range_max + 0.2, static, np.inf)
    humans = ray_humans_ref(poses[:, :2], poses[:, 2], lidar.angles,
                            (m.agent_xy[steps], m.agent_yaw[steps], m.agent_phase[steps]),
                            res.config.agents)
    r = np.minimum(static, humans)
    valid = (r >= lidar.range_min) & (r <= lidar.range_max)
    return np.where(valid, r, np.inf), humans


def tour(bim, world_name, seed, humans, rooms=None, duration=120.0):
    """The robot's and the humans' motion of a suite sequence (no scans): world, config,
    humans' plan and the motion."""
    n, mode = SUITE_AGENTS[world_name]
    cfg = SimConfig(world=world_name, seed=seed, num_agents=n if humans else 0,
                    agent_mode=mode, duration=duration)
    world = make_world(bim, world_name, seed, rooms=rooms)
    plan = plan_agents(world, cfg.num_agents, cfg.resolved_agent_mode, cfg.agents, seed,
                       avoid_xy=world.start_xy)
    m = simulate_motion(world, cfg.robot, plan, cfg.agents, duration, cfg.rate,
                        route=RobotRoute(world, cfg.robot))
    return world, cfg, plan, m


def collisions(world, cfg, m, every_human=1):
    """(robot steps overlapping an obstacle, robot-human contacts, human steps overlapping
    an obstacle), exact disc-against-cell-squares tests at every ground-truth step."""
    g = world.solid
    r_robot, r_human = cfg.robot.radius, cfg.agents.radius
    d = disc_clearance(g.data, g.resolution, g.origin, m.poses[:, :2], r_robot)
    robot = int((d < r_robot).sum())
    if m.agent_xy.shape[1] == 0:
        return robot, 0, 0
    gap = np.hypot(*(m.agent_xy - m.poses[:, None, :2]).transpose(2, 0, 1))
    dh = disc_clearance(g.data, g.resolution, g.origin,
                        m.agent_xy[::every_human].reshape(-1, 2), r_human)
    return robot, int((gap < r_robot + r_human).sum()), int((dh < r_human).sum())


def scans_with_humans(res, count=12):
    m = res.motion
    steps = res.scan_steps
    d = np.hypot(*(m.agent_xy[steps] - m.poses[steps][:, None, :2]).transpose(2, 0, 1))
    order = np.argsort(d.min(axis=1))
    return np.sort(order[:count])


def test_counts_and_stamps(exact):
    assert exact.sequence.drive == "holonomic"  # the simulated robot; localize reads it
    seq = exact.sequence
    assert seq.num_scans == 800 and seq.num_beams == 1081
    assert len(seq.odom_stamps) == 1000 and len(seq.gt_stamps) == 4000
    assert len(seq.imu_stamps) == 2000
    np.testing.assert_array_equal(seq.scan_stamps, np.arange(800) / 40.0)
    np.testing.assert_array_equal(seq.odom_stamps, np.arange(1000) / 50.0)
    np.testing.assert_array_equal(seq.gt_stamps, np.arange(4000) / 200.0)
    assert seq.start_time == 1_700_000_000


def test_ranges_agree_with_numpy_reference_at_the_same_instant(exact):
    idx = scans_with_humans(exact)
    want, humans = reference_ranges(exact, idx)
    got = exact.sequence.ranges[idx].astype(np.float64)
    assert np.isfinite(humans).sum() > 200          # the humans are in these scans
    same_validity = np.isfinite(got) == np.isfinite(want)
    assert same_validity.mean() > 0.999
    both = np.isfinite(got) & np.isfinite(want)
    err = np.abs(got - want)[both]
    # float32 casting against float64 traversal: equal but for rays grazing a cell corner.
    assert np.mean(err <= 1e-3) > 0.999
    hit_human = both & (humans <= want + 1e-9)
    np.testing.assert_allclose(got[hit_human], want[hit_human], atol=2e-4)


def test_noise_is_as_documented(noisy, exact):
    idx = np.arange(0, 800, 20)
    got = noisy.sequence.ranges[idx].astype(np.float64)
    ref = exact.sequence.ranges[idx].astype(np.float64)
    lid = noisy.config.lidar_noise
    inner = np.isfinite(ref) & (ref > 0.2) & (ref < 9.5)
    ok = inner & np.isfinite(got)
    ref = np.where(np.isfinite(ref), ref, 0.0)
    z = (got - ref)[ok] / (lid.range_sigma + lid.range_sigma_per_m * ref[ok])
    # Standard normal residuals (about 30k samples): mean and spread within a few percent.
    assert abs(z.mean()) < 0.03 and 0.95 < z.std() < 1.05
    dropped = (inner & ~np.isfinite(got)).sum() / inner.sum()
    assert 0.003 < dropped < 0.008                     # 0.5 % dropouts


def test_no_collisions_at_any_ground_truth_step(exact, noisy):
    for res in (exact, noisy):
        world, m = res.world, res.motion
        robot = res.config.robot
        # The robot's disc never overlaps a cell of the world that is not free.
        d = disc_clearance(world.solid.data, world.solid.resolution, world.solid.origin,
                           m.poses[:, :2], robot.radius)
        assert d.min() >= robot.radius
        # Robot and humans never touch (discs of 0.35 m and 0.25 m).
        gap = np.hypot(*(m.agent_xy - m.poses[:, None, :2]).transpose(2, 0, 1))
        assert gap.min() >= robot.radius + res.config.agents.radius
        # Humans never cross the world's obstacles (their 0.25 m body stays on free floor).
        pts = m.agent_xy.reshape(-1, 2)
        dh = disc_clearance(world.solid.data, world.solid.resolution, world.solid.origin,
                            pts, res.config.agents.radius)
        assert dh.min() >= res.config.agents.radius


def test_robot_never_waits_for_a_human_that_waits_for_it(bim):
    """Disaster, seed 3, six humans heading for the main door: one steps aside into a room
    for the robot and waits there for the robot to leave.  The robot, turned towards its next
    goal, drives away from it (a human it drives away from does not hold it), so neither
    waits for ever: the tour goes on through every room (it stopped after 7 of 11 rooms when
    any human within the zone held the robot), without a collision."""
    world, cfg, plan, m = tour(bim, "disaster", 3, humans=True)
    assert plan.num_agents == 6 and plan.mode == "evacuate"
    assert m.visited == list(range(world.rooms.num_rooms)) == sorted(world.reachable)
    assert set(m.goals) == set(world.reachable)
    assert collisions(world, cfg, m) == (0, 0, 0)
    # Nobody stands still for long: the robot moves in every 10 s window.
    v = np.hypot(*np.diff(m.poses[:, :2], axis=0).T)
    moved = np.add.reduceat(v, np.arange(0, len(v), 2000))
    assert moved.min() > 1.0


def test_motion_limits(exact):
    m, robot = exact.motion, exact.config.robot
    dt = 1 / exact.config.rate
    v = np.hypot(*np.diff(m.poses[:, :2], axis=0).T) / dt
    assert v.max() <= robot.max_speed + 1e-6 and v.max() > 0.9 * robot.max_speed
    # Speed changes at most max_accel (measured as distance driven per 50 ms: the path is a
    # polyline of 1 cm segments, and a 5 mm step across a vertex is a shorter chord).
    k = 10
    driven = np.concatenate([[0.0], np.cumsum(v * dt)])
    vc = (driven[k:] - driven[:-k]) / (k * dt)
    dv = np.abs(vc[k:] - vc[:-k])
    assert m.emergency_stops == 0
    assert dv.max() <= robot.max_accel * k * dt + 0.01
    w = np.abs(se2.wrap_angle(np.diff(m.poses[:, 2]))) / dt
    assert w.max() <= robot.max_yaw_rate + 1e-6
    # Humans walk at their speeds (or stand).
    hv = np.hypot(*np.diff(m.agent_xy, axis=0).transpose(2, 0, 1)) / dt
    assert np.all(hv <= exact.agents.speeds[None, :] * (1 + 1e-6) + 1e-9)
    assert np.median(hv) > 0.5


def test_perfect_odometry_is_the_ground_truth_motion(exact):
    seq = exact.sequence
    gt = seq.groundtruth_at(seq.odom_stamps)
    want = np.asarray(se2.between(gt[:1], gt))
    np.testing.assert_allclose(seq.odom_poses[:, :2], want[:, :2], atol=1e-9)
    assert np.abs(se2.wrap_angle(seq.odom_poses[:, 2] - want[:, 2])).max() < 1e-9
    # IMU: the mean yaw rate over each 10 ms period.
    yaw = seq.groundtruth_at(seq.imu_stamps)[:, 2]
    rate = se2.wrap_angle(np.diff(yaw)) * 100.0
    np.testing.assert_allclose(seq.imu_yaw_rate[1:], rate, atol=1e-9)


def test_noisy_odometry_drifts_slowly(noisy, exact):
    a, b = noisy.sequence, exact.sequence
    err = np.hypot(*(a.odom_poses[:, :2] - b.odom_poses[:, :2]).T)
    path = np.sum(np.hypot(*np.diff(b.odom_poses[:, :2], axis=0).T))
    assert 0 < err[-1] < 0.1 * path
    imu_res = a.imu_yaw_rate - b.imu_yaw_rate
    assert 0.004 < imu_res.std() < 0.006                 # 0.005 rad/s white noise


def test_overlap_is_recomputed_from_the_files(noisy, bim):
    seq = noisy.sequence
    near = distance_field(bim, 1.0) <= 0.10 + 1e-6
    pose = np.asarray(se2.compose(seq.scan_groundtruth(), seq.T_base_laser))
    r = seq.ranges.astype(np.float64)
    ok = np.isfinite(r)
    a = pose[:, 2:3] + seq.lidar.angles[None]
    x = pose[:, 0:1] + np.where(ok, r, 0) * np.cos(a)
    y = pose[:, 1:2] + np.where(ok, r, 0) * np.sin(a)
    rows, cols = bim.world_to_cell(np.stack([x, y], -1))
    inlier = ok & near[np.clip(rows, 0, bim.height - 1), np.clip(cols, 0, bim.width - 1)]
    assert math.isclose(noisy.overlap, inlier.sum() / ok.sum(), abs_tol=2e-4)
    assert 0.45 <= noisy.overlap <= 0.80


def test_same_seed_identical_files_other_seed_differs(bim, tmp_path, noisy):
    cfg = noisy.config.replace(duration=3.0)
    a = simulate(bim, cfg, world=noisy.world)
    b = simulate(bim, cfg, world=noisy.world)
    save_simulation(a, tmp_path / "a")
    save_simulation(b, tmp_path / "b")
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert {"meta.yaml", "scans.npz", "groundtruth.tum", "odometry.tum", "imu.txt", "map.yaml",
            "world.yaml", "world_solid.yaml", "agents.npz"} <= set(names)
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    c = simulate(bim, cfg.replace(seed=4))
    assert not np.array_equal(c.world.lidar.data, a.world.lidar.data)
    assert not np.allclose(c.motion.agent_xy[0], a.motion.agent_xy[0])
    assert not np.array_equal(c.sequence.ranges, a.sequence.ranges)


def test_preview(noisy, tmp_path):
    png = render_preview(noisy, tmp_path / "p.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("kw,msg", [
    ({"duration": 0.0}, "duration must be a number of seconds > 0"),
    ({"duration": -3.0}, "duration must be a number of seconds > 0"),
    ({"world": "moon"}, "unknown world 'moon'"),
    ({"num_agents": -1}, "num_agents must be an integer >= 0"),
    ({"rate": 120.0}, "must be a multiple of the odometry rate 50 Hz"),
    ({"rate": 100.0}, "must be a multiple of the LiDAR rate 40 Hz"),
])
def test_bad_configuration(kw, msg):
    with pytest.raises(Ogm2PgbmError) as e:
        SimConfig(**kw)
    assert msg in str(e.value) and "\n" not in str(e.value)
