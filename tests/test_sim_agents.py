"""Humans: cross-sections at the scan plane and the JAX ray kernel against numpy."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ogm2pgbm_jax.errors import Ogm2PgbmError
from ogm2pgbm_jax.sim.agents import (
    AgentSpec,
    agent_shapes,
    ray_shape_distance,
    ray_shapes_distance,
)
from reference.sim_agents_ref import leg_discs, ray_ellipse, ray_humans_ref


def test_head_on_disc_is_distance_minus_radius():
    # A leg disc of radius 0.065 m centred 3 m ahead: the ray enters it at 3 - 0.065 m.
    shape = jnp.array([3.0, 0.0, 1.0, 0.0, 1 / 0.065, 1 / 0.065])
    t = ray_shape_distance(jnp.zeros(2), jnp.array([1.0, 0.0]), shape)
    assert abs(float(t) - (3.0 - 0.065)) < 1e-6
    # Grazing (miss by 1 mm), behind the sensor, and from inside: no hit.
    miss = shape.at[1].set(0.066)
    assert not np.isfinite(float(ray_shape_distance(jnp.zeros(2), jnp.array([1.0, 0.0]), miss)))
    behind = shape.at[0].set(-3.0)
    assert not np.isfinite(float(ray_shape_distance(jnp.zeros(2), jnp.array([1.0, 0.0]), behind)))
    inside = shape.at[0].set(0.01)
    assert not np.isfinite(float(ray_shape_distance(jnp.zeros(2), jnp.array([1.0, 0.0]), inside)))


def test_ellipse_axes_follow_the_heading():
    # Semi-axes 0.14 along the heading, 0.24 across.  Heading +y: seen along x the ray meets
    # the 0.24 side first; heading +x: the 0.14 side.
    for heading, expect in ((math.pi / 2, 2.0 - 0.24), (0.0, 2.0 - 0.14)):
        shape = jnp.array([2.0, 0.0, math.cos(heading), math.sin(heading), 1 / 0.14, 1 / 0.24])
        t = float(ray_shape_distance(jnp.zeros(2), jnp.array([1.0, 0.0]), shape))
        assert abs(t - expect) < 1e-6


@pytest.mark.parametrize("shape", ["legs", "ellipse"])
def test_kernel_matches_numpy_reference(shape):
    spec = AgentSpec(shape=shape)
    rng = np.random.default_rng(4)
    num_s, num_a = 6, 4
    origins = rng.uniform(-1, 1, (num_s, 2))
    yaws = rng.uniform(-np.pi, np.pi, num_s)
    angles = np.linspace(-np.pi, np.pi, 721, endpoint=False)
    xy = origins[:, None, :] + rng.uniform(0.6, 4.0, (num_s, num_a, 1)) * np.stack(
        [np.cos(a := rng.uniform(-np.pi, np.pi, (num_s, num_a))), np.sin(a)], -1)
    yaw = rng.uniform(-np.pi, np.pi, (num_s, num_a))
    phase = rng.uniform(0, 2 * np.pi, (num_s, num_a))
    slots = agent_shapes(xy, yaw, phase, spec, pad_to=16)
    assert slots.shape == (num_s, 16, 6)
    got = np.asarray(jax.jit(ray_shapes_distance)(jnp.asarray(origins, jnp.float32),
                                                  jnp.asarray(yaws, jnp.float32),
                                                  jnp.asarray(angles, jnp.float32),
                                                  jnp.asarray(slots)))
    want = ray_humans_ref(origins, yaws, angles, (xy, yaw, phase), spec)
    hit = np.isfinite(want)
    assert hit.sum() > 100   # the humans are seen
    # Same beams hit, except where a ray grazes a shape within float32 rounding.
    assert (np.isfinite(got) == hit).mean() > 0.999
    both = hit & np.isfinite(got)
    np.testing.assert_allclose(got[both], want[both], atol=2e-4)


def test_leg_geometry_is_the_documented_gait():
    spec = AgentSpec()
    xy = np.array([[1.0, 2.0]])           # one human: (A, 2)
    for phase in (0.0, math.pi / 2):
        slots = agent_shapes(xy, np.array([math.pi / 2]), np.array([phase]), spec)  # (2, 6)
        legs, r = leg_discs(xy, np.array([math.pi / 2]), np.array([phase]), spec.leg_spread,
                            spec.swing, spec.leg_radius)                              # (1, 2, 2)
        np.testing.assert_allclose(slots[:, :2], legs[0], atol=1e-6)
        assert np.allclose(slots[:, 4:], 1 / r)
        # Both legs inside the body radius.
        assert np.all(np.hypot(*(legs[0] - xy[0]).T) + r <= spec.radius + 1e-9)
    # At phase pi/2 the left leg is a swing ahead (heading +y) and the right one behind.
    assert math.isclose(legs[0, 0, 1] - 2.0, spec.swing, abs_tol=1e-12)
    assert math.isclose(legs[0, 1, 1] - 2.0, -spec.swing, abs_tol=1e-12)


def test_padding_slots_are_never_hit():
    slots = agent_shapes(np.zeros((1, 0, 2)), np.zeros((1, 0)), np.zeros((1, 0)), AgentSpec(),
                         pad_to=8)
    got = ray_shapes_distance(jnp.zeros((1, 2)), jnp.zeros(1), jnp.linspace(-3, 3, 50),
                              jnp.asarray(slots))
    assert not np.isfinite(np.asarray(got)).any()


def test_reference_ray_ellipse_analytic():
    assert math.isclose(ray_ellipse([0, 0], 0.0, [5, 0], 0.0, 0.5, 0.2), 4.5)
    assert math.isclose(ray_ellipse([0, 0], math.pi / 2, [0, 5], 0.0, 0.5, 0.2), 4.8)


@pytest.mark.parametrize("kw,msg", [
    ({"shape": "cube"}, "agent shape must be one of legs, ellipse"),
    ({"speed": (1.4, 1.0)}, "agent speed must be (min, max)"),
    ({"radius": 0.1}, "legs must fit in the body radius"),
    ({"turn_after": -1.0}, "agent turn_after must be > 0"),
])
def test_bad_agent_spec(kw, msg):
    with pytest.raises(Ogm2PgbmError) as e:
        AgentSpec(**kw)
    assert msg in str(e.value)
