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


def _two_places():
    """The built-in office, its PGBM, and two stretches of the coverage walk far apart."""
    grid = og.builtin_map()
    pgbm = og.ogm_to_pgbm(grid)
    a = pgbm.path[0:400:2]
    b = pgbm.path[2000:2400:2]     # far away along the walk
    assert np.hypot(*(a[-1, :2] - b[0, :2])) > 3.0
    return grid, pgbm, a, b


def _scans_and_odometry(grid, seen, inc, rng):
    """Noisy scans from the poses ``seen`` and odometry integrating the increments ``inc``
    (3 % noise), as (points, valid, odom)."""
    lidar = og.LidarSpec()
    ranges = np.asarray(og.cast_rays(grid, seen, lidar.angles, lidar.range_max))
    ranges = np.where(ranges < lidar.range_max, ranges + rng.normal(0, 0.02, ranges.shape), np.inf)
    odom = [np.zeros(3)]
    for d in inc * (1 + rng.normal(0, 0.03, inc.shape)):
        odom.append(se2.compose(odom[-1], d))
    pts, valid = scan_points(ranges, lidar.angles, lidar.range_min, lidar.range_max, 360)
    return pts, valid, np.asarray(odom)


def _kidnapped():
    grid, pgbm, a, b = _two_places()
    rng = np.random.default_rng(3)
    truth = np.concatenate([a, b])
    inc = se2.between(truth[:-1], truth[1:])
    inc[len(a) - 1] = [0.1, 0.0, 0.0]           # odometry knows nothing of the jump
    pts, valid, odom = _scans_and_odometry(grid, truth, inc, rng)
    return grid, pgbm, truth, len(a), pts, valid, odom


@pytest.fixture(scope="module")
def kidnapped():
    return _kidnapped()


def test_kidnapped_robot_is_detected_and_relocalized(kidnapped, hypotheses=1):
    # (test_gbl_hypotheses.py runs it with several hypotheses.)
    grid, pgbm, truth, n_a, pts, valid, odom = kidnapped
    a = truth[:n_a]
    cfg = GBLConfig(hypotheses=hypotheses)
    track = make_tracker(probability_field(pgbm), cfg)
    est, info = track(jnp.asarray(truth[0], jnp.float32), jnp.asarray(pts), jnp.asarray(valid),
                      jnp.asarray(np.asarray(odom), jnp.float32))
    err = np.hypot(*(np.asarray(est)[:, :2] - truth[:, :2]).T)
    reloc = np.flatnonzero(np.asarray(info.relocalized))
    assert err[: len(a)].max() < 0.3 and not (reloc < len(a)).any()   # no false alarm before
    # The candidate replaces the tracked pose once verified: fail_nodes failed nodes raise the
    # alarm, verify_nodes more decide; a node every 0.2 m is every 2nd scan here (3 nodes'
    # slack for the score to drop below the alarm level).
    nodes = cfg.fail_nodes + cfg.verify_nodes + 3
    assert len(reloc) >= 1 and reloc[0] - len(a) <= 2 * nodes
    assert err[reloc[0] + 5:].max() < 0.3                              # and tracked after


@pytest.mark.parametrize("lost,early", [(0.0, 0.0), (1.3, 0.0), (0.0, 1.5)])
def test_a_tracked_pose_failing_at_every_node_loses_at_verify_lost(kidnapped, lost, early):
    # With a verification ratio no candidate reaches (verify_check 100) the kidnapped robot
    # is never relocalized -- unless verify_lost is set: the tracked pose then fails at every
    # verification node, and the candidate wins at that lower ratio; or verify_early: it
    # wins after verify_early_nodes nodes already.  The free-space check on the far
    # candidate only (free_space_near off) does not hold the truth back here.
    grid, pgbm, truth, n_a, pts, valid, odom = kidnapped
    cfg = GBLConfig(verify_check=100.0, verify_lost=lost, verify_early=early, free_space=2.0,
                    free_space_near=False, global_check=0.0)
    track = make_tracker(probability_field(pgbm), cfg, grid=grid)
    est, info = track(jnp.asarray(truth[0], jnp.float32), jnp.asarray(pts), jnp.asarray(valid),
                      jnp.asarray(odom, jnp.float32))
    err = np.hypot(*(np.asarray(est)[:, :2] - truth[:, :2]).T)
    reloc = np.flatnonzero(np.asarray(info.relocalized))
    assert err[:n_a].max() < 0.3 and not (reloc < n_a).any()
    if lost == early == 0.0:
        assert len(reloc) == 0 and err[-50:].min() > 1.0
    else:
        nodes = cfg.fail_nodes + (cfg.verify_early_nodes if early else cfg.verify_nodes) + 3
        assert len(reloc) >= 1 and reloc[0] - n_a <= 2 * nodes
        assert err[reloc[0] + 5:].max() < 0.3


