"""Odometry synthesized from known poses: the simulator's wheel odometry and IMU
(:func:`synthesize_odometry`), and the per-scan odometry of logs without usable odometry
(:func:`with_synthetic_odometry`).

Simulated wheel odometry (50 Hz, :class:`OdometryNoise`): the true base-frame motion
between two odometry stamps is corrupted as in nav2's omni motion model, ``sigma_trans = sqrt(alpha3 trans^2 + alpha1 rot^2)``,
``sigma_rot = sqrt(alpha4 rot^2 + alpha2 trans^2)``, ``sigma_strafe = sqrt(alpha1 rot^2 +
alpha5 trans^2)`` (standard deviations per 20 ms step), plus slow drift: a wheel-scale error
``1 + N(0, scale_std)`` on the translation and a yaw-rate bias ``N(0, yaw_bias_std)`` rad/s
that wanders as a random walk of ``yaw_bias_walk`` rad/s/sqrt(s); then integrated from the
identity.  IMU (``imu_rate`` Hz): the mean yaw rate over each IMU period plus a gyro bias
``N(0, imu_bias_std)`` and white noise ``imu_noise_std``.

Logs: the corrected CARMEN logs carry SLAM-corrected poses and odometry that has been corrected as
well (it stays within centimetres of the reference), so a localization experiment on them
takes the *relative* motion of the reference poses and adds its own noise.  The model is the
odometry motion model of Thrun, Burgard & Fox, *Probabilistic Robotics* (2005), table 5.6,
the one AMCL's ``diff`` model inverts: each step between two scans is a first rotation
``rot1``, a translation ``trans`` and a second rotation ``rot2``, each disturbed by zero-mean
Gaussian noise of standard deviation

* ``rot1, rot2``: ``sqrt(alpha1 rot^2 + alpha2 trans^2)``,
* ``trans``: ``sqrt(alpha3 trans^2 + alpha4 (rot1^2 + rot2^2))``

(variances in rad^2 and m^2; the ``alpha`` are AMCL's ``alpha1..alpha4``).  The defaults
(:class:`StepNoise`) give standard deviations of 5 % of the translation, 5 % of each
rotation, 0.032 rad (1.8 deg) per metre driven on each of the two rotations and 1 cm per
radian turned on the translation: the wheel odometry of a research robot of the logs' era
(a Pioneer drifts a few percent and a few degrees per metre).  A step shorter
than 1 cm takes its heading from the pose instead of the motion (as AMCL does), so standing
still turns nothing into a rotation.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from .. import se2
from ..errors import ParameterError
from ._checks import positive_fields as _positive_fields
from .sequence import Sequence

#: Stream of the seed sequence drawing the noise, apart from the simulator's streams.
_STREAM = 0x0D0


@dataclass(frozen=True)
class StepNoise:
    """Noise of the odometry motion model (module docstring); all zero = perfect odometry."""

    alpha1: float = 0.0025  # rad^2 / rad^2: rotation noise from rotation (5 % std)
    alpha2: float = 0.001   # rad^2 / m^2: rotation noise from translation (0.032 rad per m)
    alpha3: float = 0.0025  # m^2 / m^2: translation noise from translation (5 % std)
    alpha4: float = 0.0001  # m^2 / rad^2: translation noise from rotation (1 cm per rad)
    # Wheel slip / a late odometry sample: with this probability a step's heading is off by a
    # further N(0, slip_yaw_deg) and its translation by N(0, slip_trans) (0: never).
    slip_probability: float = 0.0
    slip_yaw_deg: float = 10.0
    slip_trans: float = 0.1

    def __post_init__(self) -> None:
        _positive_fields(self, "odometry noise", allow_zero=tuple(f.name for f in fields(self)))
        if self.slip_probability > 1:
            raise ParameterError(f"odometry noise slip_probability must lie in [0, 1], got "
                                 f"{self.slip_probability!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def noisy_steps(poses: np.ndarray, noise: StepNoise, seed: int) -> np.ndarray:
    """(N, 3) odometry poses (starting at the identity) whose steps are those of ``poses``
    disturbed by the motion model (module docstring), drawn from ``seed``."""
    poses = np.asarray(poses, np.float64).reshape(-1, 3)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError(f"seed must be an integer >= 0, got {seed!r}")
    n = len(poses)
    out = np.zeros((n, 3))
    if n < 2:
        return out
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _STREAM]))
    d = np.asarray(se2.between(poses[:-1], poses[1:]))          # in the previous base frame
    trans = np.hypot(d[:, 0], d[:, 1])
    rot1 = np.where(trans < 0.01, 0.0, np.arctan2(d[:, 1], d[:, 0]))
    # Backwards motion: a heading behind the robot is driven in reverse, not turned to.
    back = np.abs(rot1) > math.pi / 2
    rot1 = np.where(back, se2.wrap_angle(rot1 + math.pi), rot1)
    trans = np.where(back, -trans, trans)
    rot2 = se2.wrap_angle(d[:, 2] - rot1)
    z = rng.standard_normal((len(d), 3))
    a1, a2, a3, a4 = noise.alpha1, noise.alpha2, noise.alpha3, noise.alpha4
    r1 = rot1 + np.sqrt(a1 * rot1 ** 2 + a2 * trans ** 2) * z[:, 0]
    tr = trans + np.sqrt(a3 * trans ** 2 + a4 * (rot1 ** 2 + rot2 ** 2)) * z[:, 1]
    r2 = rot2 + np.sqrt(a1 * rot2 ** 2 + a2 * trans ** 2) * z[:, 2]
    if noise.slip_probability > 0:
        slip = rng.random(len(d)) < noise.slip_probability
        zs = rng.standard_normal((len(d), 2))
        r2 = r2 + np.where(slip, math.radians(noise.slip_yaw_deg) * zs[:, 0], 0.0)
        tr = tr + np.where(slip, noise.slip_trans * zs[:, 1], 0.0)
    step = np.stack([tr * np.cos(r1), tr * np.sin(r1), se2.wrap_angle(r1 + r2)], -1)
    for k in range(1, n):
        out[k] = np.asarray(se2.compose(out[k - 1], step[k - 1]))
    out[:, 2] = se2.wrap_angle(out[:, 2])
    return out


def with_synthetic_odometry(sequence: Sequence, noise: StepNoise | None = None,
                            seed: int = 0) -> Sequence:
    """``sequence`` with its odometry replaced: one odometry pose per scan, from the steps
    of the reference poses (the ground truth at the scan stamps) with the motion model's
    noise (module docstring).  The metadata records the model, its numbers and the seed."""
    if not sequence.has_groundtruth:
        raise ParameterError(f"sequence {sequence.name!r} has no reference poses to synthesize "
                             "odometry from")
    noise = noise or StepNoise()
    odom = noisy_steps(sequence.scan_groundtruth(), noise, seed)
    meta = dict(sequence.metadata)
    meta["odometry"] = {"synthesized": "Thrun et al. odometry motion model (AMCL diff) on the "
                                       "reference poses' steps between scans",
                        "seed": int(seed), **noise.to_dict()}
    return sequence.replace(odom_stamps=sequence.scan_stamps, odom_poses=odom, metadata=meta)


_NOISE_STREAM = 0x0D


@dataclass(frozen=True)
class OdometryNoise:
    """The simulator's wheel odometry and IMU noise (module docstring); all zero = perfect
    sensors."""

    rate: float = 50.0
    alpha1: float = 0.005
    alpha2: float = 0.0005
    alpha3: float = 0.005
    alpha4: float = 0.005
    alpha5: float = 0.002
    scale_std: float = 0.01
    yaw_bias_std: float = 0.001
    yaw_bias_walk: float = 0.0002
    imu_rate: float = 100.0
    imu_bias_std: float = 0.0005
    imu_noise_std: float = 0.005

    def __post_init__(self) -> None:
        _positive_fields(self, "odometry", allow_zero=tuple(
            f.name for f in fields(self) if f.name not in ("rate", "imu_rate")))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def synthesize_odometry(motion: Any, noise: OdometryNoise, seed: int, rate: float
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Odometry ``(stamps, T_odom_base poses)`` and IMU ``(stamps, yaw rates)`` of a run
    (a :class:`~.motion.Motion`: ground truth at the simulation ``rate``).

    The odometry and IMU rates must divide the simulation ``rate``.
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _NOISE_STREAM]))
    step = rate / noise.rate
    istep = rate / noise.imu_rate
    if abs(step - round(step)) > 1e-9 or abs(istep - round(istep)) > 1e-9:
        raise ParameterError(f"odometry rate {noise.rate:g} Hz and IMU rate {noise.imu_rate:g}"
                             f" Hz must divide the simulation rate {rate:g} Hz")
    step, istep = int(round(step)), int(round(istep))
    gt = motion.poses
    n_odom = (len(gt) + step - 1) // step
    idx = np.arange(n_odom) * step
    stamps = np.arange(n_odom) / noise.rate   # k / rate, correctly rounded
    dt = 1.0 / noise.rate
    delta = np.asarray(se2.between(gt[idx[:-1]], gt[idx[1:]]))
    trans = np.hypot(delta[:, 0], delta[:, 1])
    rot = np.abs(delta[:, 2])
    a1, a2, a3, a4, a5 = noise.alpha1, noise.alpha2, noise.alpha3, noise.alpha4, noise.alpha5
    sd_trans = np.sqrt(a3 * trans ** 2 + a1 * rot ** 2)
    sd_rot = np.sqrt(a4 * rot ** 2 + a2 * trans ** 2)
    sd_strafe = np.sqrt(a1 * rot ** 2 + a5 * trans ** 2)
    z = rng.standard_normal((len(delta), 3))
    scale = 1.0 + noise.scale_std * rng.standard_normal()
    bias = noise.yaw_bias_std * rng.standard_normal() + np.cumsum(
        noise.yaw_bias_walk * math.sqrt(dt) * rng.standard_normal(len(delta)))
    heading = np.arctan2(delta[:, 1], delta[:, 0])
    t_hat = scale * trans + sd_trans * z[:, 0]
    strafe = sd_strafe * z[:, 1]
    dx = t_hat * np.cos(heading) - strafe * np.sin(heading)
    dy = t_hat * np.sin(heading) + strafe * np.cos(heading)
    dth = delta[:, 2] + sd_rot * z[:, 2] + bias * dt
    # Integration from the identity: yaw_{k+1} = yaw_k + dth_k, p_{k+1} = p_k + R(yaw_k) d_k.
    yaw = np.concatenate([[0.0], np.cumsum(dth)])
    c, s_ = np.cos(yaw[:-1]), np.sin(yaw[:-1])
    poses = np.zeros((n_odom, 3))
    poses[1:, 0] = np.cumsum(c * dx - s_ * dy)
    poses[1:, 1] = np.cumsum(s_ * dx + c * dy)
    poses[:, 2] = se2.wrap_angle(yaw)
    # IMU: mean yaw rate over each period ending at the sample (0 at the first).
    n_imu = (len(gt) + istep - 1) // istep
    iidx = np.arange(n_imu) * istep
    imu_stamps = np.arange(n_imu) / noise.imu_rate
    dyaw = se2.wrap_angle(np.diff(gt[iidx, 2]))
    true_rate = np.concatenate([[0.0], dyaw * noise.imu_rate])
    gyro_bias = noise.imu_bias_std * rng.standard_normal()
    imu = true_rate + gyro_bias + noise.imu_noise_std * rng.standard_normal(n_imu)
    return stamps, poses, imu_stamps, imu
