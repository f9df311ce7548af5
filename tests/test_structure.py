"""The package's layers (docs/architecture.md), checked on the source: no import circles among rotenv's modules,
the library never imports the application layer (the agents), no private name is imported from another
package, and modules stay small."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: import name -> folder of the packages the wheel installs (pyproject's package-dir)
PACKAGES = {"rotenv": ROOT / "rotenv", "rotenv.agents": ROOT / "agents"}
#: modules allowed over MAX_LINES, and why
LONG_MODULES = {
    "rotenv.metrics.physics": "one concept (exact convex-hull penetration depth by separating axes) whose parts "
                              "(hull, Gauss-map arcs, edge-edge axes, PenRate) only make sense together",
}
MAX_LINES = 450


def _modules() -> dict[str, Path]:
    out = {}
    for name, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            rel = path.relative_to(folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            out[".".join([name, *parts])] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[str, str, int]]:
    """(imported module, imported name or '', line) of every import in the module, function-level ones
    included (a lazy import still ties the two modules together)."""
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, "", node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            for a in node.names:
                sub = f"{base}.{a.name}"
                out.append((sub, "", node.lineno) if sub in MODULES else (base, a.name, node.lineno))
    return [(m, n, line) for m, n, line in out if m == "rotenv" or m.startswith("rotenv.")]


GRAPH = {name: sorted({m for m, _, _ in _imports(name, path) if m in MODULES and m != name})
         for name, path in MODULES.items()}


def _cycles(graph: dict[str, list[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, []):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _package(module: str) -> str:
    """The package a module belongs to for the layer rules: ``rotenv.depth`` for ``rotenv.depth.hf`` and for
    ``rotenv.depth`` itself, ``rotenv.agents`` for the agents, ``rotenv`` for the top-level modules."""
    parts = module.split(".")
    if parts[:2] == ["rotenv", "agents"]:
        return "rotenv.agents"
    path = MODULES.get(module)
    nested = len(parts) > 2 or (path is not None and path.name == "__init__.py" and len(parts) == 2)
    return ".".join(parts[:2]) if nested else "rotenv"


def test_the_module_walk_sees_the_package():
    assert {"rotenv.envs.rotation_env", "rotenv.agents.sweep", "rotenv.registry"} <= set(MODULES)
    assert "rotenv.envs.rotation_env" in GRAPH["rotenv.envs.franka"]


def test_cycle_finder_finds_a_planted_circle():
    assert _cycles({"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"]}) == [["a", "b", "c"]]
    assert _cycles({"a": ["b"], "b": []}) == []


def test_no_import_circles_among_rotenv_modules():
    assert _cycles(GRAPH) == []


def test_the_library_does_not_import_the_agents():
    """rotenv's library (everything but the command line) never imports the application layer."""
    bad = [f"{m} imports {d}" for m, deps in GRAPH.items() for d in deps
           if not m.startswith(("rotenv.agents", "rotenv.cli")) and d.startswith("rotenv.agents")]
    assert not bad


def test_no_private_name_is_imported_from_another_package():
    bad = []
    for name, path in MODULES.items():
        for mod, imported, line in _imports(name, path):
            private = imported.startswith("_") or mod.rpartition(".")[2].startswith("_")
            if private and _package(mod) != _package(name):
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {imported or mod} from {mod}")
    assert not bad


@pytest.mark.parametrize("name", sorted(MODULES))
def test_modules_stay_small(name):
    n = len(MODULES[name].read_text().splitlines())
    assert n <= MAX_LINES or name in LONG_MODULES, f"{name} has {n} lines (> {MAX_LINES}): split it by concept"
