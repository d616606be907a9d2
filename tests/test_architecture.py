"""The package's layers: no package imports one above it, and the package graph has no cycle.

Every import statement of every module counts, those inside functions included (they are
there to keep ``ogm2pgbm-jax --help`` and ``import ogm2pgbm_jax`` light, never to dodge a
cycle).  Read from the source files with :mod:`ast`, independently of what Python has loaded.
"""

from __future__ import annotations

import ast
from pathlib import Path

import ogm2pgbm_jax

ROOT = Path(ogm2pgbm_jax.__file__).parent
PKG = ROOT.name

#: Bottom to top (ARCHITECTURE.md); a unit may import units of its own layer or below.
#: Inside one layer the graph must still be acyclic (checked below).
LAYERS = [
    {"errors", "_version", "_arrays", "_lazy", "_fileio", "_bag", "_sharding", "_provenance",
     "configfiles", "progress"},
    {"se2", "maps"},
    {"optim", "sensors", "bim"},
    {"pgbm", "align"},
    {"sim"},
    {"mapping", "localize"},
    {"filters"},
    {"gbl"},
    {"eval"},
    {"cli", "__main__"},
]
LAYER = {unit: i for i, units in enumerate(LAYERS) for unit in units}


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "<root>"


def import_edges() -> dict[tuple[str, str], list[str]]:
    """``{(importer unit, imported unit): ["module:line", ...]}`` over the whole package."""
    edges: dict[tuple[str, str], list[str]] = {}
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        parts = list(rel.parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        module = ".".join(parts)
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets: list[str] = []
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = parts if is_pkg else parts[:-1]
                    base = base[:len(base) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                if target == PKG:      # from ogm2pgbm_jax import x / from .. import x
                    targets += [f"{PKG}.{a.name}" for a in node.names]
                elif target.startswith(PKG + "."):
                    targets.append(target)
            elif isinstance(node, ast.Import):
                targets += [a.name for a in node.names if a.name.startswith(PKG + ".")]
            for target in targets:
                a, b = _unit(module), _unit(target)
                if a != b:
                    edges.setdefault((a, b), []).append(f"{module}:{node.lineno}")
    return edges


def test_every_unit_has_a_layer():
    units = {p.stem if p.is_file() else p.name for p in ROOT.iterdir()
             if (p.suffix == ".py" and p.stem != "__init__") or (p / "__init__.py").exists()}
    assert units - set(LAYER) == set()


def test_no_package_imports_one_above_it_or_the_root():
    upward = [f"{a} -> {b} ({', '.join(where)})" for (a, b), where in import_edges().items()
              if a != "<root>" and LAYER.get(b, len(LAYERS)) > LAYER[a]]
    assert upward == []


def test_the_package_graph_has_no_cycle():
    graph: dict[str, set[str]] = {}
    for a, b in import_edges():
        graph.setdefault(a, set()).add(b)
    # Depth-first search with colours: a grey node reached again closes a cycle.
    colour: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, path: list[str]) -> None:
        colour[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if colour.get(nxt) == 1:
                cycles.append(path[path.index(nxt):] + [nxt])
            elif nxt not in colour:
                visit(nxt, path + [nxt])
        colour[node] = 2

    for node in sorted(graph):
        if node not in colour:
            visit(node, [node])
    assert cycles == []


def test_the_checker_sees_function_level_and_relative_imports():
    # The parser on a known module: ogm2pgbm_jax.gbl.run imports the localize layer inside
    # functions only, and filters at module level through a relative import.
    edges = import_edges()
    where = edges[("gbl", "localize")]
    assert any(w.startswith("ogm2pgbm_jax.gbl.run:") for w in where)
    assert ("filters", "localize") in edges and ("localize", "filters") not in edges
