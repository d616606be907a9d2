"""Independent reference of ROS 1 map_server's image_loader.cpp pixel rules.

Decodes with OpenCV (not the package's own PGM reader) and applies the rules pixel by pixel
as the C++ loop does, vectorised only over the image: mean of channels (alpha included in
trinary mode), negate, thresholds, scale formula, raw values, row flip.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import yaml


def load_ref(yaml_path: Path):
    meta = yaml.safe_load(Path(yaml_path).read_text())
    img_path = Path(meta["image"])
    if not img_path.is_absolute():
        img_path = Path(yaml_path).parent / img_path
    img = cv2.imread(str(img_path), cv2.IMREAD_UNCHANGED)
    assert img is not None, img_path
    if img.ndim == 2:
        img = img[:, :, None]
    mode = meta.get("mode", "trinary")
    negate = int(meta.get("negate", 0))
    occ_th = float(meta.get("occupied_thresh", 0.65))
    free_th = float(meta.get("free_thresh", 0.196))
    h, w, n = img.shape
    has_alpha = n in (2, 4)
    if n == 2:  # SDL hands grey+alpha over as RGBA
        img = np.concatenate([img[:, :, :1]] * 3 + [img[:, :, 1:]], axis=2)
        n = 4
    avg_channels = n if (mode == "trinary" or not has_alpha) else n - 1
    out = np.zeros((h, w), np.int16)
    for j in range(h):
        row = img[j].astype(np.float64)
        color_avg = row[:, :avg_channels].sum(axis=1) / avg_channels
        alpha = row[:, -1] if has_alpha else np.full(w, 255.0)
        if negate:
            color_avg = 255 - color_avg
        if mode == "raw":
            value = np.floor(color_avg)
            value = np.where((value >= 0) & (value <= 100), value, -1)
        else:
            occ = (255 - color_avg) / 255.0
            value = np.empty(w)
            for i in range(w):
                if occ[i] > occ_th:
                    value[i] = 100
                elif occ[i] < free_th:
                    value[i] = 0
                elif mode == "trinary" or alpha[i] < 1.0:
                    value[i] = -1
                else:
                    ratio = (occ[i] - free_th) / (occ_th - free_th)
                    value[i] = math.trunc(1 + 98 * ratio)
        out[h - j - 1] = value
    return out.astype(np.int8), float(meta["resolution"]), tuple(float(o) for o in meta["origin"])
