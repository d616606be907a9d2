"""``shard_map`` across JAX versions (``jax.shard_map`` from 0.6, the experimental one
before), with the replication check switched off: the programs split over devices here are
independent per shard and need no collectives."""

from __future__ import annotations

import inspect
from typing import Any, Sequence

import jax
import numpy as np


def shard_map(fn, mesh, in_specs, out_specs):
    try:
        smap = jax.shard_map  # JAX >= 0.6
    except AttributeError:  # pragma: no cover
        from jax.experimental.shard_map import shard_map as smap
    names = inspect.signature(smap).parameters
    kw = {"check_vma": False} if "check_vma" in names else {"check_rep": False}
    return smap(fn, mesh=mesh, in_specs=in_specs, out_specs=out_specs, **kw)


def device_mesh(devices: Sequence[Any] | None = None, axis: str = "seeds") -> jax.sharding.Mesh:
    """A 1-D mesh over ``devices`` (default: every device of every process)."""
    devs = np.asarray(list(devices) if devices is not None else jax.devices())
    return jax.sharding.Mesh(devs, (axis,))
