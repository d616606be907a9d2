"""Odometry motion models (Probabilistic Robotics' ``sample_motion_model_odometry``, as
ROS amcl and nav2_amcl implement it).

The filter sees odometry as poses ``T_odom_base`` at the scans.  Between two filter updates
the odometry moved by ``delta = (x1 - x0, y1 - y0, wrap(yaw1 - yaw0))`` (components in the
odometry frame, as nav2 computes it) and every particle is moved by a noisy copy of that
motion, expressed relative to the particle's own heading.

``diff`` (differential drive) splits the motion into a rotation ``rot1`` towards the
direction of travel, a translation ``trans`` and a final rotation ``rot2``::

    trans = |(dx, dy)|,  rot1 = wrap(atan2(dy, dx) - yaw0)  (0 when trans < 1 cm),
    rot2 = wrap(dyaw - rot1)
    n1, n2 = min(|rot|, |pi - rot|) of rot1, rot2   (backward motion counts as forward)
    rot1' = rot1 - e0 * s(a1 n1^2 + a2 trans^2)
    trans' = trans - e1 * s(a3 trans^2 + a4 n1^2 + a4 n2^2)
    rot2' = rot2 - e2 * s(a1 n2^2 + a2 trans^2)
    x += trans' cos(yaw + rot1'),  y += trans' sin(yaw + rot1'),  yaw += rot1' + rot2'

``omni`` (holonomic) keeps the bearing of the motion and adds a sideways (strafe) error::

    bearing = wrap(atan2(dy, dx) - yaw0) + yaw
    trans' = trans + e0 * sd_t,  rot' = dyaw + e1 * sd_r,  strafe' = e2 * sd_s
    x += trans' cos(bearing) + strafe' sin(bearing)
    y += trans' sin(bearing) - strafe' cos(bearing),  yaw += rot'

with ``e ~ N(0, I)``.  The ``-corrected`` variants (and nav2's two models) use the square
root ``s(v) = sqrt(v)`` of the variance-like terms as the standard deviation, with
``sd_t = s(a3 trans^2 + a4 dyaw^2)``, ``sd_r = s(a1 dyaw^2 + a2 trans^2)``,
``sd_s = s(a4 dyaw^2 + a5 trans^2)``; the legacy ROS 1 ``diff`` / ``omni`` models pass the
variance-like term itself as the standard deviation (``s(v) = v``), and legacy ``omni``
weights its terms differently: ``sd_t = a3 trans^2 + a1 dyaw^2``,
``sd_r = a4 dyaw^2 + a2 trans^2``, ``sd_s = a1 dyaw^2 + a5 trans^2``.

nav2's ``robot_model_type`` ``differential`` / ``omnidirectional`` (or the plugin names
``nav2_amcl::DifferentialMotionModel`` / ``nav2_amcl::OmniMotionModel``) are
``diff-corrected`` / ``omni-corrected`` here.

:func:`motion_terms` computes what all particles share, :func:`move_particle` moves one
particle given its standard-normal draws ``e`` and is vmapped by :func:`sample_odometry`,
which draws the noise for all particles at once.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from ..errors import ParameterError
from . import _random
from ._math import sincos

MOTION_MODELS = ("diff", "omni", "diff-corrected", "omni-corrected")

# Below this translation (m) the direction of travel is meaningless: rot1 = 0 (amcl's rule).
_MIN_TRANS_FOR_BEARING = 0.01


def check_motion_model(model: str) -> str:
    if model not in MOTION_MODELS:
        import difflib

        close = difflib.get_close_matches(str(model), MOTION_MODELS, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ParameterError(
            f"unknown odometry model {model!r}{hint} (expected one of {', '.join(MOTION_MODELS)})"
        )
    return model


def odometry_delta(odom_prev: Any, odom_now: Any) -> jax.Array:
    """nav2's odometry delta: ``(x1 - x0, y1 - y0, wrap(yaw1 - yaw0))`` in the odom frame."""
    odom_prev = jnp.asarray(odom_prev, jnp.float32)
    odom_now = jnp.asarray(odom_now, jnp.float32)
    d = odom_now - odom_prev
    return jnp.stack([d[0], d[1], wrap(d[2])])


def wrap(a: jax.Array) -> jax.Array:
    """Angle(s) wrapped to [-pi, pi] by rounding (vectorises better than a float modulo)."""
    two_pi = jnp.float32(2 * jnp.pi)
    return a - two_pi * jnp.round(a / two_pi)


def _turn_noise(rot: jax.Array) -> jax.Array:
    # min(|rot|, |pi - rot|) on the circle: a backward move is penalised like a forward one.
    return jnp.minimum(jnp.abs(wrap(rot)), jnp.abs(wrap(rot - jnp.pi)))


