"""Preview figure of a pose-graph map: the OGM, the submaps in colour, nodes and constraints."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .._fileio import atomic_write
from ..maps.grid import OccupancyGrid
from .model import INTER_SUBMAP, INTRA_SUBMAP, PoseGraphMap


def render_preview(grid: OccupancyGrid, pgbm: PoseGraphMap, path: str | os.PathLike,
                   title: str | None = None, dpi: int = 150, max_lines: int = 6000) -> Path:
    """Draw the method's figure: OGM in grey, each submap's occupied cells in its own colour,
    the coverage path, the nodes and the constraints (INTRA thin, INTER faint); PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    path = Path(path)
    img = np.full(grid.shape, 0.80)
    img[grid.free] = 1.0
    img[grid.occupied] = 0.0
    x0, y0 = grid.origin[0], grid.origin[1]
    w, h = grid.size_m
    aspect = h / w if w else 1.0
    fig, ax = plt.subplots(figsize=(9, max(4.0, min(14.0, 9 * aspect))))
    # (The origin yaw, when non-zero, is not drawn: the preview shows the grid axis-aligned.)
    ax.imshow(img, cmap="gray", vmin=0, vmax=1, origin="lower", extent=(x0, x0 + w, y0, y0 + h),
              interpolation="nearest")
    cmap = plt.get_cmap("tab20")
    if pgbm.submaps:
        # One canvas on the submaps' common lattice: each submap paints its occupied cells
        # in its own colour (later submaps on top).
        res = pgbm.submaps[0].resolution
        lo = np.min([s.grid_origin for s in pgbm.submaps], axis=0)
        hi = np.max([s.grid_origin + np.array(s.shape[::-1]) * s.resolution
                     for s in pgbm.submaps], axis=0)
        shape = np.ceil((hi - lo) / res - 1e-6).astype(int)[::-1]
        canvas = np.zeros((*shape, 4))
        for i, sm in enumerate(pgbm.submaps):
            r0, c0 = np.rint((sm.grid_origin - lo)[::-1] / res).astype(int)
            rows, cols = np.nonzero(sm.occupied(0.5))
            canvas[rows + r0, cols + c0] = (*cmap(i % 20)[:3], 0.9)
        ax.imshow(canvas, origin="lower", interpolation="nearest",
                  extent=(lo[0], lo[0] + shape[1] * res, lo[1], lo[1] + shape[0] * res))
    sub_xy = np.array([s.pose[:2] for s in pgbm.submaps]).reshape(-1, 2)
    nodes = pgbm.node_poses[:, :2]
    drawn_note = ""
    for kind, colour, alpha, lw in ((INTER_SUBMAP, "tab:orange", 0.04, 0.3),
                                    (INTRA_SUBMAP, "tab:green", 0.10, 0.3)):
        sel = np.flatnonzero(pgbm.constraint_kind == kind)
        if len(sel) > max_lines:   # a readable figure, drawn in reasonable time
            sel = sel[np.linspace(0, len(sel) - 1, max_lines).astype(int)]
            drawn_note = f" (constraints: {max_lines} of each kind drawn)"
        if len(sel):
            segs = np.stack([sub_xy[pgbm.constraint_submap[sel]], nodes[pgbm.constraint_node[sel]]], 1)
            ax.add_collection(LineCollection(segs, colors=colour, alpha=alpha, linewidths=lw,
                                             rasterized=True))
    for k in np.unique(pgbm.path_trajectory):
        p = pgbm.path[pgbm.path_trajectory == k]
        ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=0.6, alpha=0.6)
    ax.plot(nodes[:, 0], nodes[:, 1], ".", color="tab:blue", ms=1.5)
    ax.plot(sub_xy[:, 0], sub_xy[:, 1], "^", color="tab:red", ms=5, mec="k", mew=0.4)
    counts = pgbm.constraint_counts()
    # The legend (the constraints' lines are faint in the figure: opaque in the legend).
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [
        Patch(facecolor="0.8", edgecolor="0.5", label="OGM: free white, occupied black, unknown grey"),
        Patch(facecolor=cmap(0), label="submap occupied cells (one colour per submap)"),
        Line2D([], [], color="tab:blue", lw=1.0, label="coverage path"),
        Line2D([], [], ls="", marker=".", color="tab:blue", ms=6,
               label=f"nodes ({pgbm.num_nodes})"),
        Line2D([], [], ls="", marker="^", color="tab:red", mec="k", mew=0.4, ms=7,
               label=f"submap origins ({len(pgbm.submaps)})"),
        Line2D([], [], color="tab:green", lw=1.2,
               label=f"INTRA_SUBMAP constraints ({counts['INTRA_SUBMAP']})"),
        Line2D([], [], color="tab:orange", lw=1.2,
               label=f"INTER_SUBMAP constraints ({counts['INTER_SUBMAP']})"),
    ]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=3,
              fontsize=7, frameon=False)
    ax.set_title(title or (f"{pgbm.num_nodes} nodes, {len(pgbm.submaps)} submaps, "
                           f"{counts['INTRA_SUBMAP']} intra + {counts['INTER_SUBMAP']} inter "
                           f"constraints") + drawn_note, fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_xlim(x0, x0 + w)
    ax.set_ylim(y0, y0 + h)
    ax.set_aspect("equal")
    fig.tight_layout()
    with atomic_write(path) as f:
        fig.savefig(f, format="png", dpi=dpi)
    plt.close(fig)
    return path
