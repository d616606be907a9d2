"""ROS map_server maps: YAML + image (PGM P2/P5, PNM P3/P6, PNG, and what OpenCV reads).

Loading follows ROS 1 ``map_server`` (``image_loader.cpp``) pixel by pixel:

* the colour of a pixel is the mean of its channels; in ``trinary`` mode an alpha channel is
  part of that mean (map_server's own quirk, kept by nav2), in ``scale`` mode it is not;
* ``negate`` replaces the mean ``c`` by ``255 - c``;
* ``p = (255 - c) / 255``; ``p > occupied_thresh`` -> 100, ``p < free_thresh`` -> 0;
  otherwise ``-1`` in trinary mode (and for a fully transparent pixel in scale mode), else
  ``int(1 + 98 * (p - free_thresh) / (occupied_thresh - free_thresh))`` in scale mode;
* ``raw`` mode stores ``c`` itself; values outside 0..100 become -1 (nav2's rule; ROS 1 would
  wrap them into negative int8 garbage);
* image row 0 is the top of the map: it becomes the last grid row.

Deviations, on purpose: a palette PNG is read by its colours (map_server averages the
palette *indices*); ``negate``, ``occupied_thresh`` and ``free_thresh`` may be omitted
(defaults 0, 0.65, 0.196, as map_saver writes them) where map_server refuses to start.

Saving writes what ``map_saver`` writes: a binary P5 PGM with 0 (occupied), 254 (free) and
205 (unknown) and a YAML with ``occupied_thresh: 0.65`` and ``free_thresh: 0.196``; with
``mode="raw"`` the values themselves (0..100, unknown 255) so that any grid round-trips.
"""

from __future__ import annotations

import math
import os
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .._fileio import atomic_write, write_text_atomic
from ..errors import MapError
from .grid import OccupancyGrid

MODES = ("trinary", "scale", "raw")
DEFAULT_OCCUPIED_THRESH = 0.65
DEFAULT_FREE_THRESH = 0.196
# Larger images than this (cells) are refused before any allocation: a corrupt header must
# not be able to ask for gigabytes.
MAX_CELLS = 1 << 28

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------------------
# YAML
# --------------------------------------------------------------------------------------
def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _number(meta: dict, key: str, where: str, default: float | None = None) -> float:
    if key not in meta:
        if default is None:
            raise MapError(f"{where}: missing field '{key}'")
        return default
    value = meta[key]
    if not _is_number(value) or not math.isfinite(float(value)):
        raise MapError(f"{where}: field '{key}' must be a finite number, got {value!r}")
    return float(value)


def read_map_yaml(path: str | os.PathLike) -> dict[str, Any]:
    """Parse and validate a map_server YAML file.

    Returns a dict with ``image`` (absolute :class:`Path`), ``resolution``, ``origin``
    (3 floats), ``negate`` (bool), ``occupied_thresh``, ``free_thresh`` and ``mode``.
    Raises :class:`MapError` naming the file and the field for anything malformed.
    """
    path = Path(path)
    where = str(path)
    if not path.exists():
        raise MapError(f"{where}: map YAML not found")
    if not path.is_file():
        raise MapError(f"{where}: not a file (expected a map_server YAML)")
    try:
        text = path.read_bytes().decode("utf-8")
        meta = yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise MapError(f"{where}: cannot read map YAML ({first})") from None
    except (ValueError, TypeError, RecursionError, OverflowError) as exc:  # odd scalars in PyYAML
        raise MapError(f"{where}: cannot read map YAML ({type(exc).__name__})") from None
    if not isinstance(meta, dict):
        raise MapError(
            f"{where}: map YAML must be a mapping with image, resolution and origin, "
            f"got {type(meta).__name__}"
        )

    if "image" not in meta:
        raise MapError(f"{where}: missing field 'image'")
    image = meta["image"]
    if not isinstance(image, str) or not image.strip():
        raise MapError(f"{where}: field 'image' must be a file name, got {image!r}")
    image_path = Path(image.strip())
    if not image_path.is_absolute():
        image_path = path.parent / image_path

    if "resolution" not in meta:
        raise MapError(f"{where}: missing field 'resolution'")
    resolution = meta["resolution"]
    if not _is_number(resolution) or not math.isfinite(float(resolution)) or resolution <= 0:
        raise MapError(
            f"{where}: field 'resolution' must be a number > 0 (metres per cell), got {resolution!r}"
        )

    if "origin" not in meta:
        raise MapError(f"{where}: missing field 'origin'")
    origin = meta["origin"]
    if (
        not isinstance(origin, (list, tuple))
        or len(origin) != 3
        or not all(_is_number(o) and math.isfinite(float(o)) for o in origin)
    ):
        raise MapError(f"{where}: field 'origin' must be three numbers [x, y, yaw], got {origin!r}")

    negate = meta.get("negate", 0)
    if isinstance(negate, bool):
        negate = int(negate)
    if negate not in (0, 1) or not isinstance(negate, int):
        raise MapError(f"{where}: field 'negate' must be 0 or 1, got {negate!r}")

    occ = _number(meta, "occupied_thresh", where, DEFAULT_OCCUPIED_THRESH)
    free = _number(meta, "free_thresh", where, DEFAULT_FREE_THRESH)
    for key, value in (("occupied_thresh", occ), ("free_thresh", free)):
        if not 0.0 <= value <= 1.0:
            raise MapError(f"{where}: field '{key}' must lie in [0, 1], got {value!r}")
    if free >= occ:
        raise MapError(
            f"{where}: free_thresh ({free!r}) must be smaller than occupied_thresh ({occ!r})"
        )

    mode = meta.get("mode", "trinary")
    if not isinstance(mode, str) or mode.strip().lower() not in MODES:
        raise MapError(f"{where}: field 'mode' must be one of {', '.join(MODES)}, got {mode!r}")

    return {
        "image": image_path,
        "resolution": float(resolution),
        "origin": tuple(float(o) for o in origin),
        "negate": bool(negate),
        "occupied_thresh": occ,
        "free_thresh": free,
        "mode": mode.strip().lower(),
    }


