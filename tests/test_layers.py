"""The bridge's application (bridgelift/'s modules) sits on top: nothing below imports it, no
import cycle passes through it, and its imports name their package absolutely.

Read from the sources, every import at any depth (a lazy import in a function too), each
folder as pyproject.toml's package-dir mapping installs it (master/ is bridgelift.master ...).
"""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"bridgelift": "bridgelift", "master": "bridgelift.master", "fmus": "bridgelift.fmus",
           "mechanics": "bridgelift.mechanics", "hydraulics": "bridgelift.hydraulics"}
#: bridgelift/'s modules under everything else: the package and Table 1 travel inside the FMUs.
BASE = {"bridgelift", "bridgelift.parameters"}


def _modules():
    """module name -> (source path, is a package's __init__)."""
    found = {}
    for folder, package in FOLDERS.items():
        for path in (ROOT / folder).glob("*.py"):
            found[package if path.stem == "__init__" else f"{package}.{path.stem}"] = path
    return found


def _imports(name, path, modules):
    """(modules of the project that module `name` imports, its relative imports' line numbers)."""
    package = name if path.stem == "__init__" else name.rpartition(".")[0]
    targets, relative = set(), []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                relative.append(node.lineno)
            base = package.split(".")[:len(package.split(".")) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            names = ([module] if node.module else []) + [f"{module}.{a.name}" for a in node.names]
        else:
            continue
        for imported in names:
            while imported and imported not in modules:
                imported = imported.rpartition(".")[0]
            if imported and imported != name:
                targets.add(imported)
    return targets, relative


def _graph():
    modules = _modules()
    graph, relative = {}, {}
    for name, path in modules.items():
        graph[name], relative[name] = _imports(name, path, modules)
    return graph, relative


def _cycles(graph):
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while not component or v not in component:
                component.add(stack.pop())
            on_stack.difference_update(component)
            if len(component) > 1:
                found.append(component)

    for v in graph:
        if v not in index:
            visit(v)
    return found


def _application(graph):
    return {m for m in graph if m.count(".") == 1 and m.startswith("bridgelift.")
            and m.split(".")[1] not in FOLDERS and m not in BASE}


def test_the_reader_sees_the_imports_it_checks():
    graph, _ = _graph()
    assert {"bridgelift.api", "bridgelift.cli", "bridgelift.monitors", "bridgelift.master.runner"} <= set(graph)
    assert "bridgelift.master.runner" in graph["bridgelift.api"]          # absolute, across the mapping
    assert "bridgelift.master.results" in graph["bridgelift.master.runner"]  # relative, inside master/
    assert "bridgelift.fmus.build" in graph["bridgelift.cli"]                # lazy, in a function
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [{"a", "b", "c"}]


def test_nothing_below_the_application_imports_it():
    graph, _ = _graph()
    application = _application(graph)
    upward = sorted((m, t) for m, targets in graph.items() if m not in application
                    for t in targets & application)
    assert upward == []


def test_no_import_cycle_passes_through_the_application():
    graph, _ = _graph()
    application = _application(graph)
    assert [sorted(c) for c in _cycles(graph) if c & application] == []


def test_the_applications_imports_name_their_package():
    graph, relative = _graph()
    assert {m: relative[m] for m in sorted(_application(graph) | BASE) if relative[m]} == {}
