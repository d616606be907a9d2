"""Plain numpy port of nav2_amcl's laser models (laser/likelihood_field_model.cpp,
beam_model.cpp, likelihood_field_model_prob.cpp and the beam subsampling they share).

Float64, one particle at a time, written from the algorithms' description and
independently of the JAX code.  Two things are supplied by the caller instead of nav2's
map code, so that a comparison tests the models and not the map conventions:

* ``dist_at(x, y) -> (d, on_map)``: the obstacle distance at a world point (nav2 reads
  ``map->cells[...].occ_dist``, off-map points count as ``max_occ_dist``);
* ``map_range(pose, bearing, range_max)`` for the beam model (nav2: ``map_calc_range``).

The scan is nav2's ``LaserData``: ranges and bearings of every beam, ``range_max``.
Readings the project ignores (NaN, inf, at or below ``range_min``) are marked NaN by
:func:`laser_data`, which the likelihood models skip as nav2 does; the beam model here skips
NaN too (nav2 would be poisoned by it).
"""

from __future__ import annotations

import math

import numpy as np


def subsample_step(range_count: int, max_beams: int) -> int:
    step = (range_count - 1) // (max_beams - 1)  # C integer division of two ints
    return max(step, 1)


def laser_data(ranges, angles, range_min, range_max):
    """nav2's scan conversion, with the project's rule for unusable readings (-> NaN)."""
    r = np.array(ranges, dtype=np.float64)
    bad = ~np.isfinite(r) | (r <= range_min)
    r[bad] = np.nan
    r = np.where(r > range_max, range_max, r)  # beyond the limit: a max-range reading
    return r, np.asarray(angles, np.float64), float(range_max)


def laser_pose_in_map(sample, laser_pose):
    """pf_vector_coord_add(laser_pose, sample): the laser pose in the map frame."""
    x, y, t = sample
    lx, ly, lt = laser_pose
    return (x + lx * math.cos(t) - ly * math.sin(t), y + lx * math.sin(t) + ly * math.cos(t),
            t + lt)


def likelihood_field(samples, laser_pose, ranges, bearings, range_max, max_beams, dist_at,
                     z_hit, z_rand, sigma_hit, max_occ_dist):
    """Weight factor ``1 + sum pz^3`` of each sample (N,)."""
    out = np.empty(len(samples))
    denom = 2 * sigma_hit * sigma_hit
    step = subsample_step(len(ranges), max_beams)
    for j, s in enumerate(samples):
        px, py, pt = laser_pose_in_map(s, laser_pose)
        p = 1.0
        for i in range(0, len(ranges), step):
            r = ranges[i]
            if r >= range_max or r != r:
                continue
            hx = px + r * math.cos(pt + bearings[i])
            hy = py + r * math.sin(pt + bearings[i])
            d, on_map = dist_at(hx, hy)
            z = min(d, max_occ_dist) if on_map else max_occ_dist
            pz = z_hit * math.exp(-(z * z) / denom) + z_rand / range_max
            p += pz * pz * pz
        out[j] = p
    return out


