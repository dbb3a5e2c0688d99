"""The package's shape: no import cycle between any two modules (a lazy import inside a function
counts too: it is still a cycle a reader has to untangle)."""

from __future__ import annotations

import grimp


def _cycles(graph: grimp.ImportGraph) -> list[tuple[str, ...]]:
    found = set()
    for module in graph.modules:
        for imported in graph.find_modules_directly_imported_by(module):
            chain = graph.find_shortest_chain(importer=imported, imported=module)
            if chain:
                found.add(tuple(sorted((module, imported))))
    return sorted(found)


def test_no_import_cycles():
    graph = grimp.build_graph("crossdomain", "calibration", cache_dir=None)
    assert _cycles(graph) == []


def test_the_cycle_finder_sees_a_cycle():
    graph = grimp.ImportGraph()
    for name in ("pkg", "pkg.a", "pkg.b", "pkg.c"):
        graph.add_module(name)
    graph.add_import(importer="pkg.a", imported="pkg.b")
    graph.add_import(importer="pkg.b", imported="pkg.c")
    graph.add_import(importer="pkg.c", imported="pkg.a")
    assert _cycles(graph) == [("pkg.a", "pkg.b"), ("pkg.a", "pkg.c"), ("pkg.b", "pkg.c")]
    graph.remove_import(importer="pkg.c", imported="pkg.a")
    assert _cycles(graph) == []


def test_no_function_over_100_lines_outside_compiled_kernels():
    """Orchestration reads as a page of named steps: def line to last line, docstring included,
    decorators not; numba kernels (``@njit`` and friends) are exempt."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    long = []
    for base in ("crossdomain", "calibration"):
        for path in sorted((root / base).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    jit = "jit" in ast.unparse(node.decorator_list) if node.decorator_list else False
                    length = node.end_lineno - node.lineno + 1
                    if not jit and length > 100:
                        long.append(f"{path.relative_to(root)}::{node.name} ({length} lines)")
    assert long == []
