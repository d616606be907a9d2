"""Packages whose public names load on first use (PEP 562), so that ``ogm2pgbm-jax --help``
and ``import ogm2pgbm_jax`` do not pay for JAX, OpenCV and IfcOpenShell up front.

A package's ``__init__`` says which module holds each name it re-exports::

    __getattr__, __dir__ = lazy_exports(__name__, globals(), {
        ".pf": ["amcl", "gmcl"],       # from .pf import amcl, gmcl, on first use
    }, submodules=["pf", "runner"])    # the package's submodules, also on first use

The first access imports the module and caches the name in the package, so later ones are
plain attribute lookups; ``from package import name`` works as before.
"""

from __future__ import annotations

import importlib
from typing import Any, Callable


def lazy_exports(package: str, namespace: dict[str, Any], exports: dict[str, list[str]],
                 submodules: list[str] | tuple[str, ...] = ()
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package`` (whose module globals are
    ``namespace``): ``exports`` maps a module (relative to the package) to its names."""
    where = {name: module for module, names in exports.items() for name in names}
    subs = frozenset(submodules)

    def __getattr__(name: str) -> Any:
        if name in subs:
            value: Any = importlib.import_module(f".{name}", package)
        elif name in where:
            value = getattr(importlib.import_module(where[name], package), name)
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(where) | subs)

    return __getattr__, __dir__
