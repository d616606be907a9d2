"""Seeds: which runs a call makes, and the key of each.

Run ``i`` of a call always uses the key ``fold_in(key, i)``, so a run's numbers depend on its
index only, never on how many runs are made together, on which device, or which a cache
already holds.  ``seeds`` is a count (runs ``0 .. n-1``) or the indices themselves.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ParameterError


def seed_indices(seeds: Any, what: str = "num_seeds") -> np.ndarray:
    """``(S,)`` int64 run indices of ``seeds``: an integer ``n >= 1`` (``0 .. n-1``) or a
    non-empty sequence of distinct integers ``>= 0``."""
    if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool):
        if seeds < 1:
            raise ParameterError(f"{what} must be an integer >= 1 or a list of seed indices, "
                                 f"got {seeds!r}")
        return np.arange(int(seeds), dtype=np.int64)
    try:
        idx = np.asarray(seeds)
    except Exception:  # noqa: BLE001 - anything unreadable is the same error
        idx = np.asarray(None)
    if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer) \
            or idx.dtype == bool or (idx < 0).any() or len(np.unique(idx)) != idx.size \
            or (idx >= 2 ** 32).any():
        raise ParameterError(f"{what} must be an integer >= 1 or a list of distinct seed "
                             f"indices >= 0, got {seeds!r}")
    return idx.astype(np.int64)


def seed_keys(key: jax.Array, seeds: Any) -> jax.Array:
    """Keys of the seed indices ``seeds`` (a sequence): ``fold_in(key, i)`` each."""
    idx = jnp.asarray(np.asarray(seeds, np.uint32))
    return jax.vmap(lambda i: jax.random.fold_in(key, i))(idx)


__all__ = ["seed_indices", "seed_keys"]
