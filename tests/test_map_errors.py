"""Every bad map input named in the foundation issue gets a one-line MapError naming the file."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ogm2pgbm_jax as og
from ogm2pgbm_jax.cli import main

GOOD_PGM = b"P5\n3 2\n255\n" + bytes([0, 254, 205, 254, 254, 0])


def make(tmp_path: Path, yaml_text: str, image: bytes | None = GOOD_PGM, name="m.pgm") -> Path:
    if image is not None:
        (tmp_path / name).write_bytes(image)
    y = tmp_path / "m.yaml"
    y.write_text(yaml_text)
    return y


BASE = "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n"

CASES = {
    "missing image field": ("resolution: 0.05\norigin: [0, 0, 0]\n", GOOD_PGM, "missing field 'image'"),
    "missing resolution": ("image: m.pgm\norigin: [0, 0, 0]\n", GOOD_PGM, "missing field 'resolution'"),
    "missing origin": ("image: m.pgm\nresolution: 0.05\n", GOOD_PGM, "missing field 'origin'"),
    "not a mapping": ("- image\n- m.pgm\n", GOOD_PGM, "must be a mapping"),
    "scalar yaml": ("just text\n", GOOD_PGM, "must be a mapping"),
    "broken yaml": ("image: [unclosed\n", GOOD_PGM, "cannot read map YAML"),
    "resolution zero": ("image: m.pgm\nresolution: 0\norigin: [0, 0, 0]\n", GOOD_PGM, "'resolution' must be a number > 0"),
    "resolution negative": ("image: m.pgm\nresolution: -1\norigin: [0, 0, 0]\n", GOOD_PGM, "'resolution'"),
    "resolution text": ("image: m.pgm\nresolution: fine\norigin: [0, 0, 0]\n", GOOD_PGM, "'resolution'"),
    "origin two numbers": ("image: m.pgm\nresolution: 0.05\norigin: [0, 0]\n", GOOD_PGM, "'origin' must be three numbers"),
    "origin text": ("image: m.pgm\nresolution: 0.05\norigin: [0, a, 0]\n", GOOD_PGM, "'origin'"),
    "occupied above 1": (BASE + "occupied_thresh: 1.5\n", GOOD_PGM, "'occupied_thresh' must lie in [0, 1]"),
    "free below 0": (BASE + "free_thresh: -0.1\n", GOOD_PGM, "'free_thresh' must lie in [0, 1]"),
    "free >= occupied": (BASE + "free_thresh: 0.7\noccupied_thresh: 0.6\n", GOOD_PGM, "must be smaller than occupied_thresh"),
    "unknown mode": (BASE + "mode: fancy\n", GOOD_PGM, "'mode' must be one of trinary, scale, raw"),
    "bad negate": (BASE + "negate: 2\n", GOOD_PGM, "'negate' must be 0 or 1"),
    "missing image file": (BASE, None, "map image not found"),
    "truncated pgm": (BASE, b"P5\n3 2\n255\n" + bytes(4), "truncated PGM"),
    "truncated pgm header": (BASE, b"P5\n3", "corrupt PGM header"),
    "ascii pgm short": (BASE, b"P2\n3 2\n255\n0 1 2\n", "truncated PGM"),
    "pgm above maxval": (BASE, b"P2\n1 1\n10\n11\n", "above maxval"),
    "zero-size pgm": (BASE, b"P5\n0 0\n255\n", "zero-size image"),
    "empty image file": (BASE, b"", "empty map image file"),
    "not an image": (BASE, b"hello, I am not a picture", "unsupported or corrupt map image"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_is_one_clear_line(tmp_path, case, capsys):
    yaml_text, image, expect = CASES[case]
    y = make(tmp_path, yaml_text, image)
    with pytest.raises(og.MapError) as info:
        og.load_map(y)
    msg = str(info.value)
    assert expect in msg
    assert "\n" not in msg
    culprit = "m.pgm" if image is not GOOD_PGM else "m.yaml"
    assert culprit in msg
    # The CLI prints the same line and exits 1.
    assert main(["map-info", str(y)]) == 1
    err = capsys.readouterr().err
    assert err.strip().startswith("ogm2pgbm-jax: error:") and expect in err
    assert "Traceback" not in err


def _png(width=3, height=2, data=None, crc_ok=True, iend=True):
    import struct
    import zlib

    def chunk(t, d, ok=True):
        crc = zlib.crc32(t + d) & 0xFFFFFFFF
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", crc if ok else crc ^ 1)

    raw = data if data is not None else zlib.compress(b"".join(b"\x00" + bytes(width) for _ in range(height)))
    out = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
    out += chunk(b"IDAT", raw, crc_ok)
    return out + (chunk(b"IEND", b"") if iend else b"")


@pytest.mark.parametrize(
    "image, expect",
    [
        (_png()[:40], "truncated PNG"),
        (_png(iend=False), "no IEND"),
        (_png(crc_ok=False), "bad CRC"),
        (_png(data=b"garbage"), "does not decompress"),
        (_png(data=__import__("zlib").compress(b"\x00\x00")), "image data too short"),
        (_png(width=0, height=0), "zero-size image"),
    ],
)
def test_corrupt_png(tmp_path, image, expect):
    y = make(tmp_path, "image: m.png\nresolution: 0.05\norigin: [0, 0, 0]\n", image, name="m.png")
    with pytest.raises(og.MapError, match=expect) as info:
        og.load_map(y)
    assert "m.png" in str(info.value)


def test_missing_yaml(tmp_path, capsys):
    with pytest.raises(og.MapError, match="map YAML not found"):
        og.load_map(tmp_path / "nope.yaml")
    assert main(["map-info", str(tmp_path / "nope.yaml")]) == 1


def test_cli_subprocess_exits_1_without_traceback(tmp_path):
    y = make(tmp_path, "image: m.pgm\nresolution: -2\norigin: [0, 0, 0]\n")
    proc = subprocess.run(
        [sys.executable, "-m", "ogm2pgbm_jax", "map-info", str(y)], capture_output=True, text=True
    )
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and str(y) in proc.stderr


def test_unreadable_image(tmp_path):
    y = make(tmp_path, BASE)
    (tmp_path / "m.pgm").unlink()
    (tmp_path / "m.pgm").mkdir()  # a folder where the image should be
    with pytest.raises(og.MapError, match="m.pgm"):
        og.load_map(y)


def test_inputs_untouched_and_nothing_written_on_failure(tmp_path):
    y = make(tmp_path, "image: m.pgm\nresolution: 0\norigin: [0, 0, 0]\n")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    with pytest.raises(og.MapError):
        og.load_map(y)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


yaml_values = st.recursive(
    st.none() | st.booleans() | st.integers(-5, 5) | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=10,
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.dictionaries(
        st.sampled_from(["image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode", "x"]),
        yaml_values,
        max_size=8,
    ),
    st.binary(max_size=200),
)
def test_fuzz_yaml_and_image_only_raise_map_error(tmp_path, meta, image):
    import yaml

    (tmp_path / "m.pgm").write_bytes(image)
    if "image" in meta and meta["image"] is not None:
        meta = {**meta, "image": "m.pgm"} if np.random.default_rng(len(image)).random() < 0.7 else meta
    y = tmp_path / "m.yaml"
    y.write_text(yaml.safe_dump(meta))
    try:
        og.load_map(y)
    except og.MapError as exc:
        assert "\n" not in str(exc)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=300), st.sampled_from([b"", b"P5\n", b"P2\n", b"\x89PNG\r\n\x1a\n", b"P5\n4 4\n255\n"]))
def test_fuzz_random_bytes_only_raise_map_error(tmp_path, tail, head):
    (tmp_path / "m.pgm").write_bytes(head + tail)
    (tmp_path / "m.yaml").write_bytes(head + tail if len(tail) % 3 == 0 else BASE.encode())
    try:
        og.load_map(tmp_path / "m.yaml")
    except og.MapError as exc:
        assert "\n" not in str(exc)
