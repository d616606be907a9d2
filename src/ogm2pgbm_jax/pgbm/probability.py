"""Cartographer's probability grid arithmetic: 16-bit cell values and odds updates.

A cell stores a uint16 *value*: 0 = unknown, 1 .. 32767 = correspondence cost ``1 - p``
linear over [0.1, 0.9].  A scan updates a cell by multiplying its odds ``p / (1 - p)`` with
the hit odds (the cell holds an endpoint) or the miss odds (the ray crossed it), clamped to
[0.1, 0.9]; an unknown cell takes the hit / miss probability itself.  Updates are table
lookups on the value, as in Cartographer, so a submap built here has exactly the cell values
Cartographer would store for the same hits and misses.
"""

from __future__ import annotations

import numpy as np

from .model import MAX_PROBABILITY, MIN_PROBABILITY

UNKNOWN_VALUE = 0
MAX_VALUE = 32767
_SCALE = (MAX_VALUE - 1) / (MAX_PROBABILITY - MIN_PROBABILITY)


def value_to_probability(value: np.ndarray) -> np.ndarray:
    """uint16 cell values -> float32 probabilities; NaN for unknown (0)."""
    v = np.asarray(value)
    cost = MIN_PROBABILITY + (v.astype(np.float64) - 1.0) / _SCALE
    p = (1.0 - cost).astype(np.float32)
    return np.where(v == UNKNOWN_VALUE, np.float32(np.nan), p)


def probability_to_value(probability: np.ndarray) -> np.ndarray:
    """float probabilities (NaN = unknown) -> uint16 cell values; exact inverse of
    :func:`value_to_probability` on its outputs."""
    p = np.asarray(probability, np.float64)
    known = ~np.isnan(p)
    cost = np.clip(1.0 - np.where(known, p, 0.5), MIN_PROBABILITY, MAX_PROBABILITY)
    v = np.rint((cost - MIN_PROBABILITY) * _SCALE) + 1.0
    return np.where(known, v, UNKNOWN_VALUE).astype(np.uint16)


def _odds(p: np.ndarray) -> np.ndarray:
    return p / (1.0 - p)


def update_table(probability: float) -> np.ndarray:
    """(32768,) uint16 table: the value of a cell after one update with ``probability``'s
    odds, for every value before it (Cartographer's
    ``ComputeLookupTableToApplyCorrespondenceCostOdds``, without its update marker)."""
    if not 0 < probability < 1:
        raise ValueError(f"update probability must be in (0, 1), got {probability!r}")
    values = np.arange(MAX_VALUE + 1)
    cost = MIN_PROBABILITY + (values - 1.0) / _SCALE
    before = 1.0 - cost
    odds = _odds(before) * _odds(probability)
    after = np.clip(odds / (1.0 + odds), MIN_PROBABILITY, MAX_PROBABILITY)
    after[0] = np.clip(probability, MIN_PROBABILITY, MAX_PROBABILITY)
    return probability_to_value(after)
