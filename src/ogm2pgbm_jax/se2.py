"""SE(2) on (..., 3) arrays ``[x, y, yaw]`` (metres, radians), numpy or JAX.

``compose(a, b)`` is ``a * b`` (b expressed in a's frame, then in a's parent frame), so
``compose(T_map_base, T_base_laser) = T_map_laser``.  All functions broadcast over leading
axes and return yaw wrapped to [-pi, pi).  They are smooth (no branches), so JAX can
differentiate them everywhere.
"""

from __future__ import annotations

from typing import Any

from ._arrays import array_module as _xp


def wrap_angle(a: Any) -> Any:
    """Angle(s) wrapped to [-pi, pi)."""
    xp = _xp(a)
    a = xp.asarray(a)
    return (a + xp.pi) % (2 * xp.pi) - xp.pi


def compose(a: Any, b: Any) -> Any:
    """a * b for poses (..., 3)."""
    xp = _xp(a, b)
    a, b = xp.asarray(a), xp.asarray(b)
    c, s = xp.cos(a[..., 2]), xp.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return xp.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a: Any) -> Any:
    """a^-1 for poses (..., 3)."""
    xp = _xp(a)
    a = xp.asarray(a)
    c, s = xp.cos(a[..., 2]), xp.sin(a[..., 2])
    x = -(c * a[..., 0] + s * a[..., 1])
    y = s * a[..., 0] - c * a[..., 1]
    return xp.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def between(a: Any, b: Any) -> Any:
    """a^-1 * b: pose b expressed in the frame of pose a."""
    return compose(inverse(a), b)


def relative_position(a: Any, b: Any) -> Any:
    """Where the position of pose (or point) ``b`` (..., >= 2) lies in the frame of pose
    ``a`` (..., 3): ``R(-yaw_a) (b - a)``, (..., 2); :func:`between`'s translation without
    forming the inverse."""
    xp = _xp(a, b)
    a, b = xp.asarray(a), xp.asarray(b)
    c, s = xp.cos(a[..., 2]), xp.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return xp.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def transform_points(pose: Any, points: Any) -> Any:
    """Points (..., N, 2) given in the frame of ``pose`` (..., 3) -> parent frame (..., N, 2)."""
    xp = _xp(pose, points)
    pose, points = xp.asarray(pose), xp.asarray(points)
    c = xp.cos(pose[..., 2])[..., None]
    s = xp.sin(pose[..., 2])[..., None]
    x = pose[..., 0][..., None] + c * points[..., 0] - s * points[..., 1]
    y = pose[..., 1][..., None] + s * points[..., 0] + c * points[..., 1]
    return xp.stack([x, y], axis=-1)
