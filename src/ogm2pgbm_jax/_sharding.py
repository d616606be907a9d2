"""``shard_map`` across JAX versions (``jax.shard_map`` from 0.6, the experimental one
before), with the replication check switched off: the programs split over devices here are
independent per shard and need no collectives."""

from __future__ import annotations

import inspect

import jax


def shard_map(fn, mesh, in_specs, out_specs):
    try:
        smap = jax.shard_map  # JAX >= 0.6
    except AttributeError:  # pragma: no cover
        from jax.experimental.shard_map import shard_map as smap
    names = inspect.signature(smap).parameters
    kw = {"check_vma": False} if "check_vma" in names else {"check_rep": False}
    return smap(fn, mesh=mesh, in_specs=in_specs, out_specs=out_specs, **kw)
