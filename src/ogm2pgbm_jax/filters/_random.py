"""Bulk random numbers for the particle kernels: Threefry-2x32 on a plain counter.

``jax.random.normal`` with JAX's default *partitionable* Threefry layout costs about 13 ns
per 32-bit word on a 2-core CPU (one hash per word, plus the 64-bit counters of that
layout); hashing a plain ``0, 1, 2, ...`` counter with the same Threefry-2x32 function
gives two words per hash and costs 2-3 ns per word.  The filters draw ~10^5 numbers per
step, so this is a third of an AMCL step.  The numbers are a deterministic function of the
key (any key type: it is first turned into a Threefry key pair with ``jax.random.bits``),
identical on every backend and independent of the ``jax_threefry_partitionable`` flag, and
prefix-stable (see :func:`random_bits`).
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp

try:  # public since JAX 0.4.2x
    from jax.extend.random import threefry_2x32 as _threefry_2x32
except ImportError:  # pragma: no cover - older JAX
    from jax._src.prng import threefry_2x32 as _threefry_2x32


def random_bits(key: jax.Array, shape: tuple[int, ...], offset: Any = 0) -> jax.Array:
    """uint32 words of the given shape, uniformly distributed.

    Counter-based and prefix-stable: word ``j`` of the row-major layout is word ``j % 2`` of
    the hash of the counter pair ``(j // 2, 0)``, so it depends on the key and ``j`` only.
    ``offset`` (an even integer, may be traced) starts the layout at word ``offset``: rows
    ``[i, i + m)`` of a draw of shape ``(n, ...)`` equal a draw of shape ``(m, ...)`` at the
    offset of row ``i``.  The particle filters use it to move and weigh their particles in
    chunks, only as many as are active, with the numbers of a draw of all of them.
    """
    n = math.prod(shape)
    if n == 0:
        return jnp.zeros(shape, jnp.uint32)
    seed = jax.random.bits(key, (2,), jnp.uint32)
    m = -(-n // 2)
    start = (jnp.asarray(offset, jnp.uint32) // jnp.uint32(2))
    # threefry_2x32 hashes the pairs (count[j], count[m + j]) of its flat input.
    count = jnp.concatenate([jax.lax.iota(jnp.uint32, m) + start, jnp.zeros((m,), jnp.uint32)])
    out = _threefry_2x32(seed, count)
    words = jnp.stack([out[:m], out[m:]], -1).reshape(-1)
    return words[:n].reshape(shape)


def uniform(key: jax.Array, shape: tuple[int, ...], offset: Any = 0) -> jax.Array:
    """float32 uniform on [0, 1) (23 random mantissa bits, as ``jax.random.uniform``)."""
    bits = random_bits(key, shape, offset)
    one_two = jax.lax.bitcast_convert_type((bits >> 9) | jnp.uint32(0x3F800000), jnp.float32)
    return one_two - 1.0


def normal(key: jax.Array, shape: tuple[int, ...], offset: Any = 0) -> jax.Array:
    """float32 standard normal by inverting the CDF of a uniform on an open lattice.

    ``v = (2j + 1) / 2**24`` for a uniform integer ``j`` in ``[-2**23, 2**23)`` is exact in
    float32 and never reaches +-1, so ``sqrt(2) erfinv(v)`` is finite (|z| <= 5.4).
    """
    bits = random_bits(key, shape, offset)
    j = (bits >> 8).astype(jnp.float32)  # 0 .. 2**24 - 1
    v = (j * jnp.float32(2.0**-23) - 1.0) + jnp.float32(2.0**-24)
    return jnp.float32(math.sqrt(2.0)) * jax.lax.erf_inv(v)


def materialized(fn, token: jax.Array):
    """``fn()``, computed as a separate XLA computation.

    XLA fuses a generator like :func:`normal` into every consumer and re-evaluates it per
    use (on the CPU the motion model then costs 6x more); ``optimization_barrier`` does not
    survive the CPU pipeline, a conditional does.  Both branches are ``fn``, so the result
    never depends on ``token`` (a traced boolean).  When ``token`` is batched by a vmap the
    conditional becomes a select and the boundary disappears (same result, slower), so pass
    data that is shared across the vmapped axis, e.g. a filter parameter.
    """
    return jax.lax.cond(token, fn, fn)
