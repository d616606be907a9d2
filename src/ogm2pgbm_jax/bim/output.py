"""Writing the maps of a model: ``<storey-slug>.pgm/.yaml``, ``merged.*``, ``storeys.json``, PNGs.

Every file goes through a temporary file and a rename (:mod:`.._fileio`), the maps through
:func:`~ogm2pgbm_jax.maps.io.save_map` (trinary PGM: 0 obstacle, 254 free, 205 unknown).  The
JSON summary holds no timings or absolute paths, so the same model and options give the same
bytes.  Previews are drawn with matplotlib, with PNG metadata removed for the same reason.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._version import __version__
from .._fileio import atomic_write, write_text_atomic
from ..errors import ParameterError
from ..maps.grid import FREE, OCCUPIED, OccupancyGrid
from ..maps.io import save_map

if TYPE_CHECKING:
    from .convert import IfcMaps


def _r(x: float) -> float:
    return float(round(float(x), 6))


def summary(maps: IfcMaps, files: dict[str, dict[str, str]] | None = None) -> dict[str, Any]:
    """The content of ``storeys.json`` (files: per slug, the names written)."""
    files = files or {}
    fr = maps.frame
    out: dict[str, Any] = {
        "generator": f"ogm2pgbm_jax {__version__} ifc2ogm",
        "model": maps.source.name,
        "sha256": maps.sha256,
        "schema": maps.schema,
        "unit_scale_m": _r(maps.unit_scale),
        "resolution": _r(fr.resolution),
        "origin": [_r(fr.origin[0]), _r(fr.origin[1]), 0.0],
        "width_cells": fr.shape[1],
        "height_cells": fr.shape[0],
        "cut_height_m": _r(maps.cut_height),
        "obstacle_classes": list(maps.obstacle_classes),
        "excluded_classes": list(maps.excluded_classes),
        "storeys": [],
        "skipped": [
            {"name": s.storey.name, "guid": s.storey.guid, "elevation_m": _r(s.storey.elevation),
             "reason": s.reason}
            for s in maps.skipped
        ],
        "merged": None,
    }
    for m in maps.storeys:
        out["storeys"].append({
            "name": m.name,
            "slug": m.slug,
            "guid": m.storey.guid,
            "elevation_m": _r(m.elevation),
            "height_m": _r(m.storey.height) if np.isfinite(m.storey.height) else None,
            "cut_height_m": _r(m.cut_height),
            "cut_z_m": _r(m.cut_z),
            "floor_normal": [_r(x) for x in m.floor_normal],
            "files": files.get(m.slug, {}),
            "counts": m.counts,
            "cut_elements": m.cut_elements,
            "slanted_regions": [
                {"guid": r.guid, "name": r.name, "ifc_class": r.ifc_class,
                 "normal": [_r(x) for x in r.normal], "slope_deg": _r(r.slope_deg),
                 "z_range_m": [_r(r.z_range[0]), _r(r.z_range[1])], "cells": r.cells}
                for r in m.ramps
            ],
            "footprint_cells": int(m.footprint.sum()),
        })
    if maps.merged is not None:
        d = maps.merged.data
        out["merged"] = {
            "storeys": list(maps.merged_from),
            "files": files.get("merged", {}),
            "counts": {"free": int((d == FREE).sum()), "occupied": int((d == OCCUPIED).sum()),
                       "unknown": int((d == -1).sum())},
        }
    return out


def render_preview(grid: OccupancyGrid, path: str | os.PathLike, title: str = "",
                   outlines: list[np.ndarray] | None = None) -> Path:
    """PNG of a map in world metres: black obstacles, white free, grey unknown.

    Args:
        grid: the map.
        path: PNG file to write (atomically).
        title: figure title.
        outlines: optional (H, W) bool masks drawn as coloured contours (slanted regions).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    img = np.full(grid.shape, 0.5)
    img[grid.free] = 1.0
    img[grid.occupied] = 0.0
    x0, y0 = grid.origin[0], grid.origin[1]
    w, h = grid.size_m
    aspect = h / max(w, 1e-9)
    fig, ax = plt.subplots(figsize=(8.0, max(2.5, min(8.0 * aspect, 14.0)) + 0.6))
    ax.imshow(img, cmap="gray", origin="lower", vmin=0, vmax=1, interpolation="nearest",
              extent=(x0, x0 + w, y0, y0 + h))
    for k, mask in enumerate(outlines or []):
        if mask.any():
            ax.contour(np.linspace(x0, x0 + w, grid.width), np.linspace(y0, y0 + h, grid.height),
                       mask.astype(float), levels=[0.5], colors=[f"C{k + 1}"], linewidths=0.8,
                       linestyles="dashed")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title, fontsize=10)
    with atomic_write(path) as f:
        fig.savefig(f, format="png", dpi=100, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)
    return path


def write_maps(maps: IfcMaps, out_dir: str | os.PathLike, preview: bool = False) -> list[Path]:
    """Write every storey map, the merged map (if any), ``storeys.json`` and PNG previews.

    Files: ``<slug>.pgm`` + ``<slug>.yaml`` per storey, ``merged.pgm/.yaml`` with a merge,
    ``<slug>.png`` / ``merged.png`` with ``preview``, and ``storeys.json`` last.  Refuses to
    write over the model itself.

    Returns:
        The paths written, in order.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ParameterError(f"output {out_dir} exists and is not a folder")
    names: dict[str, dict[str, str]] = {}
    for m in maps.storeys:
        names[m.slug] = {"yaml": f"{m.slug}.yaml", "pgm": f"{m.slug}.pgm"}
        if preview:
            names[m.slug]["png"] = f"{m.slug}.png"
    if maps.merged is not None:
        names["merged"] = {"yaml": "merged.yaml", "pgm": "merged.pgm"}
        if preview:
            names["merged"]["png"] = "merged.png"
    source = maps.source.resolve()
    for entry in list(names.values()) + [{"json": "storeys.json"}]:
        for fname in entry.values():
            if (out_dir / fname).resolve() == source:
                raise ParameterError(f"output {out_dir / fname} would overwrite the input model")
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for m in maps.storeys:
        y = save_map(m.grid, out_dir / names[m.slug]["yaml"])
        written += [out_dir / names[m.slug]["pgm"], y]
        if preview:
            title = (f"{maps.source.name}: {m.name}\nelevation {m.elevation:.2f} m, cut "
                     f"{m.cut_height:.2f} m above the floor")
            if m.ramps:
                title += f"; dashed: {len(m.ramps)} slanted region(s) cut parallel to the floor"
            written.append(render_preview(m.grid, out_dir / names[m.slug]["png"], title,
                                          [r.mask for r in m.ramps]))
    if maps.merged is not None:
        y = save_map(maps.merged, out_dir / "merged.yaml")
        written += [out_dir / "merged.pgm", y]
        if preview:
            written.append(render_preview(
                maps.merged, out_dir / "merged.png",
                f"{maps.source.name}: merged {', '.join(maps.merged_from)}"))
    text = json.dumps(summary(maps, names), indent=2, ensure_ascii=False) + "\n"
    write_text_atomic(out_dir / "storeys.json", text)
    written.append(out_dir / "storeys.json")
    return written
