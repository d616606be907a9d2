"""The README's Python blocks run as pasted: all of them, in order, in a fresh interpreter in
an empty folder (what a new user does), and the two commands it starts with are the ones CI
and the package define."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def python_blocks() -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", README, re.S | re.M)


def test_readme_starts_with_the_install_and_test_commands():
    first = re.search(r"```bash\n(.*?)```", README, re.S).group(1).strip().splitlines()
    assert first == ["pip install . && ogm2pgbm-jax reproduce -o results",
                     'pip install ".[test]" && python -m pytest -q']
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert "python -m pytest -q" in ci and '.[test]' in ci


def test_every_python_block_runs_as_pasted(tmp_path):
    blocks = python_blocks()
    assert len(blocks) >= 5
    script = "\n".join(f"# --- README block {i + 1}\n{b}" for i, b in enumerate(blocks))
    (tmp_path / "readme.py").write_text(script, encoding="utf-8")
    r = subprocess.run([sys.executable, "-W", "error::DeprecationWarning:ogm2pgbm_jax",
                        "readme.py"], cwd=tmp_path, capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, r.stderr[-3000:]
    # What the blocks say they write is there.
    for name in ("map.yaml", "copy.pgm", "office.ifc", "maps/storeys.json", "office.pgbm",
                 "office.pbstream", "office.bag", "seq/meta.yaml", "seq/world.yaml"):
        assert (tmp_path / name).exists(), name
    assert "successful, RMSE" in r.stdout
