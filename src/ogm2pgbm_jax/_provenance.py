"""What code produced a result: the git revision and a digest of the package's sources.

In a checkout (an editable install) the revision is read from ``.git``; a package installed
with ``pip install .`` carries the revision of the checkout it was built from in
``_build_info.json`` (written by the build hook in ``setup.py``).  The source digest (the
package's ``.py`` and config files) tells two installs apart even without git.

Standard library only: the build hook imports this file before the package's dependencies
exist.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from pathlib import Path
from typing import Any

PACKAGE_DIR = Path(__file__).resolve().parent
BUILD_INFO = "_build_info.json"


def git_revision(start: str | os.PathLike | None = None) -> str | None:
    """The checkout's commit, read from ``.git`` (no git process), or None outside one."""
    here = Path(start or __file__).resolve()
    for d in [here, *here.parents]:
        g = d / ".git"
        if g.is_file():  # a worktree / submodule: "gitdir: PATH"
            try:
                g = (d / g.read_text().split(":", 1)[1].strip()).resolve()
            except (OSError, IndexError):
                return None
        if not g.is_dir():
            continue
        try:
            head = (g / "HEAD").read_text().strip()
            if not head.startswith("ref:"):
                return head
            ref = head.split(None, 1)[1]
            for base in (g, g / "commondir" if (g / "commondir").is_file() else None):
                if base is None:
                    continue
                if base.name == "commondir":
                    base = (g / base.read_text().strip()).resolve()
                if (base / ref).is_file():
                    return (base / ref).read_text().strip()
                packed = base / "packed-refs"
                if packed.is_file():
                    for line in packed.read_text().splitlines():
                        if line.endswith(" " + ref):
                            return line.split()[0]
        except OSError:
            return None
        return None
    return None


def build_info() -> dict[str, Any]:
    """What the build hook recorded (``{}`` for a checkout or a build without it)."""
    try:
        data = json.loads((PACKAGE_DIR / BUILD_INFO).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """SHA-256 (16 hex digits) of the package's ``.py`` and ``configs/*.yaml`` files."""
    h = hashlib.sha256()
    files = sorted([*PACKAGE_DIR.rglob("*.py"), *(PACKAGE_DIR / "configs").glob("*.yaml")])
    for path in files:
        h.update(path.relative_to(PACKAGE_DIR).as_posix().encode() + b"\0")
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def revision() -> dict[str, Any]:
    """``git_revision`` (None when neither the checkout nor the build knows it),
    ``revision_source`` (``"checkout"``, ``"build"`` or None) and ``source_sha256``."""
    rev, where = git_revision(PACKAGE_DIR), "checkout"
    if rev is None:
        rev, where = build_info().get("git_revision"), "build"
    return {"git_revision": rev, "revision_source": where if rev else None,
            "source_sha256": source_digest()}
