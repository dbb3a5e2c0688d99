"""The package's shape: no import cycle between any two modules (a lazy import inside a function
counts too: it is still a cycle a reader has to untangle)."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import grimp
import pytest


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


# ---- lazy names: one list (the __init__.pyi stub) for lazy_loader and for type checkers ----------

ROOT = Path(__file__).resolve().parents[1]
_PACKAGES = sorted(p.parent for base in ("crossdomain", "calibration") for p in (ROOT / base).rglob("__init__.py"))


def _stub_names(stub: Path) -> dict[str, str]:
    """``{name: module}`` of the ``from .module import name`` lines of a stub."""
    names = {}
    for node in ast.parse(stub.read_text()).body:
        if isinstance(node, ast.ImportFrom):
            assert node.level == 1 and node.module, f"{stub}: only `from .module import name` lines (lazy_loader)"
            names.update({alias.name: node.module for alias in node.names})
    return names


def _dotted(package_dir: Path) -> str:
    return ".".join(package_dir.relative_to(ROOT).parts)


def test_every_lazy_package_has_a_stub_that_lists_its_names():
    lazy = [p for p in _PACKAGES if "lazy_loader" in (p / "__init__.py").read_text()]
    assert len(lazy) >= 14
    for package_dir in lazy:
        stub = package_dir / "__init__.pyi"
        assert stub.is_file(), f"{stub} is missing: lazy_loader reads the names from it"
        names = _stub_names(stub)
        module = importlib.import_module(_dotted(package_dir))
        declared = ast.literal_eval(next(n.value for n in ast.parse(stub.read_text()).body
                                         if isinstance(n, ast.Assign) and n.targets[0].id == "__all__"))
        assert sorted(declared) == sorted(names) == sorted(set(module.__all__) - {"__version__"})
        for name, where in names.items():
            value = getattr(module, name)
            home = importlib.import_module(f"{module.__name__}.{where}")
            assert getattr(home, name) is value


def test_no_package_exports_without_a_stub():
    for package_dir in _PACKAGES:
        text = (package_dir / "__init__.py").read_text()
        if "def __getattr__" in text or "__getattr__," in text:
            assert (package_dir / "__init__.pyi").is_file(), f"{package_dir}: a lazy __getattr__ without a stub"


_MYPY_INI = """[mypy]
follow_imports = silent
ignore_missing_imports = True
[mypy-torch.*,torchvision.*,open3d.*,transformers.*,pycolmap.*,dask.*,distributed.*,scipy.*,sklearn.*,skimage.*,cv2.*,numba.*,laspy.*,pye57.*,plyfile.*,pyproj.*,tqdm.*,click.*,yaml.*,PIL.*,numpy.*,lazy_loader.*]
follow_imports = skip
"""


def test_a_type_checker_sees_every_lazy_name(tmp_path):
    mypy_api = pytest.importorskip("mypy.api", reason="mypy (the test extra) checks the stubs statically")
    lines, count = [], 0
    for package_dir in _PACKAGES:
        stub = package_dir / "__init__.pyi"
        if stub.is_file():
            package = _dotted(package_dir)
            lines.append(f"import {package}")
            for name in sorted(_stub_names(stub)):
                lines.append(f"_{count} = {package}.{name}")
                count += 1
    lines.append("crossdomain.no_such_name")  # the one error expected: the names are static, not Any
    (tmp_path / "uses.py").write_text("\n".join(lines) + "\n")
    (tmp_path / "mypy.ini").write_text(_MYPY_INI)
    out, err, _ = mypy_api.run(["--config-file", str(tmp_path / "mypy.ini"), "--cache-dir", str(tmp_path / "cache"),
                                "--no-error-summary", "--no-incremental", str(tmp_path / "uses.py")])
    errors = [line for line in out.splitlines() if ": error:" in line]
    assert len(errors) == 1 and 'has no attribute "no_such_name"' in errors[0], out + err
    assert count > 200


def test_every_public_function_and_class_has_a_runnable_example():
    """Each public function and class of a public module shows a doctest (``>>>``) in its
    docstring; the suite runs them (``--doctest-modules``). The CLI commands are documented by
    ``--help`` instead."""
    missing = []
    for base in ("crossdomain", "calibration"):
        for path in sorted((ROOT / base).rglob("*.py")):
            rel = path.relative_to(ROOT)
            if any(p.startswith("_") and p != "__init__.py" for p in rel.parts) or {"testing", "cli"} & set(rel.parts):
                continue
            for node in ast.parse(path.read_text()).body:
                if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
                    if ">>>" not in (ast.get_docstring(node) or ""):
                        missing.append(f"{rel}::{node.name}")
    assert missing == []
