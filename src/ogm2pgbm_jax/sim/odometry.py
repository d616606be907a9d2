"""Odometry synthesized from known poses, for logs without usable odometry.

The corrected CARMEN logs carry SLAM-corrected poses and odometry that has been corrected as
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
from .motion import _positive_fields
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
