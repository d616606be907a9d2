"""Shared benchmark helper: JIT time apart from run time, blocking, repeats, device line."""

from __future__ import annotations

import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def header(title: str) -> None:
    dev = jax.devices()[0]
    print(f"# {title}")
    print(
        f"# jax {jax.__version__} on {dev.platform} ({dev.device_kind}), "
        f"{len(jax.devices())} device(s), python {platform.python_version()}, {platform.machine()}"
    )


def timed(fn: Callable[[], Any], repeats: int = 5) -> tuple[float, float, Any]:
    """Run ``fn`` once to compile, then ``repeats`` times.

    Returns ``(first_call_s, median_s, result)``; the first call includes compilation.
    """
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return first, statistics.median(times), out


def timed_numpy(fn: Callable[[], Any], repeats: int = 1) -> tuple[float, Any]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out
