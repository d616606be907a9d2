"""The particle update runs over chunks of active particles only: counter-based random numbers
(a chunk of a draw equals a draw at that chunk's offset), an update's result does not depend on
how many chunks run, and a seed's numbers do not depend on the other seeds of its batch."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ogm2pgbm_jax as og
from ogm2pgbm_jax.eval.distributed import run_filter_seeds
from ogm2pgbm_jax.filters import _random, amcl, gmcl, sequence_arrays
from ogm2pgbm_jax.filters.pf import CHUNK
from ogm2pgbm_jax.localize import SequenceArrays
from ogm2pgbm_jax.filters.synthetic import synthetic_sequence

LIDAR = og.LidarSpec.from_fov(181, 270.0, 10.0, range_min=0.06)


@pytest.mark.parametrize("draw", [_random.uniform, _random.normal, _random.random_bits])
def test_a_chunk_of_a_draw_is_the_draw_at_its_offset(draw):
    key = jax.random.key(5)
    whole = np.asarray(draw(key, (1001, 3)))
    for start, rows in [(0, 1), (0, 400), (2, 7), (256, 256), (998, 3)]:  # even offsets
        part = np.asarray(draw(key, (rows, 3), start * 3))
        np.testing.assert_array_equal(part, whole[start:start + rows])
    # Different offsets give different numbers; so do different keys.
    assert not np.array_equal(np.asarray(draw(key, (8,), 2)), whole.reshape(-1)[:8])
    assert not np.array_equal(np.asarray(draw(jax.random.key(6), (1001, 3))), whole)


def test_uniform_and_normal_are_distributed_as_claimed():
    u = np.asarray(_random.uniform(jax.random.key(1), (200_000,)))
    z = np.asarray(_random.normal(jax.random.key(2), (200_000,)))
    assert u.min() >= 0.0 and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 0.005 and abs(u.var() - 1 / 12) < 0.002
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1.0) < 0.01
    assert np.all(np.isfinite(z))
    # Neighbouring words (the two halves of one hash) are uncorrelated.
    assert abs(np.corrcoef(u[0::2], u[1::2])[0, 1]) < 0.01


@pytest.fixture(scope="module")
def problem():
    grid = og.builtin_map()
    seq = synthetic_sequence(grid, LIDAR, rate=10.0, seed=1, duration=12.0)
    return grid, sequence_arrays(seq)


@pytest.mark.parametrize("make", [amcl, gmcl])
def test_update_result_does_not_depend_on_the_chunk_count(problem, make):
    grid, arr = problem
    extra = {"N_aux_particles": 3, "use_self_adaptive": False} if make is gmcl else {}
    f = make(max_particles=3 * CHUNK + 17, min_particles=50, **extra)
    k = f.kernel
    fmap = f.prepare(grid, LIDAR)
    params = f.params
    tables = k.tables(fmap, params)
    state = k.init(jax.random.key(0), fmap, params, pose=arr.ground_truth[0])
    # Only the first CHUNK + 3 particles active (the set is a prefix, as after resampling).
    n_act = CHUNK + 3
    state = state._replace(active=jnp.arange(k.max_particles) < n_act,
                           log_weights=jnp.where(jnp.arange(k.max_particles) < n_act,
                                                 -jnp.log(float(n_act)), -jnp.inf),
                           initialized=jnp.asarray(True), odom_ref=jnp.asarray(arr.odom[0]))
    assert int(k.num_chunks(state.active)) == 2
    used = jnp.asarray(arr.ranges[20][np.asarray(fmap.beam_index)])
    upd = jax.jit(lambda c: k.update(jax.random.key(3), state, fmap, params, tables,
                                     jnp.asarray(arr.odom[20]), used, num_chunks=c))
    own = jax.jit(lambda: k.update(jax.random.key(3), state, fmap, params, tables,
                                   jnp.asarray(arr.odom[20]), used))()
    for c in (2, 3, 4, 9):
        other = upd(jnp.int32(c))
        for a, b in zip(jax.tree_util.tree_leaves(own), jax.tree_util.tree_leaves(other)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # Fewer chunks than the active set needs would change it: the test can tell.
    short = upd(jnp.int32(1))
    assert not np.array_equal(np.asarray(short[0].particles), np.asarray(own[0].particles))


@pytest.mark.parametrize("make", [amcl, gmcl])
def test_a_seed_does_not_depend_on_its_batch(problem, make):
    """Global localization from 900 particles down to the KLD minimum: the active set crosses
    chunk boundaries at different times for different seeds."""
    grid, arr = problem
    t = 80
    short = SequenceArrays(arr.stamps[:t], arr.ranges[:t], arr.odom[:t], arr.ground_truth[:t],
                           arr.lidar, arr.T_base_laser, "short")
    extra = {"N_aux_particles": 3, "use_self_adaptive": False} if make is gmcl else {}
    f = make(max_particles=900, min_particles=60, update_min_d=0.1, update_min_a=0.3, **extra)
    key = jax.random.key(9)
    batch = run_filter_seeds(key, f, grid, short, [0, 1, 2, 3, 4], global_localization=True)
    chunks = (batch.info.num_active + CHUNK - 1) // CHUNK
    assert len(np.unique(chunks)) >= 2  # the chunk count really changes
    for subset in ([3, 1], [4, 0]):  # (one batch size: one more compilation)
        sub = run_filter_seeds(key, f, grid, short, subset, global_localization=True)
        np.testing.assert_array_equal(sub.poses, batch.poses[subset])
        np.testing.assert_array_equal(sub.info.num_active, batch.info.num_active[subset])
