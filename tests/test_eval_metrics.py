"""evo's APE / RPE conventions: association, alignment, relative errors; equality with evo
itself (an optional test oracle, GPL-3.0, never imported by the package) on the same TUM files."""

import math

import numpy as np
import pytest

from ogm2pgbm_jax.errors import ParameterError
from ogm2pgbm_jax.eval import (align_poses, ape, associate, distance_pairs, rpe, stats,
                               umeyama_se2)
from ogm2pgbm_jax.sim.sequence import format_tum, read_tum


def _walk(n, seed, noise=0.05):
    rng = np.random.default_rng(seed)
    yaw = np.cumsum(rng.normal(0, 0.1, n))
    step = rng.uniform(0.02, 0.06, n)
    xy = np.cumsum(np.stack([step * np.cos(yaw), step * np.sin(yaw)], -1), 0)
    ref = np.c_[xy, (yaw + np.pi) % (2 * np.pi) - np.pi]
    est = ref + rng.normal(0, noise, ref.shape) * [1, 1, 0.3]
    est[:, 2] = (est[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return ref, est


def _brute_associate(a, b, max_diff):
    """evo's loop, written out: every stamp of the shorter list -> argmin of the longer."""
    swap = len(b) > len(a)
    s, l = (a, b) if swap else (b, a)
    i_s, i_l = [], []
    for i, t in enumerate(s):
        d = np.abs(l - t)
        j = int(np.argmin(d))
        if d[j] <= max_diff:
            i_s.append(i)
            i_l.append(j)
    return (i_s, i_l) if swap else (i_l, i_s)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_associate_matches_the_brute_force_rule(seed):
    rng = np.random.default_rng(seed)
    a = np.sort(rng.uniform(0, 10, 200))
    b = np.sort(np.r_[a[::3] + rng.normal(0, 0.004, len(a[::3])), rng.uniform(0, 10, 40)])
    b = np.unique(b)
    for md in (0.0, 0.003, 0.01, 0.1):
        try:
            got = associate(a, b, md)
        except ParameterError:
            assert not _brute_associate(a, b, md)[0]
            continue
        want = _brute_associate(a, b, md)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
    # Ties go to the first (smaller) index as np.argmin does.
    assert [x.tolist() for x in associate([0.0, 1.0, 2.0], [0.5], 0.6)] == [[0], [0]]


def test_associate_bad_input():
    with pytest.raises(ParameterError, match="no matching stamps"):
        associate([0.0, 1.0], [5.0, 6.0], 0.01)
    with pytest.raises(ParameterError, match="max_diff"):
        associate([0.0], [0.0], -1)


def test_umeyama_recovers_a_known_transform():
    ref, _ = _walk(300, 3)
    x, y, yaw, s = 1.5, -2.0, 0.7, 1.3
    c, si = math.cos(yaw), math.sin(yaw)
    moved = np.c_[s * (c * ref[:, 0] - si * ref[:, 1]) + x, s * (si * ref[:, 0] + c * ref[:, 1]) + y]
    got = umeyama_se2(ref[:, :2], moved, with_scale=True)
    np.testing.assert_allclose(got, (x, y, yaw, s), atol=1e-9)
    # Aligning an estimate that is the reference moved rigidly gives it back.
    est = np.c_[moved / s - [x / s, y / s], ref[:, 2] + yaw]
    back = align_poses(est, ref)
    np.testing.assert_allclose(back[:, :2], ref[:, :2], atol=1e-9)
    with pytest.raises(ParameterError):
        umeyama_se2(ref[:1, :2], ref[:1, :2])


def test_rpe_of_a_rigidly_moved_copy_is_zero_and_of_a_drift_is_the_drift():
    ref, _ = _walk(400, 4)
    moved = np.c_[ref[:, 0] * 0.6 - ref[:, 1] * 0.8 + 2, ref[:, 0] * 0.8 + ref[:, 1] * 0.6,
                  ref[:, 2] + math.atan2(0.8, 0.6)]
    r = rpe(ref, moved, delta=1.0, pairs_from="reference")
    assert r["trans_m"]["max"] < 1e-12 and r["rot_deg"]["max"] < 1e-9
    # Constant heading drift of k rad per pose: each segment's rotation error = k (j - i).
    k = 1e-3
    drift = ref.copy()
    drift[:, 2] = ref[:, 2] + k * np.arange(len(ref))
    pairs = distance_pairs(ref, 1.0)
    r = rpe(ref, drift, delta=1.0, pairs_from="reference")
    np.testing.assert_allclose(r["rot_deg"]["mean"],
                               np.degrees(k * (pairs[:, 1] - pairs[:, 0])).mean(), rtol=1e-9)
    with pytest.raises(ParameterError):
        rpe(ref, drift, delta=0.0)


def test_distance_pairs_cut_every_delta_metres():
    p = np.c_[np.arange(11) * 0.5, np.zeros(11), np.zeros(11)]  # 0.5 m steps
    np.testing.assert_array_equal(distance_pairs(p, 1.0), [[0, 2], [2, 4], [4, 6], [6, 8], [8, 10]])
    # A last stretch shorter than delta makes no pair; a path shorter than delta none at all.
    np.testing.assert_array_equal(distance_pairs(p[:10], 1.0), [[0, 2], [2, 4], [4, 6], [6, 8]])
    assert distance_pairs(p[:2], 1.0).shape == (0, 2)


# --------------------------------------------------------------------------------------
# evo as the oracle
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tum_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("tum")
    ref, est = _walk(500, 7, noise=0.08)
    t_ref = np.arange(len(ref)) * 0.025 + 1700000000.0
    # The estimate at slightly other stamps, some missing, some outside max_diff.
    t_est = t_ref + np.random.default_rng(8).uniform(-0.004, 0.004, len(t_ref))
    keep = np.ones(len(t_ref), bool)
    keep[100:130] = False
    t_est[200:210] += 0.02
    order = np.argsort(t_est[keep])
    (d / "ref.tum").write_text(format_tum(t_ref, ref))
    (d / "est.tum").write_text(format_tum(t_est[keep][order], est[keep][order]))
    return d / "ref.tum", d / "est.tum"


@pytest.mark.parametrize("align", [False, True])
def test_ape_equals_evo_ape(tum_files, align):
    pytest.importorskip("evo")
    from evo.core import metrics, sync
    from evo.tools import file_interface

    ref_path, est_path = tum_files
    want = {}
    for name, rel in (("trans_m", metrics.PoseRelation.translation_part),
                      ("rot_deg", metrics.PoseRelation.rotation_angle_deg)):
        traj_ref = file_interface.read_tum_trajectory_file(str(ref_path))
        traj_est = file_interface.read_tum_trajectory_file(str(est_path))
        traj_ref, traj_est = sync.associate_trajectories(traj_ref, traj_est, max_diff=0.01)
        if align:
            traj_est.align(traj_ref, correct_scale=False)
        m = metrics.APE(rel)
        m.process_data((traj_ref, traj_est))
        want[name] = m.get_all_statistics()
    t_ref, ref = read_tum(ref_path)
    t_est, est = read_tum(est_path)
    got = ape(t_ref, ref, t_est, est, max_diff=0.01, align=align)
    assert got["pairs"] == len(traj_ref.timestamps)
    for name in ("trans_m", "rot_deg"):
        for stat in ("rmse", "mean", "median", "std", "min", "max"):
            assert abs(got[name][stat] - want[name][stat]) <= 1e-6, (name, stat)


def test_rpe_equals_evo_rpe(tum_files):
    pytest.importorskip("evo")
    from evo.core import metrics, sync
    from evo.tools import file_interface

    ref_path, est_path = tum_files
    t_ref, ref = read_tum(ref_path)
    t_est, est = read_tum(est_path)
    i_ref, i_est = associate(t_ref, t_est, 0.01)
    got = rpe(ref[i_ref], est[i_est], delta=1.0)
    for name, rel in (("trans_m", metrics.PoseRelation.translation_part),
                      ("rot_deg", metrics.PoseRelation.rotation_angle_deg)):
        traj_ref = file_interface.read_tum_trajectory_file(str(ref_path))
        traj_est = file_interface.read_tum_trajectory_file(str(est_path))
        traj_ref, traj_est = sync.associate_trajectories(traj_ref, traj_est, max_diff=0.01)
        m = metrics.RPE(rel, delta=1.0, delta_unit=metrics.Unit.meters, all_pairs=False)
        m.process_data((traj_ref, traj_est))
        want = m.get_all_statistics()
        for stat in ("rmse", "mean", "median", "max"):
            assert abs(got[name][stat] - want[stat]) <= 1e-6, (name, stat)


def test_stats_of_a_known_vector():
    s = stats([3.0, 4.0])
    assert s["rmse"] == pytest.approx(math.sqrt(12.5)) and s["median"] == 3.5 and s["sse"] == 25
