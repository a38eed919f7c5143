"""The packages' import graph: ``raster`` <- ``parallax`` <- ``renderer``, with no cycles.

Read from the source with :mod:`ast` (every ``import``, at module level or inside a function), so an
import hidden in a function body counts as much as one at the top.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAYERS = ("raster", "parallax", "renderer")  # each may import only the ones before it


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict:
    """Module name -> source path, for the .py and .pyx files of the three packages (a Cython
    kernel is a leaf: it holds no Python objects, so it imports no project module)."""
    out = {}
    for package in LAYERS:
        for path in sorted((ROOT / package).rglob("*")):
            if path.suffix in (".py", ".pyx") and "build" not in path.parts:
                out[_module_name(path)] = path
    return out


def _imports(name: str, path: Path, known: set) -> set:
    """The project modules that module ``name`` imports (resolved relative imports included)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            # "from pkg import mod" imports the submodule pkg.mod when there is one.
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for target in targets:
            while target and target not in known:  # "raster.io.x" -> the module "raster.io"
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def _graph() -> dict:
    modules = _modules()
    known = set(modules)
    return {name: _imports(name, path, known) if path.suffix == ".py" else set() for name, path in modules.items()}


def _cycle(graph: dict):
    """One import cycle as a list of modules, or None (iterative depth-first search)."""
    state = {}
    for start in sorted(graph):
        if state.get(start):
            continue
        stack = [(start, iter(sorted(graph[start])))]
        state[start] = 1
        path = [start]
        while stack:
            node, children = stack[-1]
            child = next(children, None)
            if child is None:
                state[node] = 2
                stack.pop()
                path.pop()
            elif state.get(child) == 1:
                return path[path.index(child):] + [child]
            elif not state.get(child):
                state[child] = 1
                stack.append((child, iter(sorted(graph[child]))))
                path.append(child)
    return None


def test_the_graph_reader_sees_relative_and_function_local_imports(tmp_path):
    source = "from . import b\n\ndef f():\n    from ..other import c\n    import raster.io\n"
    path = tmp_path / "pkg" / "sub" / "a.py"
    path.parent.mkdir(parents=True)
    path.write_text(source)
    known = {"pkg.sub.a", "pkg.sub.b", "pkg.other", "pkg.other.c", "raster.io"}
    global ROOT
    old, ROOT = ROOT, tmp_path
    try:
        assert _imports("pkg.sub.a", path, known) == {"pkg.sub.b", "pkg.other.c", "raster.io"}
    finally:
        ROOT = old
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_no_package_imports_a_later_layer():
    graph = _graph()
    assert "renderer.pipeline" in graph and "raster.rasterizer" in graph  # the walk found the packages
    upward = []
    for name, targets in graph.items():
        layer = LAYERS.index(name.split(".")[0])
        for target in targets:
            if LAYERS.index(target.split(".")[0]) > layer:
                upward.append(f"{name} imports {target}")
    assert not upward, "\n".join(sorted(upward))


@pytest.mark.parametrize("package", LAYERS)
def test_no_import_cycles(package):
    graph = _graph()
    sub = {n: {t for t in ts if t.split(".")[0] == package} for n, ts in graph.items() if n.split(".")[0] == package}
    # A package's __init__ re-exports its modules; an import of the package itself from inside it is
    # an edge to that __init__, and counts like any other.
    cycle = _cycle(sub)
    assert cycle is None, " -> ".join(cycle)


#: Third-party modules that may be imported inside a function, where they are used: each costs a
#: noticeable part of a second to import, which commands that never draw or decode should not pay.
LAZY_IMPORTS = ("matplotlib", "imageio", "PIL", "scipy",
                "dask", "distributed")  # the optional sweep extra: raster sweep --workers/--scheduler only


def _local_imports(path: Path) -> list:
    """``(line, module)`` of every import inside a function body of the file at ``path``."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for sub in ast.walk(node):
                if isinstance(sub, ast.Import):
                    found += [(sub.lineno, a.name) for a in sub.names]
                elif isinstance(sub, ast.ImportFrom):
                    found.append((sub.lineno, "." * sub.level + (sub.module or "")))
    return sorted(set(found))  # an import in a nested function is seen from both functions


def test_imports_sit_at_the_top_of_modules():
    """Function-local imports hide import cycles; only the lazy third-party ones are allowed."""
    hidden = []
    for path in _modules().values():
        if path.suffix != ".py":
            continue
        for line, module in _local_imports(path):
            if module.split(".")[0] not in LAZY_IMPORTS:
                hidden.append(f"{path.relative_to(ROOT)}:{line} imports {module} inside a function")
    assert not hidden, "\n".join(hidden)


def test_the_local_import_reader_sees_nested_imports(tmp_path):
    path = tmp_path / "m.py"
    path.write_text("import os\n\ndef f():\n    def g():\n        from . import x\n    import matplotlib\n")
    assert sorted(_local_imports(path)) == [(5, "."), (6, "matplotlib")]