def likelihood_field_prob(samples, laser_pose, ranges, bearings, range_max, max_beams, dist_at,
                          z_hit, z_rand, sigma_hit, max_occ_dist, do_beamskip=False,
                          beam_skip_distance=0.5, beam_skip_threshold=0.3,
                          beam_skip_error_threshold=0.9):
    """Weight factor ``prod pz`` of each sample (N,), with nav2's beam skipping (except
    that only readable beams are counted and used, see the module docstring)."""
    denom = 2 * sigma_hit * sigma_hit
    step = subsample_step(len(ranges), max_beams)
    beams = [i for i in range(0, len(ranges), step) if not (ranges[i] >= range_max or ranges[i] != ranges[i])]
    pz_all = np.zeros((len(samples), len(beams)))
    near_count = np.zeros(len(beams))
    for j, s in enumerate(samples):
        px, py, pt = laser_pose_in_map(s, laser_pose)
        for b, i in enumerate(beams):
            r = ranges[i]
            hx = px + r * math.cos(pt + bearings[i])
            hy = py + r * math.sin(pt + bearings[i])
            d, on_map = dist_at(hx, hy)
            if not on_map:
                pz = z_hit * math.exp(-(max_occ_dist ** 2) / denom)
            else:
                z = min(d, max_occ_dist)
                if z < beam_skip_distance:
                    near_count[b] += 1
                pz = z_hit * math.exp(-(z * z) / denom)
            pz_all[j, b] = pz + z_rand / range_max
    use = np.ones(len(beams), bool)
    if do_beamskip and len(beams):
        keep = near_count / len(samples) > beam_skip_threshold
        skipped = len(beams) - keep.sum()
        if not skipped >= len(beams) * beam_skip_error_threshold:
            use = keep
    return np.exp(np.log(pz_all[:, use]).sum(axis=1))


def beam_model(samples, laser_pose, ranges, bearings, range_max, max_beams, map_range,
               z_hit, z_short, z_max, z_rand, sigma_hit, lambda_short):
    """Weight factor ``1 + sum pz^3`` of each sample (N,)."""
    out = np.empty(len(samples))
    step = subsample_step(len(ranges), max_beams)
    for j, s in enumerate(samples):
        pose = laser_pose_in_map(s, laser_pose)
        p = 1.0
        for i in range(0, len(ranges), step):
            r = ranges[i]
            if r != r:
                continue
            expected = map_range(pose, bearings[i], range_max)
            z = r - expected
            pz = z_hit * math.exp(-(z * z) / (2 * sigma_hit * sigma_hit))
            if z < 0:
                pz += z_short * lambda_short * math.exp(-lambda_short * r)
            if r == range_max:
                pz += z_max
            if r < range_max:
                pz += z_rand / range_max
            p += pz * pz * pz
        out[j] = p
    return out


def likelihood_field_vectorized(samples, laser_pose, ranges, bearings, range_max, max_beams,
                                dist, origin, resolution, z_hit, z_rand, sigma_hit, max_occ_dist):
    """The same model as :func:`likelihood_field`, vectorised over samples and beams with
    numpy (the benchmark's reference): ``dist`` is the (H, W) distance field of a map with
    ``origin`` / ``resolution`` (map_server convention, floor to the cell)."""
    step = subsample_step(len(ranges), max_beams)
    idx = np.arange(0, len(ranges), step)
    r, b = np.asarray(ranges)[idx], np.asarray(bearings)[idx]
    use = ~(r >= range_max) & ~np.isnan(r)
    r, b = r[use], b[use]
    s = np.asarray(samples, np.float64)
    c, sn = np.cos(s[:, 2]), np.sin(s[:, 2])
    px = s[:, 0] + laser_pose[0] * c - laser_pose[1] * sn
    py = s[:, 1] + laser_pose[0] * sn + laser_pose[1] * c
    pt = s[:, 2] + laser_pose[2]
    hx = px[:, None] + r[None] * np.cos(pt[:, None] + b[None])
    hy = py[:, None] + r[None] * np.sin(pt[:, None] + b[None])
    ox, oy, oyaw = origin
    co, so = math.cos(oyaw), math.sin(oyaw)
    u = (co * (hx - ox) + so * (hy - oy)) / resolution
    v = (-so * (hx - ox) + co * (hy - oy)) / resolution
    col, row = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
    h, w = dist.shape
    on = (row >= 0) & (row < h) & (col >= 0) & (col < w)
    z = np.where(on, dist[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)], max_occ_dist)
    z = np.minimum(z, max_occ_dist)
    pz = z_hit * np.exp(-(z * z) / (2 * sigma_hit * sigma_hit)) + z_rand / range_max
    return 1.0 + np.sum(pz ** 3, axis=1)
