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


def unknown_name(name: Any, known: Any, where: str, what: str) -> ParameterError:
    """The one-line error for an unknown ``what`` called ``name`` (with the closest known
    name as a suggestion)."""
    import difflib

    known = sorted(str(k) for k in known)
    close = difflib.get_close_matches(str(name), known, n=1, cutoff=0.6)
    hint = f"; did you mean {close[0]!r}" if close else f"; expected one of {', '.join(known)}"
    return ParameterError(f"{where}: unknown {what} {name!r}{hint}")


def _coerce(value: Any, default: Any, name: str, where: str, what: str) -> Any:
    """``value`` as the type of the field's ``default`` (bool, int, float, str, a tuple of
    numbers of the same length, a nested dataclass from a mapping); ``None`` defaults take
    anything."""
    import dataclasses

    def bad() -> ParameterError:
        return ParameterError(f"{where}: {what} {name} must be like {default!r}, got {value!r}")

    if default is None:
        return tuple(value) if isinstance(value, list) else value
    if dataclasses.is_dataclass(default) and not isinstance(default, type):
        if isinstance(value, type(default)):
            return value
        if hasattr(type(default), "from_dict"):       # a class with its own spellings
            return type(default).from_dict(value, f"{where}: {name}")
        return from_mapping(type(default), value, f"{where}: {name}", f"{name} field")
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise bad()
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value:
            raise bad()
        return int(value)
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad()
        return float(value)
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or len(value) != len(default) or any(
                isinstance(x, bool) or not isinstance(x, (int, float)) for x in value):
            raise bad()
        return tuple(float(x) if isinstance(d, float) else x for x, d in zip(value, default))
    if isinstance(default, str):
        if not isinstance(value, str):
            raise bad()
        return value
    return value


def from_mapping(cls: Any, values: Any, where: str = "config", what: str = "field") -> Any:
    """The dataclass ``cls`` from a mapping of its field names, checked as every config of
    the package is: an unknown name is an error with the closest field as a suggestion, each
    value takes its field's type (from the default: bool, int, float, str, a tuple of the
    same length, a nested dataclass from a mapping), and the class's own range checks
    (``__post_init__``) speak with ``where`` in front.  Fields without a default take their
    value as given."""
    import dataclasses

    if not isinstance(values, dict):
        raise ParameterError(f"{where}: expected a mapping of {cls.__name__} fields, got "
                             f"{type(values).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    out: dict[str, Any] = {}
    for name, value in values.items():
        if name not in fields:
            raise unknown_name(name, fields, where, what)
        f = fields[name]
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            out[name] = value
            continue
        out[name] = _coerce(value, default, name, where, what)
    try:
        return cls(**out)
    except ParameterError as e:
        text = str(e)
        raise ParameterError(text if text.startswith(where) else f"{where}: {text}") from None
    except TypeError as e:
        raise ParameterError(f"{where}: {e}") from None
