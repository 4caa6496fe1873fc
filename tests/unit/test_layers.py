"""The package's layers import only downward: every import in every module, function-level ones included.

A unit is a first-level subpackage (``serow_lcd/io/``) or a top-level module (``serow_lcd/robot.py``) of the
package. Units in one layer never import each other; a unit imports only units of lower layers. The root
``serow_lcd/__init__.py`` is the facade (``serow_lcd.run``) and may reach any layer lazily. docs/architecture.md
draws the same map.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[2] / "serow_lcd"

LAYERS = [
    {"errors"},                                                     # the error types every layer raises
    {"geometry", "results", "jit"},                                 # maths, constants; result types; compute back ends
    {"log", "robot", "options"},                                    # the Log type; the robot model and its config; options
    {"io", "faults"},                                               # files to and from a Log; faults injected into one
    {"contact", "estimation", "evaluation", "sim", "diagnostics"},  # the domain packages, independent of each other
    {"pipeline"},                                                   # orchestration: read, estimate, score, write
    {"cli"},                                                        # argument parsing only
    {"__main__"},                                                   # python -m serow_lcd
]
LAYER_OF = {u: i for i, layer in enumerate(LAYERS) for u in layer}


def _module_name(path: Path, pkg: Path = PKG) -> str:
    rel = path.relative_to(pkg.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _unit(module: str, pkg: Path = PKG) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == pkg.name else None


def _imports(path: Path, pkg: Path = PKG):
    """(line, imported module) for every import statement in the file, at any depth."""
    mod = _module_name(path, pkg)
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = mod.split(".")
                base = base[: len(base) - node.level + (1 if is_pkg else 0)]
                name = ".".join(base + ([node.module] if node.module else []))
                yield node.lineno, name
                if not node.module:  # "from .. import geometry": the names are modules
                    for a in node.names:
                        yield node.lineno, f"{name}.{a.name}"
            elif node.module:
                yield node.lineno, node.module
                for a in node.names:
                    yield node.lineno, f"{node.module}.{a.name}"


def _edges(pkg: Path = PKG):
    for path in sorted(pkg.rglob("*.py")):
        src = _unit(_module_name(path, pkg), pkg)
        if src is None:  # the root __init__: the facade
            continue
        for line, target in _imports(path, pkg):
            dst = _unit(target, pkg)
            if dst is not None and dst != src:
                yield path.relative_to(pkg.parent), line, src, dst


def test_every_unit_has_a_layer():
    units = {p.stem if p.is_file() else p.name for p in PKG.iterdir()
             if (p.is_file() and p.suffix == ".py" and p.name != "__init__.py") or (p / "__init__.py").is_file()}
    missing = sorted(units - set(LAYER_OF))
    assert not missing, f"place these units in a layer of tests/unit/test_layers.py and docs/architecture.md: {missing}"


def test_imports_run_only_downward():
    bad = [f"{f}:{line}: {src} (layer {LAYER_OF.get(src)}) imports {dst} (layer {LAYER_OF.get(dst)})"
           for f, line, src, dst in _edges() if dst in LAYER_OF and LAYER_OF[dst] >= LAYER_OF.get(src, -1)]
    assert not bad, "upward or sideways imports:\n" + "\n".join(bad)


def test_no_cycles_between_units():
    graph: dict[str, set] = {}
    for _, _, src, dst in _edges():
        graph.setdefault(src, set()).add(dst)
    state: dict[str, int] = {}

    def visit(u, path):
        state[u] = 1
        for v in sorted(graph.get(u, ())):
            if state.get(v) == 1:
                pytest.fail("import cycle: " + " > ".join(path[path.index(v):] + [v]) if v in path else v)
            if state.get(v) is None:
                visit(v, path + [v])
        state[u] = 2

    for u in sorted(graph):
        if state.get(u) is None:
            visit(u, [u])


def test_the_checker_sees_function_level_and_relative_imports(tmp_path):
    """The scan itself can fail: function-level relative and absolute imports upward are found."""
    pkg = tmp_path / PKG.name
    for sub in ("estimation", "pipeline", "io"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "estimation" / "probe.py").write_text("def f():\n    from ..pipeline import run\n    return run\n")
    (pkg / "io" / "probe.py").write_text(f"def g():\n    import {PKG.name}.estimation.probe\n")
    found = {(s, d) for _, _, s, d in _edges(pkg)}
    assert found == {("estimation", "pipeline"), ("io", "estimation")}
