"""run_gbl / run_gmcl_gbl on a synthetic drive through the built-in office, and their bad inputs."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

import ogm2pgbm_jax as og
from ogm2pgbm_jax import filters, se2
from ogm2pgbm_jax.errors import MapError, ParameterError
from ogm2pgbm_jax.filters.synthetic import synthetic_sequence
from ogm2pgbm_jax.gbl import (
    GBLConfig,
    check_lidar,
    check_map_frame,
    node_schedule,
    perturbed_starts,
    run_gbl,
    run_gmcl_gbl,
)
from ogm2pgbm_jax.gbl.config import load_config

# Small and quick: the same config everywhere so the tracker compiles once.
CFG = GBLConfig(window=5, points=120)
# A small GMCL (as tests/test_filters_run.py's filter, plus GMCL's defaults).
GMCL_SETS = {"max_particles": 400, "min_particles": 100, "odom_model_type": "omni",
             "alpha3": 0.8, "alpha5": 0.1, "max_beams": 30, "laser_likelihood_max_dist": 2.5,
             "pf_err": 0.01, "update_min_d": 0.1, "update_min_a": 0.3}


@pytest.fixture(scope="module")
def office():
    grid = og.builtin_map()
    pgbm = og.ogm_to_pgbm(grid)
    # The laser 10 cm ahead of the base: the tracker must estimate T_map_base.
    seq = synthetic_sequence(grid, pgbm.lidar, rate=10.0, seed=1, duration=25.0,
                             T_base_laser=(0.1, 0.0, 0.0))
    return grid, pgbm, seq


def errors(res):
    e = np.linalg.norm(res.poses[..., :2] - res.ground_truth[None, :, :2], axis=-1)
    yaw = np.abs(se2.wrap_angle(res.poses[..., 2] - res.ground_truth[None, :, 2]))
    return e, yaw


def test_perturbed_starts_have_the_asked_magnitudes():
    pose = np.array([1.0, 2.0, 3.1])
    s = perturbed_starts(jax.random.key(3), pose, 50, (0.3, np.radians(10.0)))
    assert s.shape == (50, 3) and np.array_equal(s[0], pose)
    np.testing.assert_allclose(np.hypot(*(s[1:, :2] - pose[:2]).T), 0.3, atol=1e-9)
    np.testing.assert_allclose(np.abs(se2.wrap_angle(s[1:, 2] - pose[2])), np.radians(10.0),
                               atol=1e-9)
    assert (s[:, 2] >= -np.pi).all() and (s[:, 2] < np.pi).all()
    # Directions and sides vary; same key, same starts.
    assert np.ptp(np.arctan2(*(s[1:, 1::-1] - pose[1::-1]).T)) > 3.0
    assert np.array_equal(s, perturbed_starts(jax.random.key(3), pose, 50, (0.3, np.radians(10.0))))
    # Start i depends on the key and i only: any subset is those rows.
    sub = perturbed_starts(jax.random.key(3), pose, [7, 0, 49], (0.3, np.radians(10.0)))
    assert np.array_equal(sub, s[[7, 0, 49]])
    assert np.array_equal(perturbed_starts(jax.random.key(3), pose, 5, (0.3, 0.2)),
                          perturbed_starts(jax.random.key(3), pose, 9, (0.3, 0.2))[:5])


def test_node_schedule_follows_the_motion_filter():
    odom = np.c_[np.arange(0, 1.0, 0.03), np.zeros(34), np.zeros(34)]
    sched = node_schedule(odom, GBLConfig(node_distance=0.1))
    # Every 4th pose is > 0.1 m past the last node (0.12 m).
    np.testing.assert_array_equal(sched, np.arange(0, 34, 4))


def test_run_gbl_tracks_from_every_perturbed_start(office):
    grid, pgbm, seq = office
    res = run_gbl(jax.random.key(0), pgbm, seq, num_starts=4, config=CFG, grid=grid)
    t = len(seq.scan_stamps)
    assert (res.method, res.global_localization) == ("gbl", False)
    assert res.poses.shape == (4, t, 3) and res.covariances.shape == (4, t, 3, 3)
    np.testing.assert_array_equal(res.stamps, seq.scan_stamps)
    np.testing.assert_array_equal(res.ground_truth, seq.gt_poses)
    e, yaw = errors(res)
    # 0.3 m / 10 deg off at the start, tracked to within centimetres after a few nodes.
    settled = seq.scan_stamps >= 2.0
    assert np.sqrt(np.mean(e[:, settled] ** 2, axis=1)).max() < 0.03
    assert e[:, settled].max() < 0.15
    assert np.degrees(np.sqrt(np.mean(yaw[:, settled] ** 2, axis=1))).max() < 1.0
    # The starts' offsets are corrected: dead reckoning from the same perturbed starts
    # (documented: perturbed_starts of the same key) keeps them.
    starts = perturbed_starts(jax.random.key(0), seq.gt_poses[0], 4, (0.3, np.radians(10.0)))
    rel = se2.between(seq.odom_poses[:1], seq.odom_poses)
    for i in range(1, 4):
        dead = se2.compose(np.broadcast_to(starts[i], rel.shape), rel)
        dead_e = np.linalg.norm(dead[:, :2] - seq.gt_poses[:, :2], axis=1)
        assert np.sqrt(np.mean(dead_e[settled] ** 2)) > 3 * np.sqrt(np.mean(e[i, settled] ** 2))
    # Info and covariances.
    info = res.info
    assert info.node[0] and info.node.sum() == len(node_schedule(seq.odom_poses, CFG))
    assert np.isnan(info.score[:, ~info.node]).all() and (info.score[:, info.node] > 0.3).all()
    assert not info.relocalized.any() and info.tracking.all()
    c = res.covariances
    np.testing.assert_allclose(c, np.swapaxes(c, -1, -2), atol=1e-9)
    assert (np.linalg.eigvalsh(c) > 0).all()
    m = res.metrics()
    assert m["method"] == "gbl" and m["summary"]["num_failed"] == 0
    # Deterministic: the same key gives the same bits.
    again = run_gbl(jax.random.key(0), pgbm, seq, num_starts=4, config=CFG, grid=grid)
    assert np.array_equal(again.poses, res.poses)
    # Explicit starts: the same starts given as a list run the same program, bit for bit.
    given = run_gbl(None, pgbm, seq, starts=starts, config=CFG, grid=grid)
    assert np.array_equal(given.poses, res.poses)
    # Starts are seeds: a list of start indices gives those rows of the whole run, bit for
    # bit (each start tracks on its own), so an evaluation cache can resume start by start.
    some = run_gbl(jax.random.key(0), pgbm, seq, num_starts=[3, 1], config=CFG, grid=grid)
    assert np.array_equal(some.poses, res.poses[[3, 1]])
    assert np.array_equal(some.covariances, res.covariances[[3, 1]])


def test_run_gmcl_gbl_hands_off_once_gmcl_is_certain(office):
    grid, pgbm, seq = office
    g = filters.gmcl(None, **GMCL_SETS)
    res = run_gmcl_gbl(jax.random.key(1), pgbm, grid, seq, num_seeds=3, gmcl=g, config=CFG)
    assert (res.method, res.global_localization, res.num_seeds) == ("gmcl+gbl", True, 3)
    # The same GMCL run on its own: before the hand-off the poses are GMCL's.
    ref = filters.run_filter(jax.random.key(1), g, grid, seq, 3, global_localization=True)
    var = np.diagonal(ref.covariances, axis1=-2, axis2=-1)
    h = res.info.handoff_index
    e, _ = errors(res)
    e_ref = np.linalg.norm(ref.poses[..., :2] - ref.ground_truth[None, :, :2], axis=-1)
    for i in range(3):
        first = np.flatnonzero((var[i] < 0.05).all(-1))
        assert len(first) and h[i] >= first[0]
        assert h[i] - first[0] <= 3              # the next node (a 0.1 m motion filter)
        np.testing.assert_array_equal(res.poses[i, :h[i]], ref.poses[i, :h[i]])
        assert not res.info.tracking[i, :h[i]].any() and res.info.tracking[i, h[i]:].all()
        # The GBL restarts from GMCL's pose (within its wide start search).
        assert np.linalg.norm(res.poses[i, h[i], :2] - ref.poses[i, h[i], :2]) < 0.6
        # The office's corridors look alike: where GMCL converged to the right place, the
        # GBL tracks from there.
        if e_ref[i, first[0]] < 0.3:
            assert e[i, h[i] + 10:].max() < 0.15
            assert np.sqrt(np.mean(e[i, h[i] + 10:] ** 2)) < 0.03
    # Seeds are seeds: a list of seed indices with those rows of GMCL's run gives those rows.
    part = dataclasses.replace(ref, poses=ref.poses[[2, 0]], covariances=ref.covariances[[2, 0]])
    some = run_gmcl_gbl(jax.random.key(1), pgbm, grid, seq, num_seeds=[2, 0], gmcl=g,
                        config=CFG, gmcl_result=part)
    assert np.array_equal(some.poses, res.poses[[2, 0]])


def test_lidar_spec_of_the_pgbm_must_match(office):
    _, pgbm, seq = office
    short = dataclasses.replace(pgbm, lidar=dataclasses.replace(pgbm.lidar, range_max=5.0))
    with pytest.raises(ParameterError, match="range_max is 10.0 but the PGBM was built with 5.0"):
        run_gbl(jax.random.key(0), short, seq, num_starts=2, config=CFG)
    # Converted: returns beyond the map's range are dropped.
    assert check_lidar(short, seq.lidar, convert=True) == 5.0
    assert check_lidar(pgbm, seq.lidar) is None


def test_map_frame_of_the_sequence_must_be_the_pgbms(office):
    grid, pgbm, seq = office
    check_map_frame(pgbm, grid)
    moved = dataclasses.replace(grid, origin=(grid.origin[0] + 0.5, grid.origin[1], 0.0)) \
        if dataclasses.is_dataclass(grid) else None
    if moved is None:
        pytest.skip("OccupancyGrid is not a dataclass")
    with pytest.raises(MapError, match="origin .* differs from the PGBM's map frame"):
        run_gbl(jax.random.key(0), pgbm, seq, num_starts=2, config=CFG, grid=moved)


def test_window_of_zero_nodes_and_other_bad_configs_are_errors(tmp_path):
    with pytest.raises(ParameterError, match="window must be an integer >= 1"):
        GBLConfig(window=0)
    with pytest.raises(ParameterError, match="window must be an integer >= 1"):
        load_config({"window": 0})
    f = tmp_path / "gbl.yaml"
    f.write_text("windw: 5\n")
    with pytest.raises(ParameterError, match=r"gbl.yaml: unknown GBL parameter 'windw'; did you "
                                             r"mean 'window'"):
        load_config(f)
    f.write_text("window: ten\n")
    with pytest.raises(ParameterError, match="gbl.yaml: GBL parameter window must be like 10"):
        load_config(f)


def test_bad_run_arguments_are_errors(office):
    grid, pgbm, seq = office
    with pytest.raises(ParameterError, match="num_starts"):
        run_gbl(jax.random.key(0), pgbm, seq, num_starts=0, config=CFG)
    with pytest.raises(ParameterError, match="num_starts"):
        run_gbl(jax.random.key(0), pgbm, seq, num_starts=[1, 1], config=CFG)
    with pytest.raises(ParameterError, match="perturbation"):
        run_gbl(jax.random.key(0), pgbm, seq, perturbation=(-1.0, 0.1), config=CFG)
    with pytest.raises(ParameterError, match="PoseGraphMap"):
        run_gbl(jax.random.key(0), grid, seq, config=CFG)
    with pytest.raises(ParameterError, match=r"starts must be a finite \(S, 3\) array"):
        run_gbl(None, pgbm, seq, starts=np.zeros((2, 2)), config=CFG)
    with pytest.raises(ParameterError, match="handoff_cov"):
        run_gmcl_gbl(jax.random.key(0), pgbm, grid, seq, handoff_cov=0.0)


def test_config_file_spells_out_every_default():
    from conftest import ROOT

    path = ROOT / "configs" / "gbl.yaml"
    assert load_config(path) == GBLConfig()
    import yaml

    assert set(yaml.safe_load(path.read_text())) == set(GBLConfig.__dataclass_fields__)


def test_padding_nodes_leave_the_track_alone_and_lengths_share_one_program(office):
    # The tracker pads the node count up to a bucket with inactive nodes: the real nodes'
    # estimates must be those of the unpadded run, and the padding's outputs zeros.
    from ogm2pgbm_jax.gbl import make_batch_tracker, probability_field
    from ogm2pgbm_jax.gbl import run as gbl_run

    grid, pgbm, seq = office
    cfg = dataclasses.replace(CFG, covariance=False)
    arrays, pts, valid, sched = gbl_run._prepare(pgbm, seq, cfg, grid, False)
    track = make_batch_tracker(probability_field(pgbm), cfg)
    starts = jax.numpy.asarray(np.tile(arrays.ground_truth[0], (2, 1)) + [[0, 0, 0], [0.2, -0.1, 0.1]],
                               jax.numpy.float32)
    odom = np.asarray(arrays.odom)
    n = len(sched)
    est, _, info = track(starts, pts[sched], valid[sched], jax.numpy.asarray(odom[sched], jax.numpy.float32))
    npts, nvalid, nodom, active = gbl_run._node_inputs(pts, valid, odom, sched)
    assert npts.shape[0] % gbl_run.NODE_BUCKET == 0 and npts.shape[0] > n
    est_p, _, info_p = track(starts, npts, nvalid, nodom, active=active)
    assert not np.asarray(est_p)[:, n:].any() and not np.asarray(info_p.score)[:, n:].any()
    # How much padding, and what it holds, does not matter: the same bits with 3 padding
    # nodes of other content (the compiled step is the same).
    m = n + 3
    junk = np.r_[sched, np.zeros(3, sched.dtype)]
    est_q, _, info_q = track(starts, pts[junk], valid[junk],
                             jax.numpy.asarray(odom[junk], jax.numpy.float32),
                             active=np.arange(m) < n)
    np.testing.assert_array_equal(np.asarray(est_q)[:, :n], np.asarray(est_p)[:, :n])
    np.testing.assert_array_equal(np.asarray(info_q.score)[:, :n], np.asarray(info_p.score)[:, :n])
    # Against the unpadded program (compiled without the skip branch, so float rounding
    # differs and a near-tie of the correlative search may go the other way): the same track.
    assert np.abs(np.asarray(est_p)[:, :n, :2] - np.asarray(est)[:, :, :2]).max() < 0.05
    np.testing.assert_array_equal(np.asarray(info_p.relocalized)[:, :n], np.asarray(info.relocalized))
    # Two sequences of different lengths (node counts in one bucket), another map object of
    # the same size and other numbers of the same kernel: one compiled program.
    import copy

    from ogm2pgbm_jax.gbl.tracker import track_batch

    gbl_run._CACHE.clear()
    track_batch.clear_cache()
    cut = seq.scan_stamps <= seq.scan_stamps[150]
    short = dataclasses.replace(seq, scan_stamps=seq.scan_stamps[cut], ranges=seq.ranges[cut])
    a = run_gbl(jax.random.key(0), pgbm, seq, num_starts=2, config=cfg, grid=grid)
    b = run_gbl(jax.random.key(0), pgbm, short, num_starts=2, config=cfg, grid=grid)
    assert len(b.stamps) < len(a.stamps)
    assert track_batch._cache_size() == 1
    tuned = dataclasses.replace(cfg, fail_ratio=0.6, sigma_p=0.25, verify_check=1.4)
    c = run_gbl(jax.random.key(0), copy.deepcopy(pgbm), seq, num_starts=2, config=tuned,
                grid=grid)
    assert track_batch._cache_size() == 1
    # ... and the numbers do reach the program (sigma_p scales every scan residual).
    assert not np.array_equal(c.info.cost, a.info.cost)


def test_a_confident_but_wrong_hand_off_is_corrected_by_the_global_check(office):
    # A GMCL that is sure of a pose turned by 90 degrees (beyond the wide start search): with
    # the hand-off check the GBL starts where the scan fits the map, without it the wrong way.
    import types

    from ogm2pgbm_jax.localize import sequence_arrays

    grid, pgbm, seq = office
    gt = np.asarray(sequence_arrays(seq).ground_truth)
    t = len(gt)
    wrong = gt + np.array([0.0, 0.0, np.pi / 2])
    fake = types.SimpleNamespace(poses=wrong[None],
                                 covariances=np.tile(np.eye(3) * 1e-3, (1, t, 1, 1)))
    out = {}
    for check in (0.0, 1.5):
        cfg = dataclasses.replace(CFG, handoff_check=check)
        res = run_gmcl_gbl(jax.random.key(0), pgbm, grid, seq, num_seeds=1, config=cfg,
                           gmcl_result=fake)
        assert res.info.handoff_index[0] == 0
        e, yaw = errors(res)
        out[check] = (e[0, :20], yaw[0, :20])
    assert out[0.0][1].min() > 1.0                                   # trusted: the wrong way
    assert out[1.5][0].max() < 0.3 and out[1.5][1].max() < 0.1       # checked: the truth


def test_gmcl_offers_after_the_hand_off_undo_a_wrong_hand_off_and_not_a_right_one(office):
    # A GMCL that is sure of a pose turned by 90 degrees for the first 8 s and of the truth
    # afterwards, handed off at once and trusted (no hand-off check, no relocalization):
    # without offers the GBL keeps the wrong pose to the end; with them GMCL's true pose is
    # tracked beside it and wins.  Swapped (right first, wrong later), the right track stays.
    import types

    from ogm2pgbm_jax.filters.runner import sequence_arrays

    grid, pgbm, seq = office
    arr = sequence_arrays(seq)
    gt = np.asarray(arr.ground_truth)
    stamps = np.asarray(arr.stamps) - float(arr.stamps[0])
    wrong = gt + np.array([0.0, 0.0, np.pi / 2])
    late = (stamps >= 8.0)[:, None]
    cov = np.tile(np.eye(3) * 1e-3, (1, len(gt), 1, 1))
    wrong_first = types.SimpleNamespace(poses=np.where(late, gt, wrong)[None], covariances=cov)
    right_first = types.SimpleNamespace(poses=np.where(late, wrong, gt)[None], covariances=cov)
    base = dataclasses.replace(CFG, handoff_check=0.0, relocalize=False)
    end = stamps >= 20.0
    out = {}
    for name, fake in (("wrong first", wrong_first), ("right first", right_first)):
        for check in (0.0, 1.3):
            res = run_gmcl_gbl(jax.random.key(0), pgbm, grid, seq, num_seeds=1,
                               config=dataclasses.replace(base, offer_check=check),
                               gmcl_result=fake)
            e, yaw = errors(res)
            out[name, check] = (e[0, end].max(), yaw[0, end].max(),
                                int(res.info.relocalized[0].sum()))
    assert out["wrong first", 0.0][1] > 1.0                      # trusted: wrong to the end
    assert out["wrong first", 1.3][0] < 0.15 and out["wrong first", 1.3][1] < 0.05
    # Counted as relocalizations (here two: the wrong track runs away from GMCL's equally
    # wrong pose, which is offered and wins first, before the true one does).
    assert out["wrong first", 1.3][2] >= 1 and out["wrong first", 0.0][2] == 0
    for check in (0.0, 1.3):                                     # a wrong offer loses
        assert out["right first", check][0] < 0.15 and out["right first", check][1] < 0.05
        assert out["right first", check][2] == 0
