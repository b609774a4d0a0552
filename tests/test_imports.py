"""The package's intra-package import graph has no import circle.

The graph is built with `ast` from the source files (nothing is imported), with two kinds of
edge, flagged separately: module-level imports (run when the importing module is imported) and
function-level imports (run when the function runs: the "lazy" imports that used to hide the
circles of issue 29, e.g. ``_cycle`` -> ``_forced.orbit`` -> ``_cycle``).

The rules (docs/api.md#import-layers):

- module-level imports form a DAG;
- the library (every module but the application layer: the public door ``jaxphase/__init__``,
  ``jaxphase.plot``, ``jaxphase.cli``, ``_gallery``, ``__main__``) has no circle even counting
  function-level imports: a lazy import that climbs back up is a circle too;
- a library module imports the application layer only where ``ALLOWED_UP`` says why.
"""

from __future__ import annotations

import ast
import functools
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent / "jaxphase"

#: Function-level imports from the library up into the application layer, with the reason.
#: The list may only shrink.
ALLOWED_UP: dict[tuple[str, str], str] = {
    ("jaxphase._isochron", "jaxphase.plot"): (
        "PhaseMap.plot(): a convenience method that calls the public plotting module, so that "
        "matplotlib is not imported until a map is drawn"
    ),
}

APP_LAYER = ("jaxphase.plot", "jaxphase.cli", "jaxphase._gallery", "jaxphase.__main__")


def _is_app(mod: str) -> bool:
    return mod == "jaxphase" or any(mod == a or mod.startswith(a + ".") for a in APP_LAYER)


def _module_name(path: pathlib.Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _resolve(importer: str, is_pkg: bool, node, files) -> set[str]:
    """The jaxphase modules an import statement loads: its module, and for ``from pkg import
    name`` also ``pkg.name`` where that is a module. ``from . import _config`` (every name a
    submodule) does not count as importing the package itself (it is already being imported);
    ``import jaxphase`` or ``from .. import find_limit_cycle`` does."""
    if isinstance(node, ast.Import):
        return {a.name for a in node.names if a.name.split(".")[0] == "jaxphase"} & set(files)
    if node.level:
        base = importer.split(".")
        if not is_pkg:
            base = base[:-1]
        base = base[: len(base) - (node.level - 1)]
        mod = ".".join(base + ([node.module] if node.module else []))
    else:
        mod = node.module or ""
    if mod.split(".")[0] != "jaxphase":
        return set()
    subs = {f"{mod}.{a.name}" for a in node.names} & set(files)
    if len(subs) == len(node.names):
        return subs
    return ({mod} | subs) & set(files)


@functools.lru_cache(maxsize=1)
def import_graph() -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """``(module_level, function_level)``: importer -> imported jaxphase modules."""
    files = {_module_name(p): p for p in ROOT.rglob("*.py")}
    top: dict[str, set[str]] = {m: set() for m in files}
    lazy: dict[str, set[str]] = {m: set() for m in files}

    def visit(node, mod, is_pkg, in_function):
        for child in ast.iter_child_nodes(node):
            func = in_function or isinstance(
                child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)
            )
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                targets = _resolve(mod, is_pkg, child, files) - {mod}
                (lazy if in_function else top)[mod].update(targets)
            visit(child, mod, is_pkg, func)

    for mod, path in files.items():
        tree = ast.parse(path.read_text(), str(path))
        visit(tree, mod, path.name == "__init__.py", False)
    # Importing a.b.c first imports a and a.b: a package's __init__ runs before its modules.
    for graph in (top, lazy):
        for mod in list(graph):
            for t in list(graph[mod]):
                parts = t.split(".")
                for i in range(2, len(parts)):
                    parent = ".".join(parts[:i])
                    if parent in files and not mod.startswith(parent + ".") and parent != mod:
                        graph[mod].add(parent)
    return top, lazy


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                strong(w)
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

    import sys

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10_000))
    try:
        for v in sorted(graph):
            if v not in index:
                strong(v)
    finally:
        sys.setrecursionlimit(limit)
    return out


def test_graph_sees_the_package():
    top, lazy = import_graph()
    assert "jaxphase._cycle.find" in top and "jaxphase._models.base" in top
    assert "jaxphase._models.base" in top["jaxphase._cycle.find"]
    # importing a module of a package first runs the package's __init__
    assert "jaxphase._cycle" in top["jaxphase._prc.base"]
    # the checker sees function-level imports (the CLI imports the package lazily) and a
    # package's __init__ re-exporting its modules
    assert "jaxphase" in lazy["jaxphase.cli.sweep"]
    assert "jaxphase._cycle" in top["jaxphase"]


def test_no_module_level_import_circle():
    top, _ = import_graph()
    circles = _cycles(top)
    assert not circles, f"module-level import circles: {circles}"


def test_no_library_circle_with_function_level_imports():
    top, lazy = import_graph()
    lib = {a: {b for b in top[a] | lazy[a] if not _is_app(b)} for a in top if not _is_app(a)}
    circles = _cycles(lib)
    assert not circles, f"import circles (module- and function-level imports): {circles}"


def test_library_does_not_import_the_application_layer():
    top, lazy = import_graph()
    up = sorted(
        (a, b)
        for a in top
        if not _is_app(a)
        for b in top[a] | lazy[a]
        if _is_app(b) and (a, b) not in ALLOWED_UP
    )
    assert not up, f"library modules importing jaxphase's door, plot or cli: {up}"


@pytest.mark.parametrize("pair", sorted(ALLOWED_UP))
def test_allowed_imports_still_exist(pair):
    _, lazy = import_graph()
    assert pair[1] in lazy[pair[0]], f"{pair} is no longer imported: drop it from ALLOWED_UP"


def test_cycle_detector_finds_a_circle():
    # the checker itself can fail: a planted circle is found, a DAG is not
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []
