"""No import cycle inside the rili package, read from the source (ast), not by importing it."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Deferred imports allowed to close a cycle: none (Agent.load resolves ``pretrained:NAME`` with rili/model_paths.py,
# which imports no agent).
KNOWN_DEFERRED: set[tuple[str, str]] = set()


def modules() -> dict[str, tuple[Path, bool]]:
    """Every module of rili by its dotted name: its file and whether it is a package's ``__init__``."""
    found = {}
    for path in sorted((ROOT / "rili").rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        package = parts[-1] == "__init__"
        found[".".join(parts[:-1] if package else parts)] = (path, package)
    return found


def imports(body: list[ast.stmt], deferred: bool):
    """The import statements of ``body``: at module level (in ``if``, ``try``, ``with`` blocks too, not under ``if
    TYPE_CHECKING``), and with ``deferred`` also those inside functions and classes."""
    for node in body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
            continue
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            yield from imports(node.orelse, deferred)
            continue
        if not deferred and isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            continue
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.stmt):
                yield from imports([child], deferred)
            elif isinstance(child, ast.excepthandler):
                yield from imports(child.body, deferred)


def import_graph(deferred: bool) -> dict[str, set[str]]:
    """Which rili modules each rili module imports: ``import a.b`` and ``from a import b`` name the module ``a.b``
    where it is one, ``from a.b import name`` the module ``a.b``."""
    mods = modules()
    graph: dict[str, set[str]] = {name: set() for name in mods}
    for name, (path, package) in mods.items():
        base = name.split(".") if package else name.split(".")[:-1]
        for node in imports(ast.parse(path.read_text()).body, deferred):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                module = node.module or ""
                if node.level:  # relative: from its package, one level up per extra dot
                    module = ".".join(base[:len(base) - node.level + 1] + ([module] if module else []))
                targets = [f"{module}.{a.name}" if f"{module}.{a.name}" in mods else module for a in node.names]
            for target in targets:
                while target and target not in mods:  # rili.envs.make: the module rili.envs
                    target = target.rpartition(".")[0]
                if target and target != name and (name, target) not in (KNOWN_DEFERRED if deferred else set()):
                    graph[name].add(target)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_graph_is_read_from_the_source():
    graph = import_graph(deferred=True)
    assert "rili.agents.transfer" in graph and "rili.agents.agent" in graph["rili.agents.transfer"]
    assert "rili.agents.config" in graph["rili.agents.agent"]  # a module-level import
    assert "rili.agents.transfer" in graph["rili.app.learner"]
    assert "rili.agents.bank" in graph["rili.agents.transfer"]
    assert "rili.model_paths" in graph["rili.agents.agent"]  # a deferred import, read too
    assert "rili.model_paths" not in import_graph(deferred=False)["rili.agents.agent"]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycle_at_module_level():
    assert cycles(import_graph(deferred=False)) == []


def test_no_import_cycle_through_deferred_imports_either():
    """An import inside a function hides a cycle from Python, not from the design: rili.agents.adapt imports
    rili.agents.transfer, so transfer must not import adapt back (it did for its removed policy arm)."""
    assert cycles(import_graph(deferred=True)) == []