def motion_terms(model: str, odom_prev: jax.Array, delta: jax.Array, alphas: jax.Array
                 ) -> jax.Array:
    """The six numbers of one odometry motion that all particles share.

    ``diff*``: ``(trans, rot1, rot2, sd_rot1, sd_trans, sd_rot2)``; ``omni*``:
    ``(trans, dyaw, heading, sd_trans, sd_rot, sd_strafe)`` with ``heading`` the direction
    of travel relative to the odometry's previous yaw (see the module docstring).
    (Computed once per update: fused into the per-particle loop, XLA would evaluate the
    ``atan2`` and square roots for every particle and coordinate.)
    """
    check_motion_model(model)
    a1, a2, a3, a4, a5 = (alphas[i] for i in range(5))
    dx, dy, dyaw = delta[0], delta[1], delta[2]
    trans = jnp.sqrt(dx * dx + dy * dy)
    heading = wrap(jnp.arctan2(dy, dx) - odom_prev[2])
    corrected = model.endswith("-corrected")
    # Standard deviations from the variance-like terms (see the module docstring).
    sd = jnp.sqrt if corrected else (lambda v: v)
    t2 = trans * trans
    if model.startswith("diff"):
        rot1 = jnp.where(trans < _MIN_TRANS_FOR_BEARING, 0.0, heading)
        rot2 = wrap(dyaw - rot1)
        n1, n2 = _turn_noise(rot1), _turn_noise(rot2)
        return jnp.stack([trans, rot1, rot2, sd(a1 * n1 * n1 + a2 * t2),
                          sd(a3 * t2 + a4 * n1 * n1 + a4 * n2 * n2), sd(a1 * n2 * n2 + a2 * t2)])
    r2 = dyaw * dyaw
    if corrected:
        sds = (sd(a3 * t2 + a4 * r2), sd(a1 * r2 + a2 * t2), sd(a4 * r2 + a5 * t2))
    else:
        sds = (a3 * t2 + a1 * r2, a4 * r2 + a2 * t2, a1 * r2 + a5 * t2)
    return jnp.stack([trans, dyaw, heading, *sds])


def move_particle(model: str, pose: jax.Array, terms: jax.Array, noise: jax.Array) -> jax.Array:
    """One particle moved by the noisy odometry motion.

    Args:
        model: one of :data:`MOTION_MODELS` (static).
        pose: (3,) particle pose ``[x, y, yaw]`` in the map frame.
        terms: (6,) :func:`motion_terms` of the update.
        noise: (3,) standard-normal draws.

    Returns:
        (3,) the new pose, yaw wrapped to [-pi, pi].
    """
    x, y, yaw = pose[0], pose[1], pose[2]
    if model.startswith("diff"):
        # (amcl wraps rot1_hat and rot2_hat too; they only enter cos / sin and the final,
        # wrapped, yaw, so that changes nothing.)
        rot1_hat = terms[1] - noise[0] * terms[3]
        trans_hat = terms[0] - noise[1] * terms[4]
        rot2_hat = terms[2] - noise[2] * terms[5]
        sh, ch = sincos(yaw + rot1_hat)
        return jnp.stack([x + trans_hat * ch, y + trans_hat * sh, wrap(yaw + rot1_hat + rot2_hat)])
    sb, cb = sincos(terms[2] + yaw)
    trans_hat = terms[0] + noise[0] * terms[3]
    rot_hat = terms[1] + noise[1] * terms[4]
    strafe_hat = noise[2] * terms[5]
    return jnp.stack([
        x + trans_hat * cb + strafe_hat * sb,
        y + trans_hat * sb - strafe_hat * cb,
        wrap(yaw + rot_hat),
    ])


def sample_odometry(
    key: jax.Array, model: str, particles: jax.Array, odom_prev: Any, odom_now: Any,
    alphas: Any, offset: Any = 0,
) -> jax.Array:
    """Move every particle ``(..., 3)`` by its own noisy copy of the odometry motion.

    Args:
        key: PRNG key.
        model: one of :data:`MOTION_MODELS` (static).
        particles: (..., 3) poses in the map frame.
        odom_prev, odom_now: (3,) odometry poses ``T_odom_base`` at the previous and the
            current update.
        alphas: (5,) ``alpha1 .. alpha5`` (>= 0).
        offset: even index of the first particle (flattened) in a larger set: the noise is
            that set's rows ``offset ...`` (prefix-stable draws, see :mod:`._random`).

    Returns:
        (..., 3) moved particles.
    """
    particles = jnp.asarray(particles, jnp.float32)
    odom_prev = jnp.asarray(odom_prev, jnp.float32)
    delta = odometry_delta(odom_prev, odom_now)
    alphas = jnp.asarray(alphas, jnp.float32)
    flat = particles.reshape(-1, 3)
    # Noise drawn component-major (3, N), one counter-based draw per component (particle i of
    # a set gets the same noise whichever chunk of it is moved), in its own computation (see
    # _random.materialized; alphas are shared by all seeds of a run).
    keys = jax.random.split(key, 3)
    noise = _random.materialized(
        lambda: jnp.stack([_random.normal(keys[i], (flat.shape[0],), offset)
                           for i in range(3)]),
        alphas[0] >= 0)
    terms = motion_terms(model, odom_prev, delta, alphas)
    moved = jax.vmap(move_particle, in_axes=(None, 0, None, 1))(model, flat, terms, noise)
    return moved.reshape(particles.shape)
