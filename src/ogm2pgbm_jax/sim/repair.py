"""Repairs of real logs: stamps that repeat, go backwards or are garbage, and range readings
outside the sensor's limits.

A logger writes its records in the order it received them, and that order is right even where
the stamps printed in the records are not (a stamp printed with 6 significant digits, a pair of
swapped stamps, a garbage value).  :func:`repair_stamps` therefore keeps the records of a
stream in their file order and mends the stamps:

1. a record identical to the one before it (same stamp, same content) is dropped;
2. a stamp that is not finite, negative, or more than :data:`PLAUSIBLE_SPAN` from the
   stream's median is *implausible*;
3. of the plausible stamps, the longest non-decreasing run in file order is kept as it is;
   the others are *out of order*;
4. implausible and out-of-order stamps are interpolated by record index between the kept ones
   (extrapolated by the median period at the ends);
5. a run of equal stamps (a stamp printed too coarsely) is spread evenly up to the next
   distinct stamp (the last run: by the median period).

The result is strictly increasing; every change is counted.  The counts go into the sequence's
metadata and into one warning line (:func:`warn_repairs`).
"""

from __future__ import annotations

import bisect
import warnings
from collections.abc import Sequence as Seq

import numpy as np

from ..errors import ParameterError

#: A stamp farther than this from its stream's median (seconds, about 11.6 days) is garbage.
PLAUSIBLE_SPAN = 1.0e6

#: Names of the stamp counts, in the order the warning lists them.
STAMP_COUNTS = ("exact_duplicates_dropped", "implausible_stamps", "out_of_order_stamps",
                "repeated_stamps_spread")


def _longest_non_decreasing(values: np.ndarray) -> np.ndarray:
    """Indices (ascending) of one longest non-decreasing subsequence of ``values``; ties are
    broken towards the earliest records (deterministic)."""
    tails: list[float] = []          # smallest tail value of a run of each length
    tail_idx: list[int] = []
    prev = np.full(len(values), -1, np.int64)
    for i, v in enumerate(values):
        k = bisect.bisect_right(tails, v)
        if k == len(tails):
            tails.append(float(v))
            tail_idx.append(i)
        else:
            tails[k] = float(v)
            tail_idx[k] = i
        prev[i] = tail_idx[k - 1] if k > 0 else -1
    out = []
    i = tail_idx[-1] if tail_idx else -1
    while i >= 0:
        out.append(i)
        i = int(prev[i])
    return np.asarray(out[::-1], np.int64)


def repair_stamps(stamps: np.ndarray, duplicate_of_previous: np.ndarray | None = None, *,
                  what: str = "stamps") -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """Mend one stream's stamps (module docstring).

    Args:
        stamps: (N,) float64 seconds in file order (any offset; they are repaired relative to
            their own first plausible value, so float64 keeps sub-microsecond steps).
        duplicate_of_previous: (N,) bool, True where a record's content equals the previous
            record's (its stamp is compared here); None = no record is a duplicate.
        what: the stream's name for the error message.

    Returns:
        ``(repaired, keep, counts)``: the strictly increasing stamps of the kept records,
        the indices of those records into the input, and the counts of each repair
        (:data:`STAMP_COUNTS`).

    Raises:
        ParameterError: no plausible stamp at all.
    """
    t = np.asarray(stamps, np.float64).reshape(-1)
    counts = dict.fromkeys(STAMP_COUNTS, 0)
    keep = np.arange(len(t))
    if len(t) == 0:
        return t.copy(), keep, counts
    if duplicate_of_previous is not None:
        dup = np.asarray(duplicate_of_previous, bool).reshape(-1).copy()
        dup[0] = False
        dup[1:] &= t[1:] == t[:-1]
        keep, t = keep[~dup], t[~dup]
        counts["exact_duplicates_dropped"] = int(dup.sum())
    finite = np.isfinite(t)
    if not finite.any():
        raise ParameterError(f"{what}: no finite stamp")
    median = float(np.median(t[finite]))
    plausible = finite & (t >= 0) & (np.abs(t - median) <= PLAUSIBLE_SPAN)
    if not plausible.any():
        raise ParameterError(f"{what}: no plausible stamp")
    counts["implausible_stamps"] = int((~plausible).sum())
    idx = np.flatnonzero(plausible)
    base = float(np.floor(t[idx].min()))
    rel = t - base
    lns = idx[_longest_non_decreasing(rel[idx])]
    counts["out_of_order_stamps"] = int(len(idx) - len(lns))
    anchors = rel[lns]
    # Period: the median step per record between the first records of distinct anchor stamps
    # (a run of equal stamps counts as the records it holds).
    first_of = np.concatenate([[True], np.diff(anchors) > 0])
    dv, di = np.diff(anchors[first_of]), np.diff(lns[first_of])
    steps = dv / di
    period = float(np.median(steps)) if len(steps) else 1.0
    n = len(rel)
    pos = np.arange(n, dtype=np.float64)
    out = np.interp(pos, lns.astype(np.float64), anchors)
    out[: lns[0]] = anchors[0] - (lns[0] - pos[: lns[0]]) * period
    out[lns[-1] + 1:] = anchors[-1] + (pos[lns[-1] + 1:] - lns[-1]) * period
    # Spread runs of equal stamps up to the next distinct stamp.
    start = 0
    spread = 0
    while start < n:
        end = start
        while end + 1 < n and out[end + 1] == out[start]:
            end += 1
        if end > start:
            v = out[start]
            w = out[end + 1] if end + 1 < n else v + (end - start + 1) * period
            k = np.arange(end - start + 1, dtype=np.float64)
            out[start:end + 1] = v + k * (w - v) / (end - start + 1)
            spread += end - start
        start = end + 1
    counts["repeated_stamps_spread"] = spread
    # Stamps nothing changed keep their value bit for bit.
    unchanged = np.zeros(n, bool)
    unchanged[lns] = True
    unchanged &= out == rel
    final = np.where(unchanged, t, out + base)
    # Values that float64 cannot tell apart after all this (pathological): drop them.
    ok = np.concatenate([[True], np.diff(final) > 0])
    while not ok.all():
        final, keep = final[ok], keep[ok]
        counts["out_of_order_stamps"] += int((~ok).sum())
        ok = np.concatenate([[True], np.diff(final) > 0])
    return final, keep, counts


