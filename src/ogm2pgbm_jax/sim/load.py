"""Open any sequence file: a sequence directory, a ROS 1 / ROS 2 bag or a CARMEN log."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ..errors import ParameterError
from .bagio import read_sequence_bag
from .carmen import load_carmen
from .sequence import Sequence, load_sequence_dir

_CARMEN_SUFFIXES = (".log", ".clf", ".gz", ".txt")


def load_sequence(path: str | os.PathLike, **options: Any) -> Sequence:
    """Load a sequence from a sequence directory (``meta.yaml``), a ROS 1 ``.bag``, a ROS 2
    bag directory (``metadata.yaml``) or a CARMEN log (``.log``, ``.clf``, ``.gz``).

    ``options`` go to :func:`read_sequence_bag` (topic and frame names) or
    :func:`load_carmen` (``max_range``).
    """
    path = Path(path)
    if not path.exists():
        raise ParameterError(f"{path}: no such sequence, bag or log")
    if path.is_dir():
        if (path / "meta.yaml").is_file():
            if options:
                raise ParameterError(f"{path}: a sequence directory takes no options, got "
                                     f"{sorted(options)}")
            return load_sequence_dir(path)
        if (path / "metadata.yaml").is_file():
            return read_sequence_bag(path, **options)
        raise ParameterError(f"{path}: neither a sequence directory (meta.yaml) nor a ROS 2 bag "
                             "(metadata.yaml)")
    if path.suffix.lower() == ".bag":
        return read_sequence_bag(path, **options)
    if path.suffix.lower() in _CARMEN_SUFFIXES:
        return load_carmen(path, **options)
    raise ParameterError(f"{path}: unknown sequence format (expected a sequence directory, a "
                         ".bag, a ROS 2 bag directory or a CARMEN .log/.clf/.gz)")
