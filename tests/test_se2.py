import numpy as np
import jax
import jax.numpy as jnp
from hypothesis import given, settings
from hypothesis import strategies as st

from ogm2pgbm_jax import se2

coord = st.floats(-50, 50, allow_nan=False, width=64)
angle = st.floats(-10, 10, allow_nan=False, width=64)
pose = st.tuples(coord, coord, angle).map(np.array)


def matrix(p):
    c, s = np.cos(p[2]), np.sin(p[2])
    return np.array([[c, -s, p[0]], [s, c, p[1]], [0, 0, 1.0]])


def close_pose(a, b, tol=1e-9):
    assert np.allclose(a[:2], b[:2], atol=tol)
    assert abs(se2.wrap_angle(a[2] - b[2])) < tol


@given(pose, pose)
def test_compose_matches_homogeneous_matrices(a, b):
    m = matrix(a) @ matrix(b)
    c = se2.compose(a, b)
    close_pose(c, np.array([m[0, 2], m[1, 2], np.arctan2(m[1, 0], m[0, 0])]))


@given(pose)
def test_inverse_is_identity(a):
    close_pose(se2.compose(a, se2.inverse(a)), np.zeros(3))
    close_pose(se2.compose(se2.inverse(a), a), np.zeros(3))


@given(pose, pose, pose)
def test_associative(a, b, c):
    close_pose(se2.compose(se2.compose(a, b), c), se2.compose(a, se2.compose(b, c)), 1e-8)


@given(pose, pose)
def test_between(a, b):
    close_pose(se2.compose(a, se2.between(a, b)), b, 1e-8)


@given(angle)
def test_wrap_range(a):
    w = se2.wrap_angle(a)
    assert -np.pi <= w < np.pi
    assert np.isclose(np.cos(w), np.cos(a)) and np.isclose(np.sin(w), np.sin(a))


@settings(max_examples=30)
@given(pose, st.lists(st.tuples(coord, coord), min_size=1, max_size=5))
def test_transform_points_matches_matrix(p, pts):
    pts = np.array(pts)
    expect = (matrix(p) @ np.c_[pts, np.ones(len(pts))].T).T[:, :2]
    assert np.allclose(se2.transform_points(p, pts), expect, atol=1e-9)


def test_jax_batched_and_differentiable():
    a = jnp.array([[1.0, 2.0, 0.3], [-1.0, 0.5, 3.0]])
    b = jnp.array([0.5, -0.2, 1.0])
    out = jax.jit(se2.compose)(a, b)
    assert out.shape == (2, 3)
    ref = np.stack([se2.compose(np.asarray(x, np.float64), np.asarray(b, np.float64)) for x in a])
    assert np.allclose(out, ref, atol=1e-5)
    g = jax.grad(lambda p: se2.compose(p, b)[0])(a[0])
    assert np.all(np.isfinite(g))
