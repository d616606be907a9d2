"""The parameter files that ship with the package, found by name from anywhere.

``ogm2pgbm_jax/configs/*.yaml`` (the repository's ``configs/`` folder) is installed with the
package.  Every option or function that takes a config file also takes the name of one of
these, with or without ``.yaml``: ``--config amcl_paper``, ``og.amcl("amcl_paper")``,
``--gbl-config gbl_clutter``.  A file of that name in the working directory wins over the
built-in one (a path is always a path).  ``ogm2pgbm-jax configs`` lists them.

Each file starts with a comment block: its first line is the one-line description
(:func:`list_configs`), and a line ``# Use: ...`` names the option it goes with.

This module reads YAML only; it imports nothing heavy, so ``--help`` stays fast.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, NamedTuple

from .errors import ParameterError

CONFIG_DIR = Path(__file__).resolve().parent / "configs"


class ConfigFile(NamedTuple):
    """A built-in parameter file: its name, path, one-line description and use."""

    name: str
    path: Path
    description: str
    use: str


def config_names() -> list[str]:
    """Names of the built-in config files, sorted."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))


def config_path(config: str | os.PathLike, what: str = "config") -> Path:
    """The file ``config`` names: an existing path, else a built-in config of that name.

    Raises:
        ParameterError: neither exists (the message lists the built-in names).
    """
    path = Path(config)
    if path.is_file():
        return path
    if path.is_dir():
        raise ParameterError(f"{config}: is a folder, expected a {what} YAML file")
    text = os.fspath(config)
    if "/" not in text and os.sep not in text:
        stem = text[: -len(path.suffix)] if path.suffix in (".yaml", ".yml") else text
        builtin = CONFIG_DIR / f"{stem}.yaml"
        if builtin.is_file():
            return builtin
    raise ParameterError(
        f"{config}: {what} file not found, and no built-in config has that name (built-in: "
        f"{', '.join(config_names())}; `ogm2pgbm-jax configs` describes them)")


def _header(path: Path) -> tuple[str, str]:
    """(first line of the leading comment block, its ``Use:`` line)."""
    first, use = "", ""
    for raw in path.read_text(encoding="utf-8").splitlines():
        if not raw.startswith("#"):
            break
        text = raw.lstrip("#").strip()
        if text.lower().startswith("use:"):
            use = text[4:].strip()
        elif not first:
            first = text
    return first, use


def list_configs() -> list[ConfigFile]:
    """Every built-in config with its one-line description and the option it goes with."""
    out = []
    for name in config_names():
        path = CONFIG_DIR / f"{name}.yaml"
        description, use = _header(path)
        out.append(ConfigFile(name, path, description, use))
    return out


def read_config(config: str | os.PathLike, what: str = "config") -> tuple[Path, Any]:
    """(path, parsed YAML) of a config file or built-in name; one-line errors."""
    import yaml

    path = config_path(config, what)
    try:
        return path, yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ParameterError(f"{path}: not a readable YAML file ({first})") from None
