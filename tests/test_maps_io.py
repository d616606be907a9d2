import math
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import shared_map_params
from hypothesis import given, settings
from hypothesis import strategies as st
from reference.map_server_ref import load_ref

import ogm2pgbm_jax as og
from ogm2pgbm_jax.maps.grid import grid_to_world, world_to_grid


def write_yaml(path: Path, image: str, **kw) -> Path:
    meta = {"resolution": 0.05, "origin": "[0.0, 0.0, 0.0]", "negate": 0,
            "occupied_thresh": 0.65, "free_thresh": 0.196}
    meta.update(kw)
    lines = [f"image: {image}"] + [f"{k}: {v}" for k, v in meta.items() if v is not None]
    path.write_text("\n".join(lines) + "\n")
    return path


def pgm_p5(img: np.ndarray, maxval: int = 255) -> bytes:
    h, w = img.shape
    dtype = np.uint8 if maxval < 256 else ">u2"
    return f"P5\n# test\n{w} {h}\n{maxval}\n".encode() + img.astype(dtype).tobytes()


def pgm_p2(img: np.ndarray) -> bytes:
    h, w = img.shape
    body = "\n".join(" ".join(str(int(v)) for v in row) for row in img)
    return f"P2\n# ascii\n{w} {h}\n255\n{body}\n".encode()


@pytest.fixture
def pixels():
    rng = np.random.default_rng(0)
    img = rng.choice(np.array([0, 254, 205, 128, 30, 240, 170, 100], np.uint8), size=(13, 17))
    return img


@pytest.mark.parametrize("fmt", ["p5", "p2", "png"])
@pytest.mark.parametrize("mode", ["trinary", "scale", "raw"])
@pytest.mark.parametrize("negate", [0, 1])
def test_grey_images_follow_map_server(tmp_path, pixels, fmt, mode, negate):
    name = {"p5": "m.pgm", "p2": "m.pgm", "png": "m.png"}[fmt]
    if fmt == "p5":
        (tmp_path / name).write_bytes(pgm_p5(pixels))
    elif fmt == "p2":
        (tmp_path / name).write_bytes(pgm_p2(pixels))
    else:
        cv2.imwrite(str(tmp_path / name), pixels)
    y = write_yaml(tmp_path / "m.yaml", name, mode=mode, negate=negate, occupied_thresh=0.7, free_thresh=0.2)
    grid = og.load_map(y)
    ref, res, origin = load_ref(y)
    assert grid.data.dtype == np.int8 and grid.shape == pixels.shape
    np.testing.assert_array_equal(grid.data, ref)
    assert grid.resolution == res and grid.origin == origin


@pytest.mark.parametrize("channels", [2, 3, 4])
@pytest.mark.parametrize("mode", ["trinary", "scale"])
def test_colour_png_follows_map_server(tmp_path, channels, mode):
    rng = np.random.default_rng(channels)
    img = rng.integers(0, 256, size=(9, 11, channels)).astype(np.uint8)
    if channels in (2, 4):
        img[..., -1] = rng.choice(np.array([0, 255, 128], np.uint8), size=(9, 11))
    if channels == 2:
        # OpenCV cannot write grey+alpha PNGs: build the file by hand (colour type 4).
        raw = b"".join(b"\x00" + row.tobytes() for row in img)
        def chunk(t, d):
            return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)
        data = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 11, 9, 8, 4, 0, 0, 0))
                + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))
        (tmp_path / "c.png").write_bytes(data)
    else:
        cv2.imwrite(str(tmp_path / "c.png"), img)
    y = write_yaml(tmp_path / "c.yaml", "c.png", mode=mode)
    np.testing.assert_array_equal(og.load_map(y).data, load_ref(y)[0])


def test_rows_are_flipped_and_16_bit_scaled(tmp_path):
    img = np.full((4, 3), 254, np.uint8)
    img[0, 0] = 0  # top-left pixel of the image = highest row of the grid
    (tmp_path / "a.pgm").write_bytes(pgm_p5(img.astype(np.uint16) * 257, maxval=65535))
    grid = og.load_map(write_yaml(tmp_path / "a.yaml", "a.pgm"))
    assert grid.data[3, 0] == 100 and grid.data[0, 0] == 0
    assert (grid.data == 0).sum() == 11


def test_absolute_and_relative_image_paths(tmp_path, pixels):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "m.pgm").write_bytes(pgm_p5(pixels))
    rel = og.load_map(write_yaml(tmp_path / "rel.yaml", "sub/m.pgm"))
    ab = og.load_map(write_yaml(tmp_path / "abs.yaml", str(tmp_path / "sub" / "m.pgm")))
    assert rel == ab


def test_defaults_for_optional_fields(tmp_path, pixels):
    (tmp_path / "m.pgm").write_bytes(pgm_p5(pixels))
    y = write_yaml(tmp_path / "m.yaml", "m.pgm", negate=None, occupied_thresh=None, free_thresh=None)
    explicit = write_yaml(tmp_path / "e.yaml", "m.pgm")
    assert og.load_map(y) == og.load_map(explicit)


@pytest.mark.parametrize("mode", ["trinary", "raw"])
def test_save_load_roundtrip_is_identical(tmp_path, mode):
    rng = np.random.default_rng(1)
    values = np.array([-1, 0, 100] if mode == "trinary" else [-1, 0, 3, 50, 99, 100], np.int8)
    grid = og.OccupancyGrid(rng.choice(values, size=(21, 34)), 0.037, (-3.25, 7.5, 0.4))
    path = og.save_map(grid, tmp_path / "out" / "saved.yaml", mode=mode)
    back = og.load_map(path)
    assert back == grid
    if mode == "trinary":
        raw = (tmp_path / "out" / "saved.pgm").read_bytes()
        assert raw.startswith(b"P5\n")
        assert set(np.frombuffer(raw[-21 * 34 :], np.uint8)) <= {0, 205, 254}
    # no temporary files left behind
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["saved.pgm", "saved.yaml"]


def test_saved_yaml_is_what_map_server_reads(tmp_path):
    grid = og.builtin_map(0.1)
    path = og.save_map(grid, tmp_path / "b.yaml")
    ref, res, origin = load_ref(path)
    np.testing.assert_array_equal(ref, grid.data)
    assert (res, origin) == (grid.resolution, grid.origin)


@pytest.mark.parametrize("path", shared_map_params())
def test_shared_maps_match_map_server(path):
    grid = og.load_map(path)
    ref, res, origin = load_ref(path)
    np.testing.assert_array_equal(grid.data, ref)
    assert grid.resolution == res and grid.origin == origin


# --- the world <-> grid transform --------------------------------------------------------
finite = st.floats(-100, 100, allow_nan=False)


@settings(max_examples=60)
@given(finite, finite, st.floats(-4, 4), st.floats(0.01, 1.0), finite, finite)
def test_world_grid_roundtrip(ox, oy, yaw, res, x, y):
    origin = np.array([ox, oy, yaw])
    u, v = world_to_grid(np.array([x, y]), origin, res)
    back = grid_to_world(np.array([u, v]), origin, res)
    assert np.allclose(back, [x, y], atol=1e-8)


def test_origin_yaw_moves_cells_as_a_rotation():
    grid = og.OccupancyGrid(np.zeros((4, 6), np.int8), 0.5, (1.0, 2.0, math.pi / 2))
    # With yaw 90 deg the grid's x axis points along world +y.
    centre = grid.cell_centers(0, 2)
    assert np.allclose(centre, [1.0 - 0.25, 2.0 + 1.25])
    assert grid.world_to_cell(centre) == (0, 2)
