import json
import math
import subprocess
import sys

import cv2
import numpy as np
import pytest
from conftest import shared_map_params
from reference.map_server_ref import load_ref

import ogm2pgbm_jax as og
from ogm2pgbm_jax.cli import main


def expected_counts(yaml_path):
    data, _, _ = load_ref(yaml_path)
    return {
        "free": int((data == 0).sum()),
        "occupied": int((data == 100).sum()),
        "unknown": int((data == -1).sum()),
        "other": int(((data != 0) & (data != 100) & (data != -1)).sum()),
    }


def run_json(capsys, path):
    assert main(["map-info", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("path", shared_map_params())
def test_map_info_json_on_shared_maps(capsys, path):
    info = run_json(capsys, path)
    assert info["cells"] == expected_counts(path)
    data, res, origin = load_ref(path)
    assert (info["height_cells"], info["width_cells"]) == data.shape
    assert info["resolution"] == res and info["origin"] == list(origin)
    assert math.isclose(info["width_m"], data.shape[1] * res)


def test_map_info_rgb_png_with_yaw(tmp_path, capsys):
    rng = np.random.default_rng(0)
    img = rng.choice(np.array([0, 254, 205], np.uint8), size=(30, 40, 1)).repeat(3, axis=2)
    img[5:8, 5:9] = (250, 10, 10)  # coloured pixels: mean 90 -> occupancy 0.65 -> unknown
    img[20, 30] = (255, 255, 0)  # mean 170 -> free? (255 - 170) / 255 = 0.33 -> unknown
    cv2.imwrite(str(tmp_path / "c.png"), img)
    yaw = 0.5
    (tmp_path / "c.yaml").write_text(
        f"image: c.png\nresolution: 0.1\norigin: [1.0, -2.0, {yaw}]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    info = run_json(capsys, tmp_path / "c.yaml")
    assert info["cells"] == expected_counts(tmp_path / "c.yaml")
    # Free-space bounds in metres: corners of the free cells, rotated by the origin yaw.
    data, _, _ = load_ref(tmp_path / "c.yaml")
    rows, cols = np.nonzero(data == 0)
    pts = []
    for r, c in zip(rows, cols):
        for dc in (0, 1):
            for dr in (0, 1):
                gx, gy = (c + dc) * 0.1, (r + dr) * 0.1
                pts.append((1.0 + math.cos(yaw) * gx - math.sin(yaw) * gy, -2.0 + math.sin(yaw) * gx + math.cos(yaw) * gy))
    pts = np.array(pts)
    b = info["free_bbox_m"]
    assert np.allclose([b["x_min"], b["x_max"], b["y_min"], b["y_max"]],
                       [pts[:, 0].min(), pts[:, 0].max(), pts[:, 1].min(), pts[:, 1].max()])
    assert info["free_bbox_cells"] == {"row_min": int(rows.min()), "row_max": int(rows.max()),
                                       "col_min": int(cols.min()), "col_max": int(cols.max())}


def test_map_info_text(tmp_path, capsys):
    og.save_map(og.builtin_map(0.1), tmp_path / "b.yaml")
    assert main(["map-info", str(tmp_path / "b.yaml")]) == 0
    out = capsys.readouterr().out
    assert "320 x 200 cells" in out and "resolution  0.1 m/cell" in out


def test_every_subcommand_has_help():
    for cmd in ([], ["map-info"], ["demo"]):
        proc = subprocess.run([sys.executable, "-m", "ogm2pgbm_jax", *cmd, "--help"],
                              capture_output=True, text=True)
        assert proc.returncode == 0 and "usage:" in proc.stdout
        assert len(proc.stdout) > 200


def test_demo_writes_its_files(tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "-o", str(out), "--poses", "5", "--beams", "90"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["num_scans"] == 5 and summary["num_beams"] == 90
    scans = np.load(out / "scans.npz")
    assert scans["ranges"].shape == (5, 90)
    # The default building: the synthetic office, IFC -> merged storey map.
    merged = og.load_map(out / "storeys" / "merged.yaml")
    assert og.load_map(out / "map.yaml") == merged
    assert (out / "preview.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    pgbm = og.load_pgbm(out / "map.pgbm")
    assert pgbm.num_nodes == summary["pgbm"]["nodes"] > 0
    for name in ("map.pbstream", "map.bag", "pgbm.png", "synthetic_office.ifc"):
        assert (out / name).stat().st_size > 0
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temp files left


def test_demo_bad_parameters(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path / "d"), "--beams", "0"]) == 1
    assert "--beams" in capsys.readouterr().err
