"""Plain numpy port of the odometry motion models of ROS amcl / nav2_amcl.

Float64, written from the algorithms' description (amcl_odom.cpp in ROS 1, and
differential_motion_model.cpp / omni_motion_model.cpp in nav2), independently of the JAX
code: scalar bookkeeping per update, then one vectorised draw for all samples.  The random
numbers are numpy's, so results agree with the JAX models only in distribution.
"""

from __future__ import annotations

import math

import numpy as np


def normalize(z: float) -> float:
    """amcl's normalize(): atan2(sin z, cos z)."""
    return math.atan2(math.sin(z), math.cos(z))


def angle_diff(a, b):
    """amcl's angle_diff(a, b): the signed smallest difference a - b (vectorised)."""
    a = np.arctan2(np.sin(a), np.cos(a))
    b = np.arctan2(np.sin(b), np.cos(b))
    d1 = a - b
    d2 = 2 * np.pi - np.abs(d1)
    d2 = np.where(d1 > 0, -d2, d2)
    return np.where(np.abs(d1) < np.abs(d2), d1, d2)


def odom_delta(odom_prev, odom_now):
    """The delta nav2's laser callback hands to the motion model."""
    return np.array([odom_now[0] - odom_prev[0], odom_now[1] - odom_prev[1],
                     float(angle_diff(odom_now[2], odom_prev[2]))])


def diff_model(rng, samples, odom_prev, odom_now, alphas, corrected=True):
    """Differential drive (nav2 DifferentialMotionModel = ROS 1 diff-corrected; legacy diff
    with ``corrected=False``)."""
    a1, a2, a3, a4, _ = alphas
    d = odom_delta(odom_prev, odom_now)
    trans = math.hypot(d[0], d[1])
    rot1 = 0.0 if trans < 0.01 else float(angle_diff(math.atan2(d[1], d[0]), odom_prev[2]))
    rot2 = float(angle_diff(d[2], rot1))
    n1 = min(abs(float(angle_diff(rot1, 0.0))), abs(float(angle_diff(rot1, math.pi))))
    n2 = min(abs(float(angle_diff(rot2, 0.0))), abs(float(angle_diff(rot2, math.pi))))
    v_rot1 = a1 * n1 ** 2 + a2 * trans ** 2
    v_trans = a3 * trans ** 2 + a4 * n1 ** 2 + a4 * n2 ** 2
    v_rot2 = a1 * n2 ** 2 + a2 * trans ** 2
    sd = (math.sqrt if corrected else (lambda v: v))
    n = len(samples)
    rot1_hat = angle_diff(rot1, rng.normal(0.0, 1.0, n) * sd(v_rot1))
    trans_hat = trans - rng.normal(0.0, 1.0, n) * sd(v_trans)
    rot2_hat = angle_diff(rot2, rng.normal(0.0, 1.0, n) * sd(v_rot2))
    out = np.array(samples, dtype=np.float64, copy=True)
    out[:, 0] += trans_hat * np.cos(samples[:, 2] + rot1_hat)
    out[:, 1] += trans_hat * np.sin(samples[:, 2] + rot1_hat)
    out[:, 2] += rot1_hat + rot2_hat
    return out


def omni_model(rng, samples, odom_prev, odom_now, alphas, corrected=True):
    """Holonomic drive (nav2 OmniMotionModel = ROS 1 omni-corrected; legacy omni with
    ``corrected=False``, whose standard deviations are the unrooted, differently weighted
    terms)."""
    a1, a2, a3, a4, a5 = alphas
    d = odom_delta(odom_prev, odom_now)
    trans = math.hypot(d[0], d[1])
    rot = d[2]
    if corrected:
        sd_t = math.sqrt(a3 * trans ** 2 + a4 * rot ** 2)
        sd_r = math.sqrt(a1 * rot ** 2 + a2 * trans ** 2)
        sd_s = math.sqrt(a4 * rot ** 2 + a5 * trans ** 2)
    else:
        sd_t = a3 * trans ** 2 + a1 * rot ** 2
        sd_r = a4 * rot ** 2 + a2 * trans ** 2
        sd_s = a1 * rot ** 2 + a5 * trans ** 2
    n = len(samples)
    bearing = float(angle_diff(math.atan2(d[1], d[0]), odom_prev[2])) + samples[:, 2]
    cb, sb = np.cos(bearing), np.sin(bearing)
    t_hat = trans + rng.normal(0.0, 1.0, n) * sd_t
    r_hat = rot + rng.normal(0.0, 1.0, n) * sd_r
    s_hat = rng.normal(0.0, 1.0, n) * sd_s
    out = np.array(samples, dtype=np.float64, copy=True)
    out[:, 0] += t_hat * cb + s_hat * sb
    out[:, 1] += t_hat * sb - s_hat * cb
    out[:, 2] += r_hat
    return out


def sample(model: str, rng, samples, odom_prev, odom_now, alphas):
    """Dispatch on the ROS 1 model names (diff, omni, diff-corrected, omni-corrected)."""
    corrected = model.endswith("-corrected")
    fn = diff_model if model.startswith("diff") else omni_model
    return fn(rng, np.asarray(samples, np.float64), np.asarray(odom_prev, np.float64),
              np.asarray(odom_now, np.float64), alphas, corrected)
