"""Checks shared by the simulator's parameter classes."""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

from ..errors import ParameterError


def positive_fields(obj: Any, what: str, allow_zero: tuple[str, ...] = ()) -> None:
    """Every numeric field of the dataclass ``obj`` finite and > 0 (>= 0 for ``allow_zero``);
    else a :class:`ParameterError` naming ``what`` and the field."""
    for f in fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, str):
            continue
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        ok = ok and (v >= 0 if f.name in allow_zero else v > 0)
        if not ok:
            bound = ">= 0" if f.name in allow_zero else "> 0"
            raise ParameterError(f"{what} {f.name} must be a finite number {bound}, got {v!r}")
