"""Several relocalization hypotheses (``GBLConfig.hypotheses``): the global search's best
separate places, and a kidnapping relocalized through the contest among them.  Apart from
test_gbl_tracker.py so that the two files run on different workers."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ogm2pgbm_jax import se2
from ogm2pgbm_jax.gbl.tracker import GBLConfig, probability_field
from test_gbl_tracker import _kidnapped
from test_gbl_tracker import test_kidnapped_robot_is_detected_and_relocalized as _relocalized


@pytest.fixture(scope="module")
def kidnapped():
    return _kidnapped()


def test_a_kidnapping_is_relocalized_through_the_contest_of_three_places(kidnapped):
    # The same expectations as with one candidate: the truth wins among the places.
    _relocalized(kidnapped, hypotheses=3)


def test_the_global_search_offers_its_best_separate_places(kidnapped):
    # window_search_top: the best place is window_search's, to the bit; the places come
    # best first, each another place (reloc_same_*) than every one before it, and each is
    # the best candidate left once those near the ones before are set aside (checked
    # against the scores of all the refined candidates, in numpy; the two programs compile
    # apart, so the last bits may differ).
    from ogm2pgbm_jax.gbl.config import split_config
    from ogm2pgbm_jax.gbl.matching import build_matching, prepare_maps

    grid, pgbm, truth, n_a, pts, valid, odom = kidnapped
    cfg = GBLConfig()
    kernel, params = split_config(cfg)
    m = build_matching(prepare_maps(probability_field(pgbm), cfg, grid=grid), kernel, params)
    idx = n_a + 2 * np.arange(cfg.window)                      # after the jump, a node each
    ring = (jnp.asarray(pts[idx]), jnp.asarray(valid[idx]), jnp.asarray(odom[idx], jnp.float32))
    poses, scores = jax.jit(m.window_search_top, static_argnums=3)(*ring, 5)
    poses, scores = np.asarray(poses, np.float64), np.asarray(scores)
    best, sbest = jax.jit(m.window_search)(*ring)
    np.testing.assert_array_equal(poses[0], np.asarray(best))
    assert scores[0] == float(sbest)
    cands = np.asarray(jax.jit(m.global_candidates)(ring[0][-1], ring[1][-1]), np.float64)
    ws = np.asarray(jax.vmap(lambda q: m.window_score(q, *ring, True))(jnp.asarray(cands)))
    xy, yaw = cfg.reloc_same_xy, np.radians(cfg.reloc_same_yaw_deg)

    def apart(q, by):       # poses ``cands`` clearly apart from (by ``by``) / near q
        d = se2.between(q, cands)
        return (np.hypot(d[:, 0], d[:, 1]) > xy + by) | (np.abs(d[:, 2]) > yaw + by)

    clear, maybe = np.ones(len(cands), bool), np.ones(len(cands), bool)
    for i, (q, sq) in enumerate(zip(poses, scores)):
        d = se2.between(poses[:i], q)
        assert np.all((np.hypot(d[:, 0], d[:, 1]) > xy - 1e-4) | (np.abs(d[:, 2]) > yaw - 1e-4))
        # Within 1e-4 of the separation both answers are right (float32 in the kernel).
        assert clear.any() and ws[clear].max() <= sq * (1 + 1e-5)
        assert sq <= ws[maybe].max() * (1 + 1e-5)
        clear &= apart(q, 1e-4)
        maybe &= apart(q, -1e-4)
    assert np.all(np.diff(scores) <= 0)
    # The truth after the jump is the best place.
    assert np.hypot(*(poses[0, :2] - truth[idx[-1], :2])) < 0.3
