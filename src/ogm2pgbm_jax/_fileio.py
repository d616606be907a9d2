"""Atomic file output: write to a temporary file beside the target, then rename.

A failure half-way never leaves a half-written file under the target name, and an
existing file at that name stays as it was until the new one is complete.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from .errors import ParameterError


def check_output_dir(path: str | os.PathLike, what: str = "output folder") -> Path:
    """Fail before any work when ``path`` cannot be an output folder: an existing file, a
    file among its parents, or a parent that cannot be written.  Creates nothing."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ParameterError(f"{what} {path} is an existing file; give a folder (-o)")
    probe = path
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise ParameterError(f"cannot create {what} {path}: {probe} is a file")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ParameterError(f"cannot write {what} {path}: {probe} is not writable")
    return path


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file next to ``path``; on success rename it onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file private (0600); give it the mode a plain open() would.
        os.chmod(tmp, 0o666 & ~_umask())
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    with atomic_write(path, "wb") as f:
        f.write(data)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))
