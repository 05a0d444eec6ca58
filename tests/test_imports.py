"""The import graph of the repository's packages: no cycle, and the library imports no scripts.

Read from the sources with `ast` (nothing is imported): every ``import`` and ``from ... import``,
at module level or inside a function, is an edge from its module to the in-repo module it names
(``from pkg import name`` names ``pkg.name`` where that is a module, else ``pkg``). Importing
``a.b.c`` also runs the packages ``a`` and ``a.b``: those count as edges too, except for a module
inside that package (Python initialises a package before its modules).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pghrl_jax", "experiments", "benchmarks")
LIBRARY = "pghrl_jax"


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def _graph(modules: dict[str, Path]) -> dict[str, dict[str, int]]:
    """module -> {imported in-repo module: line of the first such import}."""

    def in_repo(name: str) -> str | None:
        while name not in modules and "." in name:
            name = name.rsplit(".", 1)[0]
        return name if name in modules else None

    graph = {}
    for module, path in modules.items():
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        edges: dict[str, int] = {}
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from the package, up level - 1
                    up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join(up + ([base] if base else []))
                names = [
                    f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                    for a in node.names
                ]
            else:
                continue
            for name in names:
                target = in_repo(name)
                if target is None:
                    continue
                parts = target.split(".")
                implied = [".".join(parts[:i]) for i in range(1, len(parts))]
                for t in [p for p in implied if not module.startswith(p + ".")] + [target]:
                    if t != module and t in modules:
                        edges.setdefault(t, node.lineno)
        graph[module] = edges
    return graph


def _find_cycle(graph: dict[str, dict[str, int]]) -> list[str] | None:
    """One cycle as [m0, m1, ..., m0], or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                return path[path.index(n) :] + [n]
            if n not in state:
                found = visit(n)
                if found:
                    return found
        path.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def test_the_import_graph_has_no_cycle():
    modules = _modules()
    graph = _graph(modules)
    assert "pghrl_jax.envs.mico" in graph and graph["pghrl_jax.envs.mico"]  # the parse works
    cycle = _find_cycle(graph)
    if cycle:
        steps = [
            f"{a} -> {b} ({modules[a].relative_to(ROOT)}:{graph[a][b]})"
            for a, b in zip(cycle, cycle[1:])
        ]
        print("import cycle:\n  " + "\n  ".join(steps))
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_library_imports_no_experiments_or_benchmarks():
    graph = _graph(_modules())
    bad = [
        f"{m} -> {t}"
        for m, targets in graph.items()
        if m.split(".")[0] == LIBRARY
        for t in targets
        if t.split(".")[0] != LIBRARY
    ]
    assert not bad, bad


def test_a_cycle_is_found_and_named():
    graph = {"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3}, "d": {"a": 4}}
    assert _find_cycle(graph) == ["a", "b", "c", "a"]
    assert _find_cycle({"a": {"b": 1}, "b": {}}) is None


def test_only_the_brax_modules_and_their_tests_import_brax():
    """Brax is an optional extra (``.[brax]``; CI installs ``.[dev]``): the rest of the library,
    the scripts and the other tests must run without it. The sweep's Brax learner imports it
    inside its functions only, so the sweep (which imports the learner lazily) and its checks run
    without Brax."""
    adapter = ROOT / "pghrl_jax" / "brax_env.py"
    learner = ROOT / "experiments" / "brax_learner.py"
    allowed = {
        adapter,
        learner,
        ROOT / "tests" / "test_brax.py",
        ROOT / "tests" / "test_brax_learner.py",
    }
    found = []
    for folder in PACKAGES + ("tests",):
        for path in sorted((ROOT / folder).rglob("*.py")):
            tree = ast.parse(path.read_text(), str(path))
            top_level = {id(node) for node in tree.body}
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and not node.level:
                    names = [node.module or ""]
                else:
                    continue
                brax = any(n.split(".")[0] == "brax" or n == "pghrl_jax.brax_env" for n in names)
                local_only = path == learner and id(node) not in top_level
                if brax and path not in allowed - {learner} and not local_only:
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not found, found