# --------------------------------------------------------------------------------------
# Images
# --------------------------------------------------------------------------------------
def _check_size(width: int, height: int, where: str) -> None:
    if width <= 0 or height <= 0:
        raise MapError(f"{where}: zero-size image ({width} x {height})")
    if width * height > MAX_CELLS:
        raise MapError(f"{where}: image of {width} x {height} pixels is larger than supported")


def _read_pnm(raw: bytes, where: str) -> np.ndarray:
    """Netpbm P2/P5 (grey) and P3/P6 (RGB) -> (H, W[, 3]) uint8, scaled to maxval 255."""
    magic = raw[:2]
    channels = 1 if magic in (b"P2", b"P5") else 3
    ascii_ = magic in (b"P2", b"P3")
    # Header: magic, width, height, maxval, separated by whitespace; '#' starts a comment.
    tokens: list[int] = []
    pos = 2
    n = len(raw)
    while len(tokens) < 3:
        while pos < n and raw[pos : pos + 1].isspace():
            pos += 1
        if pos < n and raw[pos : pos + 1] == b"#":
            while pos < n and raw[pos : pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < n and raw[pos : pos + 1].isdigit():
            pos += 1
        if start == pos:
            raise MapError(f"{where}: corrupt PGM header (expected width, height and maxval)")
        tokens.append(int(raw[start:pos]))
    width, height, maxval = tokens
    if pos >= n or not raw[pos : pos + 1].isspace():
        raise MapError(f"{where}: corrupt PGM header (no whitespace after maxval)")
    pos += 1
    _check_size(width, height, where)
    if not 0 < maxval < 65536:
        raise MapError(f"{where}: PGM maxval must be in 1..65535, got {maxval}")
    count = width * height * channels
    if ascii_:
        fields = raw[pos:].split()
        if len(fields) < count:
            raise MapError(
                f"{where}: truncated PGM (expected {count} samples, found {len(fields)})"
            )
        try:
            values = np.array([int(f) for f in fields[:count]], dtype=np.int64)
        except ValueError:
            raise MapError(f"{where}: corrupt PGM data (non-numeric sample)") from None
    else:
        itemsize = 1 if maxval < 256 else 2
        need = count * itemsize
        if n - pos < need:
            raise MapError(f"{where}: truncated PGM (expected {need} data bytes, found {n - pos})")
        dtype = np.uint8 if itemsize == 1 else np.dtype(">u2")
        values = np.frombuffer(raw, dtype=dtype, count=count, offset=pos).astype(np.int64)
    if values.size and values.max() > maxval:
        raise MapError(f"{where}: corrupt PGM data (sample above maxval {maxval})")
    if maxval != 255:
        values = values * 255 // maxval
    img = values.astype(np.uint8)
    return img.reshape(height, width) if channels == 1 else img.reshape(height, width, 3)


def _validate_png(raw: bytes, where: str) -> None:
    """Walk the PNG chunks: CRCs, IHDR first, IEND last, IDAT data of the right length."""
    pos = len(_PNG_SIGNATURE)
    n = len(raw)
    ihdr = None
    idat = []
    seen_end = False
    while pos < n:
        if n - pos < 12:
            raise MapError(f"{where}: truncated PNG (incomplete chunk)")
        (length,) = struct.unpack(">I", raw[pos : pos + 4])
        ctype = raw[pos + 4 : pos + 8]
        if pos + 12 + length > n:
            raise MapError(f"{where}: truncated PNG (chunk {ctype!r} runs past the end)")
        body = raw[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", raw[pos + 8 + length : pos + 12 + length])
        if zlib.crc32(ctype + body) & 0xFFFFFFFF != crc:
            raise MapError(f"{where}: corrupt PNG (bad CRC in chunk {ctype!r})")
        if ihdr is None and ctype != b"IHDR":
            raise MapError(f"{where}: corrupt PNG (first chunk is not IHDR)")
        if ctype == b"IHDR":
            if length != 13:
                raise MapError(f"{where}: corrupt PNG (bad IHDR)")
            ihdr = struct.unpack(">IIBBBBB", body)
        elif ctype == b"IDAT":
            idat.append(body)
        elif ctype == b"IEND":
            seen_end = True
            break
        pos += 12 + length
    if ihdr is None:
        raise MapError(f"{where}: truncated PNG (no IHDR)")
    if not seen_end:
        raise MapError(f"{where}: truncated PNG (no IEND chunk)")
    width, height, depth, color, _, _, interlace = ihdr
    _check_size(width, height, where)
    samples = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}.get(color)
    if samples is None or depth not in (1, 2, 4, 8, 16):
        raise MapError(f"{where}: corrupt PNG (colour type {color}, bit depth {depth})")
    if not idat:
        raise MapError(f"{where}: corrupt PNG (no image data)")
    try:
        pixels = zlib.decompress(b"".join(idat))
    except zlib.error:
        raise MapError(f"{where}: corrupt PNG (image data does not decompress)") from None
    if interlace == 0:
        row_bytes = (width * samples * depth + 7) // 8
        if len(pixels) < height * (row_bytes + 1):
            raise MapError(f"{where}: truncated PNG (image data too short)")


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read a map image as uint8: (H, W) grey, or (H, W, C) with C = 3 (colour) or 4 (+alpha).

    Colour channels come in OpenCV's BGR order (only their mean matters for maps); a
    grey + alpha image is returned as 4 channels (grey, grey, grey, alpha), as SDL gives it to
    map_server.  16-bit images are scaled to 8 bits.
    """
    path = Path(path)
    where = str(path)
    if not path.exists():
        raise MapError(f"{where}: map image not found")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MapError(f"{where}: cannot read map image ({exc.strerror or exc})") from None
    if not raw:
        raise MapError(f"{where}: empty map image file")
    if raw[:2] in (b"P2", b"P5", b"P3", b"P6"):
        return _read_pnm(raw, where)
    if raw[:8] == _PNG_SIGNATURE:
        _validate_png(raw, where)
    import cv2

    try:
        img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        img = None
    if img is None or img.size == 0:
        raise MapError(f"{where}: unsupported or corrupt map image (expected PGM or PNG)")
    if img.dtype == np.uint16:
        img = (img.astype(np.uint32) * 255 // 65535).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise MapError(f"{where}: unsupported image sample type {img.dtype}")
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    elif img.ndim == 3 and img.shape[2] == 2:
        img = img[:, :, [0, 0, 0, 1]]
    return img


def image_to_occupancy(
    img: np.ndarray,
    *,
    mode: str = "trinary",
    negate: bool = False,
    occupied_thresh: float = DEFAULT_OCCUPIED_THRESH,
    free_thresh: float = DEFAULT_FREE_THRESH,
) -> np.ndarray:
    """Pixel values -> int8 occupancy (rows flipped: row 0 = lowest y), map_server's rules."""
    img = np.asarray(img)
    has_alpha = img.ndim == 3 and img.shape[2] == 4
    pix = img.astype(np.float64)
    if img.ndim == 2:
        color = pix
        alpha = None
    else:
        alpha = pix[:, :, -1] if has_alpha else None
        if has_alpha and mode != "trinary":
            color = pix[:, :, :-1].mean(axis=2)
        else:
            color = pix.mean(axis=2)
    if negate:
        color = 255.0 - color
    if mode == "raw":
        value = np.trunc(color)
        out = np.where((value >= 0) & (value <= 100), value, -1).astype(np.int8)
        return out[::-1].copy()
    occ = (255.0 - color) / 255.0
    out = np.full(occ.shape, -1, dtype=np.int8)
    if mode == "scale":
        ratio = (occ - free_thresh) / (occupied_thresh - free_thresh)
        scaled = np.trunc(1.0 + 98.0 * ratio).astype(np.int8)
        middle = (occ <= occupied_thresh) & (occ >= free_thresh)
        if alpha is not None:
            middle &= alpha >= 1.0
        out = np.where(middle, scaled, out)
    out[occ > occupied_thresh] = 100
    out[occ < free_thresh] = 0
    return out[::-1].copy()


def load_map(path: str | os.PathLike) -> OccupancyGrid:
    """Load a ROS map_server map (YAML + image) as an :class:`OccupancyGrid`.

    Raises:
        MapError: one line naming the file and what is wrong with it.
    """
    meta = read_map_yaml(path)
    img = read_image(meta["image"])
    data = image_to_occupancy(
        img,
        mode=meta["mode"],
        negate=meta["negate"],
        occupied_thresh=meta["occupied_thresh"],
        free_thresh=meta["free_thresh"],
    )
    return OccupancyGrid(data=data, resolution=meta["resolution"], origin=meta["origin"])


# --------------------------------------------------------------------------------------
# Saving
# --------------------------------------------------------------------------------------
def occupancy_to_pgm_values(data: np.ndarray, mode: str = "trinary") -> np.ndarray:
    """int8 occupancy -> uint8 pixels in grid order (row 0 = lowest y).

    trinary: map_saver's thresholds, >= 65 -> 0 (black), 0..25 -> 254 (white), else 205.
    raw: the value itself, unknown -> 255.
    """
    data = np.asarray(data)
    if mode == "raw":
        return np.where(data < 0, 255, data).astype(np.uint8)
    if mode != "trinary":
        raise MapError(f"save_map: mode must be 'trinary' or 'raw', got {mode!r}")
    out = np.full(data.shape, 205, dtype=np.uint8)
    out[(data >= 0) & (data <= 25)] = 254
    out[data >= 65] = 0
    return out


def encode_pgm(pixels: np.ndarray, comment: str = "") -> bytes:
    """(H, W) uint8 in image order (row 0 = top) -> binary P5 PGM bytes."""
    h, w = pixels.shape
    header = "P5\n" + (f"# {comment}\n" if comment else "") + f"{w} {h}\n255\n"
    return header.encode("ascii") + np.ascontiguousarray(pixels, dtype=np.uint8).tobytes()


def save_map(
    grid: OccupancyGrid, path: str | os.PathLike, *, image: str | None = None, mode: str = "trinary"
) -> Path:
    """Write ``grid`` as map_server YAML + PGM (the PGM is named after the YAML by default).

    Both files are written to temporary files and renamed, YAML last, so a failure leaves no
    half-written map.  Returns the path of the YAML.
    """
    if not isinstance(grid, OccupancyGrid):
        raise MapError(f"save_map: expected an OccupancyGrid, got {type(grid).__name__}")
    path = Path(path)
    if path.suffix.lower() not in (".yaml", ".yml"):
        raise MapError(f"{path}: map path must end in .yaml (the PGM is written beside it)")
    image_name = image or (path.stem + ".pgm")
    image_path = path.parent / image_name
    if image_path.resolve() == path.resolve():
        raise MapError(f"{path}: the image must not have the YAML's name")
    pixels = occupancy_to_pgm_values(grid.data, mode)[::-1]
    payload = encode_pgm(pixels, f"ogm2pgbm_jax {grid.resolution:.6g} m/pix")
    with atomic_write(image_path) as f:
        f.write(payload)
    x, y, yaw = grid.origin
    text = (
        f"image: {image_name}\n"
        f"mode: {mode}\n"
        f"resolution: {grid.resolution!r}\n"
        f"origin: [{x!r}, {y!r}, {yaw!r}]\n"
        f"negate: 0\n"
        f"occupied_thresh: {DEFAULT_OCCUPIED_THRESH}\n"
        f"free_thresh: {DEFAULT_FREE_THRESH}\n"
    )
    write_text_atomic(path, text)
    return path
