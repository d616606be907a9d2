"""The notebooks run top to bottom, importing only the package.

Their code cells are executed in order in one namespace with matplotlib's Agg backend (no
Jupyter kernel needed).  With ``OGM2PGBM_NOTEBOOK_FIGURES=DIR`` every figure a cell shows is
saved as ``DIR/<notebook>_<cell>_<k>.png``.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def run_notebook(path: Path, figures: Path | None = None) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nb = json.loads(path.read_text())
    namespace: dict = {"__name__": "__main__"}
    shown = []

    def show(*_, **__):
        for num in plt.get_fignums():
            fig = plt.figure(num)
            if figures is not None:
                figures.mkdir(parents=True, exist_ok=True)
                fig.savefig(figures / f"{path.stem}_{cell_no:02d}_{len(shown)}.png", dpi=90)
            shown.append(num)
        plt.close("all")

    real_show = plt.show
    plt.show = show
    try:
        for cell_no, cell in enumerate(nb["cells"]):
            if cell["cell_type"] != "code":
                continue
            source = "".join(cell["source"])
            for line in source.splitlines():
                stripped = line.strip()
                assert not stripped.startswith(("import tests", "from tests", "from conftest",
                                                "import conftest")), "notebooks import the package only"
            exec(compile(source, f"{path.name}[{cell_no}]", "exec"), namespace)
            show()
    finally:
        plt.show = real_show
        plt.close("all")
    namespace["__figures__"] = len(shown)
    return namespace


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_top_to_bottom(path, tmp_path, monkeypatch):
    out = os.environ.get("OGM2PGBM_NOTEBOOK_FIGURES")
    # Run in an empty folder with its own temp dir: whatever it leaves behind is seen.
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    monkeypatch.chdir(tmp_path)
    ns = run_notebook(path, Path(out) if out else None)
    assert ns["__figures__"] >= 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tmp"], "files left in the cwd"
    assert not list(scratch.iterdir()), "temporary files left behind"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_cells_have_unique_ids(path):
    # nbformat 4.5 requires a cell id (Jupyter warns MissingIDFieldWarning without one).
    nb = json.loads(path.read_text())
    assert (nb["nbformat"], nb["nbformat_minor"]) >= (4, 5)
    ids = [c.get("id") for c in nb["cells"]]
    assert all(isinstance(i, str) and 1 <= len(i) <= 64 for i in ids)
    assert len(set(ids)) == len(ids)


def test_there_are_notebooks():
    assert {p.stem for p in NOTEBOOKS} >= {"01_ifc_to_pgbm", "02_localization",
                                         "03_differentiable_alignment"}
