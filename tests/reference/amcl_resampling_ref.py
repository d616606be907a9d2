"""Textbook numpy resamplers (systematic, stratified, residual), float64 binary searches,
for distribution tests of the JAX ones (Douc & Cappe 2005; Hol, Schon & Gustafsson 2006)."""

from __future__ import annotations

import numpy as np


def _search(weights, points):
    c = np.cumsum(np.asarray(weights, np.float64))
    c /= c[-1]
    return np.minimum(np.searchsorted(c, points, side="right"), len(c) - 1)


def systematic(rng, weights, num):
    return _search(weights, (np.arange(num) + rng.random()) / num)


def stratified(rng, weights, num):
    return _search(weights, (np.arange(num) + rng.random(num)) / num)


def multinomial(rng, weights, num):
    return _search(weights, rng.random(num))


def residual(rng, weights, num):
    w = np.asarray(weights, np.float64)
    w = w / w.sum()
    copies = np.floor(num * w).astype(np.int64)
    det = np.repeat(np.arange(len(w)), copies)
    rest = num * w - copies
    n_rest = num - len(det)
    if n_rest == 0:
        return det
    return np.concatenate([det, multinomial(rng, rest, n_rest)])
