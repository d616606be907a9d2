"""How the GBL chooses a node's points from the beams (``scan_points``, ``surface_sampling``):
evenly spaced beams, or evenly along the surface the scan sees, against a plain loop and an
analytic scene."""

from __future__ import annotations

import numpy as np
import pytest

from ogm2pgbm_jax.errors import ParameterError
from ogm2pgbm_jax.gbl import GBLConfig
from ogm2pgbm_jax.gbl.residuals import SURFACE_GAP, scan_points

ANGLES = np.radians(np.linspace(-135.0, 135.0, 1081))


def _loop(ranges, angles, rmin, rmax, n, surface):
    # One scan at a time: the valid hits, their positions along the scan (a blend of the
    # valid-beam count and the surface length, jumps capped), the first hit at or past each
    # of n evenly spaced positions, each hit once.
    out = []
    for r in ranges:
        ok = np.flatnonzero(np.isfinite(r) & (r >= rmin) & (r < rmax))
        if len(ok) == 0:
            out.append(np.zeros((0, 2)))
            continue
        x, y = r[ok] * np.cos(angles[ok]), r[ok] * np.sin(angles[ok])
        s = np.r_[0.0, np.cumsum(np.minimum(np.hypot(np.diff(x), np.diff(y)), SURFACE_GAP))]
        pos = surface * s / max(s[-1], 1e-12) + (1 - surface) * np.arange(len(ok)) / max(len(ok) - 1, 1)
        picked = []
        for target in np.linspace(0.0, 1.0 - 1e-9, n):
            k = min(int(np.searchsorted(pos, target)), len(ok) - 1)
            if not picked or picked[-1] != k:
                picked.append(k)
        out.append(np.c_[x[picked], y[picked]])
    return out


def _scene():
    # A line of debris 1 m ahead (beams within +-20 deg) in front of a wall 8 m away.
    d = np.where(np.abs(ANGLES) < np.radians(20), 1.0 / np.cos(ANGLES), 8.0)
    return np.where(np.abs(ANGLES) < np.radians(100), d, np.inf)[None]


@pytest.mark.parametrize("surface", [1.0, 0.5])
def test_surface_sampling_equals_a_plain_loop(surface):
    rng = np.random.default_rng(5)
    ranges = rng.uniform(0.05, 12.0, (40, len(ANGLES)))
    ranges[rng.random(ranges.shape) < 0.2] = np.nan
    ranges[3] = np.inf                       # a scan with no hit
    ranges[4, 100:] = np.nan                  # fewer hits than points
    ranges = np.r_[ranges, _scene()]
    pts, valid = scan_points(ranges, ANGLES, 0.06, 10.0, 360, surface)
    assert pts.shape == (len(ranges), 360, 2) and valid.shape == (len(ranges), 360)
    assert not valid[3].any() and valid[4].sum() < 100
    for p, v, ref in zip(pts, valid, _loop(ranges, ANGLES, 0.06, 10.0, 360, surface)):
        np.testing.assert_allclose(p[v], ref, rtol=1e-6, atol=1e-5)
        assert not p[~v].any()


def test_surface_sampling_gives_every_metre_of_surface_the_same_points():
    # Beams by index: the 2 * 1 * tan(20 deg) = 0.73 m of debris get 40 / 200 of the points,
    # far more per metre than the 8 m wall.  Along the surface both get the same per metre.
    ranges = _scene()
    near_len = 2 * np.tan(np.radians(20))
    for surface, near_share in ((0.0, 40 / 200), (1.0, None)):
        pts, valid = scan_points(ranges, ANGLES, 0.06, 10.0, 300, surface)
        p = pts[0][valid[0]]
        near = np.hypot(p[:, 0], p[:, 1]) < 2.0
        if near_share is not None:
            assert abs(near.mean() - near_share) < 0.01
            continue
        far_len = 8.0 * np.radians(160)                     # the wall's two arcs
        gaps = 2 * SURFACE_GAP                              # the two jumps debris <-> wall
        per_m = 300 / (near_len + far_len + gaps)           # (positions in a gap fall on
        assert abs(near.sum() - per_m * near_len) <= 2      # the hit after it: one point)
        assert abs((~near).sum() - per_m * far_len) <= 2


def test_bad_surface_sampling_is_refused():
    with pytest.raises(ParameterError, match="surface_sampling must be within"):
        GBLConfig(surface_sampling=1.5)
    with pytest.raises(ParameterError, match="surface must be within"):
        scan_points(_scene(), ANGLES, 0.06, 10.0, 10, -0.1)
