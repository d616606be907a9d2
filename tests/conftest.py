from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"
sys.path.insert(0, str(ROOT / "tests"))
# The CLI keeps compiled kernels in ~/.cache; tests leave the home folder alone.
os.environ.setdefault("OGM2PGBM_JAX_CACHE", "0")

SHARED_MAPS = sorted((SHARED_DATA / "maps").glob("*/*.yaml")) if SHARED_DATA.exists() else []


def shared_map_params():
    """One pytest param per shared map, or a single skipped param when the data is absent."""
    if not SHARED_MAPS:
        return [pytest.param(None, marks=pytest.mark.skip(reason="../shared/data not present"))]
    return [pytest.param(p, id=p.parent.name + "/" + p.stem) for p in SHARED_MAPS]
