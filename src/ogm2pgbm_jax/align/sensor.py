"""A differentiable likelihood-field sensor model, and its calibration by gradient.

For a beam of range ``r`` cast from the sensor pose ``pose (+) mount``, the endpoint's
distance ``d`` to the nearest wall surface of the map (the absolute value of the bilinear
signed surface distance, :func:`~ogm2pgbm_jax.maps.field.surface_distance_target`, clamped at
``max_dist``) is modelled as a mixture of a half-normal "hit" part and a uniform "random"
part, as in AMCL's likelihood field, but normalised so that maximum likelihood is well posed:

    p(d) = z_hit * 2 / (sqrt(2 pi) sigma_hit) * exp(-d^2 / (2 sigma_hit^2)) + z_rand / max_dist,

with ``z_hit + z_rand = 1``.  (AMCL's unsigned field is zero everywhere inside a thick wall, so
a range error that puts the endpoint behind the wall face costs nothing there, and fitted
noise levels come out about 1/sqrt(2) too small; the surface distance counts both sides.)  Beams without a return (inf, >= range_max), NaN and ranges
below ``range_min`` are ignored.  :func:`sequence_log_likelihood` is differentiable with
respect to ``sigma_hit``, ``z_hit``, ``z_rand`` and the LiDAR mounting pose (x, y, yaw on the
robot); :func:`fit_sensor_model` maximises it with optax given the true robot poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ParameterError
from ..maps.grid import OccupancyGrid
from ..maps.field import Field, sample, surface_distance_target


class SensorModel(NamedTuple):
    """Likelihood-field parameters (a JAX pytree): ``sigma_hit`` metres, mixture weights
    ``z_hit`` / ``z_rand`` and the mounting pose ``mount`` (3,) of the LiDAR on the robot."""

    sigma_hit: Any = 0.2
    z_hit: Any = 0.5
    z_rand: Any = 0.5
    mount: Any = (0.0, 0.0, 0.0)


def sequence_log_likelihood(model: SensorModel, field: Field, poses: jax.Array,
                            ranges: jax.Array, angles: jax.Array, range_min: float,
                            range_max: float) -> jax.Array:
    """Mean log-likelihood per used beam of scans ``ranges`` (T, B) taken at robot poses
    ``poses`` (T, 3) with beam ``angles`` (B,)."""
    mount = jnp.asarray(model.mount)
    c, s = jnp.cos(poses[:, 2]), jnp.sin(poses[:, 2])
    sx = poses[:, 0] + c * mount[0] - s * mount[1]
    sy = poses[:, 1] + s * mount[0] + c * mount[1]
    a = poses[:, 2:3] + mount[2] + angles[None, :]
    valid = jnp.isfinite(ranges) & (ranges >= range_min) & (ranges < range_max)
    r = jnp.where(valid, ranges, 0.0)
    xy = jnp.stack([sx[:, None] + r * jnp.cos(a), sy[:, None] + r * jnp.sin(a)], -1)
    d = jnp.abs(sample(field, xy))
    sigma = model.sigma_hit
    hit = 2.0 / (math.sqrt(2 * math.pi) * sigma) * jnp.exp(-0.5 * (d / sigma) ** 2)
    p = model.z_hit * hit + model.z_rand / field.outside
    logp = jnp.where(valid, jnp.log(jnp.maximum(p, 1e-30)), 0.0)
    return jnp.sum(logp) / jnp.maximum(jnp.sum(valid), 1)


def _model(theta: jax.Array) -> SensorModel:
    z_hit = jax.nn.sigmoid(theta[1])
    return SensorModel(jnp.exp(theta[0]), z_hit, 1.0 - z_hit, theta[2:5])


@dataclass(frozen=True)
class SensorFit:
    """:func:`fit_sensor_model`'s answer: the fitted model (floats), the mean log-likelihood
    per beam at every step, and the number of beams used."""

    model: SensorModel
    history: np.ndarray
    num_beams: int


def fit_sensor_model(grid: OccupancyGrid, poses: Any, ranges: Any, lidar: Any, *,
                     init: SensorModel | None = None, fit_mount: bool = True,
                     optimizer: Any = None, steps: int = 400, max_dist: float = 2.0,
                     max_scans: int = 200, beam_step: int = 4) -> SensorFit:
    """Calibrate ``sigma_hit``, ``z_hit`` / ``z_rand`` and (optionally) the mounting pose
    by maximising :func:`sequence_log_likelihood` over scans taken at known robot poses.

    Args:
        grid: the map the scans were taken in.
        poses: (T, 3) true robot poses at the scans (ground truth).
        ranges: (T, B) ranges; ``lidar``: the :class:`~ogm2pgbm_jax.sensors.lidar.LidarSpec`.
        init: the starting model (default nav2's sigma_hit 0.2, z 0.5 / 0.5, mount 0).
        fit_mount: estimate the mounting pose too.
        optimizer: optax transformation (default Adam 0.02 with cosine decay).
        max_scans, beam_step: evenly spaced scans and every ``beam_step``-th beam are used.
    """
    import optax

    poses = np.asarray(poses, np.float64)
    ranges = np.asarray(ranges, np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3 or len(poses) == 0:
        raise ParameterError(f"poses must have shape (T, 3) with T >= 1, got {poses.shape}")
    if ranges.shape != (len(poses), lidar.num_beams):
        raise ParameterError(
            f"ranges must have shape (T, {lidar.num_beams}) = (scans, lidar beams), got {ranges.shape}")
    if not np.isfinite(poses).all():
        raise ParameterError("poses contain NaN or inf")
    if optimizer is None:
        optimizer = optax.adam(optax.cosine_decay_schedule(0.02, max(steps, 1), alpha=0.05))
    elif not (callable(getattr(optimizer, "init", None)) and callable(getattr(optimizer, "update", None))):
        raise ParameterError("optimizer must be an optax GradientTransformation, "
                             f"got {type(optimizer).__name__}")
    init = init or SensorModel()
    if not 0 < float(init.z_hit) < 1 or not float(init.sigma_hit) > 0:
        raise ParameterError("init: sigma_hit must be > 0 and z_hit in (0, 1)")
    pick = np.unique(np.linspace(0, len(poses) - 1, min(max_scans, len(poses))).round().astype(int))
    beams = np.arange(0, lidar.num_beams, max(1, beam_step))
    field = surface_distance_target(grid, max_dist)
    P = jnp.asarray(poses[pick], jnp.float32)
    R = jnp.asarray(ranges[np.ix_(pick, beams)], jnp.float32)
    A = jnp.asarray(lidar.angles[beams], jnp.float32)
    used = int(np.sum(np.isfinite(ranges[np.ix_(pick, beams)])
                      & (ranges[np.ix_(pick, beams)] >= lidar.range_min)
                      & (ranges[np.ix_(pick, beams)] < lidar.range_max)))
    if used == 0:
        raise ParameterError("no usable beam (all NaN, inf, or outside the lidar's range limits)")
    theta0 = jnp.asarray(np.r_[math.log(float(init.sigma_hit)),
                               math.log(float(init.z_hit) / (1 - float(init.z_hit))),
                               np.asarray(init.mount, np.float64)], jnp.float32)
    mask = jnp.array([1.0, 1.0] + [1.0 if fit_mount else 0.0] * 3)

    def neg(theta):
        return -sequence_log_likelihood(_model(theta), field, P, R, A, lidar.range_min,
                                        lidar.range_max)

    @jax.jit
    def run(theta):
        def step(carry, _):
            th, st = carry
            v, g = jax.value_and_grad(neg)(th)
            upd, st = optimizer.update(g * mask, st, th)
            return (th + upd * mask, st), -v

        (th, _), hist = jax.lax.scan(step, (theta, optimizer.init(theta)), None, steps)
        return th, hist

    theta, hist = run(theta0)
    m = _model(theta)
    model = SensorModel(float(m.sigma_hit), float(m.z_hit), float(m.z_rand),
                        tuple(float(v) for v in np.asarray(m.mount)))
    return SensorFit(model, np.asarray(hist), used)
