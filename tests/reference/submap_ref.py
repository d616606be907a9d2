"""Plain numpy reference for inserting one scan into a probability grid, ray by ray.

Every beam is walked in small steps (1/8 cell) from the sensor to its end; the cells it
passes are its misses, the cell holding its endpoint (for a return) is its hit.  Per scan a
cell is updated once: hits win over misses (Cartographer's rule).  Written independently of
the builder's polygon rasterisation, which it checks, and timed against it in the benchmark.
"""

from __future__ import annotations

import numpy as np


def scan_cells_ref(pose, ranges, angles, range_max, resolution, missing_ray, step=0.125):
    """Lattice cells (ix, iy) hit and missed by one scan (sets of tuples)."""
    hit = ranges < range_max
    length = np.where(hit, ranges, min(missing_ray, range_max)) / resolution
    a = pose[2] + angles
    ox, oy = pose[0] / resolution, pose[1] / resolution
    hits = set()
    misses = set()
    for L, c, s, h in zip(length, np.cos(a), np.sin(a), hit):
        t = np.arange(0.0, L, step)
        cells = np.unique(np.stack([np.floor(ox + t * c), np.floor(oy + t * s)], -1).astype(int),
                          axis=0)
        misses.update(map(tuple, cells))
        if h:
            hits.add((int(np.floor(ox + L * c)), int(np.floor(oy + L * s))))
    return hits, misses - hits
