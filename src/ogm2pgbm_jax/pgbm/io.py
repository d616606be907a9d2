"""The native ``.pgbm`` file: one versioned, self-describing archive of a PoseGraphMap.

Layout: a ZIP archive (numpy's ``.npz``, compressed) holding ``header.json`` and one ``.npy``
per array.  The header has ``format`` (``"ogm2pgbm_jax.pgbm"``), ``version``, the lidar spec,
the source-map metadata, ``start_time`` and the scalar fields of every submap; arrays are the
node / constraint / path arrays and ``submap_<i>_probability``.  Everything is stored
bit for bit, so save -> load is exact.  No pickles: loading never executes code from a file.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from .._fileio import atomic_write
from ..errors import MapError, Ogm2PgbmError
from ..sensors.lidar import LidarSpec
from .model import PoseGraphMap, Submap

FORMAT = "ogm2pgbm_jax.pgbm"
VERSION = 1

_ARRAYS = ("node_poses", "node_ranges", "node_stamps", "node_trajectory", "constraint_submap",
           "constraint_node", "constraint_pose", "constraint_kind", "constraint_weight", "path",
           "path_trajectory")


def save_pgbm(pgbm: PoseGraphMap, path: str | os.PathLike) -> Path:
    """Write ``pgbm`` to ``path`` (atomically: a failure leaves no partial file)."""
    path = Path(path)
    header = {
        "format": FORMAT,
        "version": VERSION,
        "lidar": pgbm.lidar.to_dict(),
        "start_time": pgbm.start_time,
        "source": pgbm.source,
        "submaps": [
            {"pose": s.pose.tolist(), "resolution": s.resolution,
             "grid_origin": s.grid_origin.tolist(), "num_range_data": int(s.num_range_data),
             "finished": bool(s.finished), "trajectory": int(s.trajectory)}
            for s in pgbm.submaps
        ],
    }
    try:
        header_bytes = json.dumps(header, allow_nan=True).encode()
    except (TypeError, ValueError) as e:
        raise Ogm2PgbmError(f"{path}: map metadata is not JSON-serialisable ({e})") from None
    arrays = {name: getattr(pgbm, name) for name in _ARRAYS}
    for i, s in enumerate(pgbm.submaps):
        arrays[f"submap_{i}_probability"] = s.probability
    try:
        with atomic_write(path) as f:
            with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED) as zf:
                _write_member(zf, "header.json", header_bytes)
                for name, arr in arrays.items():
                    buf = io.BytesIO()
                    np.save(buf, np.ascontiguousarray(arr), allow_pickle=False)
                    _write_member(zf, f"{name}.npy", buf.getvalue())
    except OSError as e:
        raise Ogm2PgbmError(f"{path}: cannot write the map ({e.strerror or e})") from None
    return path


def _write_member(zf: zipfile.ZipFile, name: str, data: bytes) -> None:
    # A fixed timestamp keeps the file identical for identical maps.
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    zf.writestr(info, data)


def load_pgbm(path: str | os.PathLike) -> PoseGraphMap:
    """Read a ``.pgbm`` file written by :func:`save_pgbm`; :class:`MapError` if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise MapError(f"{path}: no such .pgbm file")
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            if "header.json" not in names:
                raise MapError(f"{path}: not a .pgbm file (no header.json)")
            header = json.loads(zf.read("header.json"))
            if not isinstance(header, dict) or header.get("format") != FORMAT:
                raise MapError(f"{path}: not a .pgbm file (format {header.get('format')!r})"
                               if isinstance(header, dict) else f"{path}: malformed header")
            version = header.get("version")
            if not isinstance(version, int) or version > VERSION or version < 1:
                raise MapError(f"{path}: .pgbm version {version!r} is not supported "
                               f"(this is version {VERSION})")

            def array(name: str) -> np.ndarray:
                member = f"{name}.npy"
                if member not in names:
                    raise MapError(f"{path}: missing array {name!r}")
                return np.load(io.BytesIO(zf.read(member)), allow_pickle=False)

            submaps = []
            for i, s in enumerate(_field(header, "submaps", list, path)):
                submaps.append(Submap(pose=s["pose"], resolution=s["resolution"],
                                      grid_origin=s["grid_origin"],
                                      probability=array(f"submap_{i}_probability"),
                                      num_range_data=s["num_range_data"], finished=s["finished"],
                                      trajectory=s["trajectory"]))
            values: dict[str, Any] = {name: array(name) for name in _ARRAYS}
            return PoseGraphMap(
                lidar=LidarSpec.from_dict(_field(header, "lidar", dict, path), f"{path}: lidar"),
                submaps=tuple(submaps),
                source=_field(header, "source", dict, path),
                start_time=float(_field(header, "start_time", (int, float), path)),
                **values,
            )
    except MapError:
        raise
    except Ogm2PgbmError as e:
        raise MapError(f"{path}: {e}") from None
    except (zipfile.BadZipFile, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise MapError(f"{path}: not a valid .pgbm file ({type(e).__name__}: {e})") from None
    except (KeyError, TypeError, ValueError, EOFError, OSError) as e:
        raise MapError(f"{path}: corrupt .pgbm file ({type(e).__name__}: {e})") from None


def _field(header: dict, key: str, kind: Any, path: Path) -> Any:
    if key not in header:
        raise MapError(f"{path}: header misses {key!r}")
    if not isinstance(header[key], kind):
        raise MapError(f"{path}: header field {key!r} has the wrong type")
    return header[key]