def test_a_candidate_no_longer_better_at_the_newest_nodes_does_not_win():
    # The robot is carried to another place for 19 nodes, there and back along the same
    # stretch (no net motion), then carried back to where it was; the odometry notices
    # neither jump.  The global search finds the other place; its candidate explains those
    # nodes far better, and then, after the robot is back, the last few nodes far worse.
    # Its mean over the verification nodes is still above verify_check (1.2 here, with the
    # lost and early rules off): without verify_recent it wins after the robot is back and
    # the robot jumps to the other place; with it the candidate is dropped and the tracked
    # pose, right again, stays.
    grid, pgbm, a, b = _two_places()
    i0, n = 100, 38
    seen = a.copy()
    seen[i0:i0 + n] = np.concatenate([b[:n // 2], b[:n // 2][::-1]])
    inc = se2.between(seen[:-1], seen[1:])
    inc[i0 - 1] = [0.1, 0.0, 0.0]
    inc[i0 + n - 1] = se2.between(a[i0 - 1], a[i0 + n])
    pts, valid, odom = _scans_and_odometry(grid, seen, inc, np.random.default_rng(3))
    args = (jnp.asarray(a[0], jnp.float32), jnp.asarray(pts), jnp.asarray(valid),
            jnp.asarray(odom, jnp.float32))
    after = slice(i0 + n + 40, None)
    for recent in (0.0, 0.7):
        cfg = GBLConfig(verify_check=1.2, verify_lost=0.0, verify_early=0.0, global_check=0.0,
                        drift_check=0.0, verify_recent=recent)
        est, info = make_tracker(probability_field(pgbm), cfg, grid=grid)(*args)
        err = np.hypot(*(np.asarray(est)[:, :2] - a[:, :2]).T)
        reloc = np.flatnonzero(np.asarray(info.relocalized))
        assert err[:i0].max() < 0.1
        if recent:
            assert len(reloc) == 0 and err[after].max() < 0.1
        else:
            assert len(reloc) >= 1 and reloc[0] >= i0 + n and err[reloc[0]] > 1.0


def test_odometry_factor_yaw_sigma_grows_with_distance():
    from ogm2pgbm_jax.gbl.config import split_config
    from ogm2pgbm_jax.gbl.residuals import _odom_residual

    def residual(a, b, meas, cfg):
        kernel, params = split_config(cfg)
        return _odom_residual(a, b, meas, params, kernel.yaw_per_m)

    a = jnp.zeros((1, 3))
    meas = jnp.array([[2.0, 0.0, 0.3]])                 # 2 m ahead, turning 0.3 rad
    b = jnp.array([[2.0, 0.0, 0.3 + 0.01]])             # the yaw off by 0.01 rad
    base = GBLConfig(odom_sigma_xy=(0.01, 0.05), odom_sigma_yaw=(0.02, 0.1))
    per_m = GBLConfig(odom_sigma_xy=(0.01, 0.05), odom_sigma_yaw=(0.02, 0.1),
                      odom_sigma_yaw_per_m=0.04)
    r0 = np.asarray(residual(a, b, meas, base))[0]
    r1 = np.asarray(residual(a, b, meas, per_m))[0]
    # sin(0.01) / (0.02 + 0.1 * 0.3) and / (0.02 + 0.1 * 0.3 + 0.04 * 2); x, y unchanged.
    np.testing.assert_allclose(r0[2], np.sin(0.01) / 0.05, rtol=1e-5)
    np.testing.assert_allclose(r1[2], np.sin(0.01) / 0.13, rtol=1e-5)
    np.testing.assert_array_equal(r0[:2], r1[:2])


def test_the_step_form_is_the_batched_tracker_on_one_start(drive):
    # make_tracker decides the nodes online (float32) and runs the batched tracker's node step:
    # the same node scans as node_schedule, the same first node as make_batch_tracker and the
    # same track after it (the two programs compile apart, so the last bits, and through the
    # discrete correlative search a few millimetres, may differ), and between nodes the last
    # node's estimate moved by the odometry.
    from ogm2pgbm_jax.gbl.tracker import make_batch_tracker, node_schedule

    _, pgbm, truth, odom, pts, valid = drive
    cfg = GBLConfig()
    field = probability_field(pgbm)
    init = (truth[0] + np.array([0.1, -0.1, 0.05])).astype(np.float32)
    est, info = make_tracker(field, cfg)(init, pts, valid, odom.astype(np.float32))
    est = np.asarray(est)
    sched = node_schedule(odom, cfg)
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(info.node)), sched)
    b_est, _, _ = make_batch_tracker(field, cfg)(
        init[None], pts[sched], valid[sched], odom[sched].astype(np.float32))
    b_est = np.asarray(b_est)[0]
    np.testing.assert_allclose(est[sched[0]], b_est[0], atol=1e-5)
    gap = np.hypot(*(est[sched, :2] - b_est[:, :2]).T)
    turn = np.abs(se2.wrap_angle(est[sched, 2] - b_est[:, 2]))
    assert gap.max() < 0.05 and np.degrees(turn.max()) < 2.0
    assert rmse(est, truth)[0] < 0.03 and rmse(b_est, truth[sched])[0] < 0.03
    last = np.searchsorted(sched, np.arange(len(odom)), side="right") - 1
    moved = se2.compose(est[sched[last]], se2.between(odom[sched[last]], odom))
    off = np.setdiff1d(np.arange(len(odom)), sched)
    np.testing.assert_allclose(est[off, :2], moved[off, :2], atol=1e-4)


@pytest.mark.parametrize("free_space", [False, True, "far"])
def test_drift_search_finds_the_pose_the_window_was_seen_from(drive, free_space):
    # The drift check scores the newest nodes (placed by the odometry) at poses on a grid
    # around the tracked one: from a pose that is a grid offset away from the truth it finds
    # the truth (within a grid step) and reports it explains the window clearly better; at
    # the truth it finds nothing better.  With the free-space check it ranks the grid's
    # separate peaks by the score times the free-space factor: the same holds.  With the
    # check on far candidates only (free_space_near off) the drift check is the one without
    # the check, to the bit.
    from ogm2pgbm_jax.gbl.config import split_config
    from ogm2pgbm_jax.gbl.matching import build_matching, prepare_maps

    grid, pgbm, truth, _, pts, valid = drive

    def matching(free_space):
        cfg = GBLConfig(free_space=2.0 if free_space else 0.0,
                        free_space_near=free_space != "far")
        kernel, params = split_config(cfg)
        maps = prepare_maps(probability_field(pgbm), cfg, grid=grid)
        return cfg, build_matching(maps, kernel, params)

    cfg, m = matching(free_space)
    assert (m.free_space_factor is not None) == bool(free_space)
    idx = np.arange(0, 20 * cfg.window, 20)                 # 2 m between nodes, 10 nodes
    wpts, wv = jnp.asarray(pts[idx]), jnp.asarray(valid[idx])
    wo = jnp.asarray(truth[idx], jnp.float32)                # perfect odometry
    true = truth[idx[-1]]
    off = np.array([0.5, -0.3, np.radians(4.0)])             # on the grid (0.1 m, 2 deg)
    start = se2.compose(true, se2.inverse(off))
    best, ratio = jax.jit(m.drift_search)(jnp.asarray(start, jnp.float32), wpts, wv, wo)
    d = se2.between(true, np.asarray(best, np.float64))
    assert np.hypot(d[0], d[1]) <= cfg.drift_xy_step + 1e-6
    assert abs(np.degrees(d[2])) <= cfg.drift_yaw_step_deg + 1e-6
    assert float(ratio) > cfg.drift_check
    best, ratio = jax.jit(m.drift_search)(jnp.asarray(true, jnp.float32), wpts, wv, wo)
    d = se2.between(true, np.asarray(best, np.float64))
    assert np.hypot(d[0], d[1]) <= cfg.drift_xy_step + 1e-6 and float(ratio) < 1.1
    if free_space == "far":
        plain = matching(False)[1]
        for q in (start, true):
            q = jnp.asarray(q, jnp.float32)
            for a, b in zip(jax.jit(m.drift_search)(q, wpts, wv, wo),
                            jax.jit(plain.drift_search)(q, wpts, wv, wo)):
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("free_space", [False, True])
def test_the_drift_check_brings_a_window_stuck_off_the_truth_back(drive, free_space):
    # Without the correlative search and the wide start search the window starts 0.6 m off
    # and Levenberg-Marquardt alone stays there for a long stretch (the failure test sees a
    # steady score, so it never fires); the drift check finds the truth and its moved window
    # wins the verification -- with the free-space check (the grid given) as without it.
    grid, pgbm, truth, odom, pts, valid = drive
    field = probability_field(pgbm)
    init = jnp.asarray(truth[0] + np.array([-0.5, 0.3, 0.05]), jnp.float32)
    args = (jnp.asarray(pts), jnp.asarray(valid), jnp.asarray(odom, jnp.float32))
    errs = {}
    for check in (0.0, 1.25):
        cfg = GBLConfig(csm=False, init_search_xy=0.0, drift_check=check,
                        free_space=2.0 if free_space else 0.0, free_space_near=free_space,
                        drift_early=1.5 if free_space else 0.0)
        track = make_tracker(field, cfg, grid=grid)
        est, _ = track(init, *args)
        errs[check] = np.hypot(*(np.asarray(est)[:, :2] - truth[:, :2]).T)
    assert errs[0.0][50:100].max() > 0.2                    # stuck without the check
    assert errs[1.25][70:].max() < 0.1                      # back on the truth with it


def test_the_free_space_factor_counts_the_beams_that_cross_a_wall():
    # One wall (the cells of x in [3.0, 3.05) m) in a 5 m room; from (1, 2.5) facing it, the
    # beams within +-30 deg meet its face at 2 / cos(angle).  Beams ending 0.6 m behind the
    # face cross it, beams ending before it or 0.1 m into it (within free_space_tol) do not,
    # invalid beams do not count: the factor is 1 - free_space x crossing / valid.
    from ogm2pgbm_jax.gbl.config import split_config
    from ogm2pgbm_jax.gbl.matching import build_matching, prepare_maps
    from ogm2pgbm_jax.maps.field import distance_target
    from ogm2pgbm_jax.maps.grid import OccupancyGrid

    data = np.zeros((100, 100), np.int8)
    data[:, 60] = 100
    grid = OccupancyGrid(data, 0.05, (0.0, 0.0, 0.0))
    ang = np.radians(np.linspace(-30.0, 30.0, 40))
    face = 2.0 / np.cos(ang)
    kind = np.arange(40) % 4                   # 0: before, 1: just into, 2: behind, 3: invalid
    r = np.select([kind == 0, kind == 1, kind == 2], [face - 0.5, face + 0.1, face + 0.6], 9.0)
    pts = np.c_[r * np.cos(ang), r * np.sin(ang)].astype(np.float32)
    valid = kind != 3
    for weight in (1.0, 2.0):
        cfg = GBLConfig(free_space=weight)
        kernel, params = split_config(cfg, "distance")
        maps = prepare_maps(distance_target(grid, 1.0), cfg, "distance", grid)
        factor = build_matching(maps, kernel, params).free_space_factor
        pose = jnp.asarray([1.0, 2.5, 0.0], jnp.float32)
        got = float(jax.jit(factor)(pose, jnp.asarray(pts), jnp.asarray(valid)))
        assert got == pytest.approx(max(1.0 - weight * (kind == 2).sum() / valid.sum(), 0.0),
                                    abs=1e-6)
        # Turned away from the wall, no beam crosses it.
        back = jnp.asarray([1.0, 2.5, np.pi], jnp.float32)
        assert float(jax.jit(factor)(back, jnp.asarray(pts), jnp.asarray(valid))) == 1.0
    # Without a grid there is no check.
    assert build_matching(prepare_maps(distance_target(grid, 1.0), cfg, "distance"), kernel,
                          params).free_space_factor is None


@pytest.mark.parametrize("offset", [(3.0, 0.0, 0.0), (2.0, -2.0, 0.5)])
def test_the_global_check_finds_a_start_at_the_wrong_place(drive, offset):
    # A start metres off: the score memory begins at the wrong place's score, so the
    # failure test never fires (without the global check the track is still metres off 100
    # scans later); the periodic global search's pose explains the window far better, is
    # verified beside the tracked one and replaces it (counted as a relocalization).
    _, pgbm, truth, odom, pts, valid = drive
    field = probability_field(pgbm)
    init = jnp.asarray(truth[0] + np.array(offset), jnp.float32)
    args = (jnp.asarray(pts), jnp.asarray(valid), jnp.asarray(odom, jnp.float32))
    cfg = GBLConfig()
    out = {}
    for check in (0.0, cfg.global_check):
        est, info = make_tracker(field, GBLConfig(global_check=check))(init, *args)
        out[check] = (np.hypot(*(np.asarray(est)[:, :2] - truth[:, :2]).T),
                      np.flatnonzero(np.asarray(info.relocalized)))
    err, reloc = out[0.0]
    assert err[100] > 1.0
    err, reloc = out[cfg.global_check]
    # The first check runs at node global_every, the verification takes verify_nodes more;
    # a node every 0.2 m is every 2nd scan here.
    assert len(reloc) >= 1 and reloc[0] <= 2 * (cfg.global_every + cfg.verify_nodes) + 4
    assert err[reloc[0] + 5:].max() < 0.1


@pytest.mark.parametrize("field,value,match", [
    ("drift_every", 0, "drift_every must be an integer >= 1"),
    ("global_every", 0, "global_every must be an integer >= 1"),
    ("drift_points", 2.5, "drift_points must be an integer >= 1"),
    ("drift_check", -1.0, "drift_check must be a number >= 0"),
    ("global_check", float("nan"), "global_check must be a number >= 0"),
    ("drift_xy_step", 0.0, "drift_xy_step must be > 0"),
    ("free_space", -0.5, "free_space must be a number >= 0"),
    ("free_space_tol", float("inf"), "free_space_tol must be a number >= 0"),
    ("drift_peaks", 0, "drift_peaks must be an integer >= 1"),
    ("drift_early", "1.5", "drift_early must be a number >= 0"),
    ("drift_early_nodes", 0, "drift_early_nodes must be an integer >= 1"),
    ("verify_lost", -1.3, "verify_lost must be a number >= 0"),
    ("verify_early", float("nan"), "verify_early must be a number >= 0"),
    ("verify_early_nodes", 0, "verify_early_nodes must be an integer >= 1"),
    ("verify_recent", 1.0, r"verify_recent must be a number in \[0, 1\)"),
    ("verify_recent", -0.1, r"verify_recent must be a number in \[0, 1\)"),
    ("hypotheses", 0, "hypotheses must be an integer >= 1"),
    ("hypotheses", 2.0, "hypotheses must be an integer >= 1"),
    ("relocalize", 1, "relocalize must be true or false"),
    ("free_space_near", "no", "free_space_near"),
])
def test_bad_drift_and_global_check_parameters_are_one_line_errors(field, value, match):
    with pytest.raises(ParameterError, match=match):
        GBLConfig(**{field: value})