def clean_ranges(ranges: np.ndarray, range_min: float, range_max: float,
                 *, saturation: float | None = None) -> tuple[np.ndarray, dict[str, int]]:
    """Map readings without a valid return to ``inf`` (the sequence's no-return convention).

    NaN, ``-inf``, readings <= 0, below ``range_min``, above ``range_max`` and, where given,
    at or above ``saturation`` (the scanner's "no return" value) become ``inf``; a reading of
    ``+inf`` already is the convention and is not counted.

    Returns:
        ``(ranges float32, counts)`` with counts ``nan_ranges``, ``nonpositive_ranges``,
        ``below_min_ranges``, ``over_max_ranges``.
    """
    r = np.asarray(ranges, np.float64)
    with np.errstate(invalid="ignore"):
        nan = np.isnan(r)
        nonpos = ~nan & (r <= 0)
        below = ~nan & ~nonpos & (r < range_min)
        over = np.isfinite(r) & (r > range_max)
        if saturation is not None:
            over |= np.isfinite(r) & (r >= saturation)
    bad = nan | nonpos | below | over | (r == -np.inf)
    out = np.where(bad, np.inf, r).astype(np.float32)
    counts = {"nan_ranges": int(nan.sum()), "nonpositive_ranges": int(nonpos.sum()),
              "below_min_ranges": int(below.sum()), "over_max_ranges": int(over.sum())}
    return out, counts


_LABELS = {
    "exact_duplicates_dropped": "exact duplicate {stream} dropped",
    "implausible_stamps": "implausible {stream} stamps interpolated",
    "out_of_order_stamps": "out-of-order {stream} stamps interpolated",
    "repeated_stamps_spread": "repeated {stream} stamps spread",
    "nan_ranges": "NaN readings",
    "nonpositive_ranges": "readings <= 0",
    "below_min_ranges": "readings below range_min",
    "over_max_ranges": "readings at or beyond the maximum range",
}


def describe_repairs(repairs: dict[str, dict[str, int]]) -> list[str]:
    """``["3 out-of-order scan stamps interpolated", ...]`` for every non-zero count of
    ``{stream: {count name: n}}``; range counts are stated as mapped to no return."""
    parts: list[str] = []
    for stream, counts in repairs.items():
        for key, n in counts.items():
            if n and key in _LABELS:
                label = _LABELS[key].format(stream=stream)
                if key.endswith("_ranges"):
                    label += " set to no return (inf)"
                parts.append(f"{n} {label}")
    return parts


def warn_repairs(source: str, repairs: dict[str, dict[str, int]],
                 extra: Seq[str] = ()) -> None:
    """One ``UserWarning`` line naming ``source`` and every repair; nothing when none."""
    parts = describe_repairs(repairs) + list(extra)
    if parts:
        warnings.warn(f"{source}: repaired while loading: {'; '.join(parts)}", UserWarning,
                      stacklevel=3)
