"""numpy or jax.numpy: host code runs on numpy, traced code on JAX, with one function body."""

from __future__ import annotations

from typing import Any

import numpy as np


def array_module(*arrays: Any):
    """numpy for host arrays, jax.numpy as soon as one input is a JAX array or tracer."""
    for a in arrays:
        if type(a).__module__.startswith("jax"):
            import jax.numpy as jnp

            return jnp
    return np
