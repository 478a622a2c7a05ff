"""The layers of the package, checked on its source (compile, then solve).

    bridge/, operators/, panels/, unwrap, enforce, batch   Blender and files
    solve                                                  one island: compile, then solve
    constraints/                                           high-level constraints -> rows
    solvers/                                               rows and arrays -> layouts

Solvers never see a high-level constraint: they import nothing from the layers above them.
The constraint layer uses the solvers' row format (`solvers.rows`), their errors and their
geometry helpers only. Neither imports bpy, and Blender version checks live in compat.py.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "constrained_unwrap"
# what the constraint layer may use from solvers/: the row format, errors, geometry
CONSTRAINT_USES = {"rows", "errors", "mesh", "planar", "metrics", "curve_flow", "procrustes",
                   "geodesic"}
MAX_LINES = 120
MAX_PARAMETERS = 8


def _modules(folder: str):
    return sorted((ROOT / folder).glob("*.py"))


def _imports(path: Path) -> list[tuple[str, int]]:
    """(absolute dotted module, line) of every import in the file, at any depth."""
    rel = path.relative_to(ROOT).with_suffix("")
    package = [PACKAGE, *rel.parts[:-1]]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
                names = [mod] if node.module else [f"{mod}.{a.name}" for a in node.names]
                out += [(m, node.lineno) for m in names]
            else:
                out.append((node.module, node.lineno))
    return out


@pytest.mark.parametrize("folder", ["solvers", "constraints"])
def test_no_bpy_below_the_bridge(folder):
    found = [f"{p.name}:{line} {m}" for p in _modules(folder) for m, line in _imports(p)
             if m.split(".")[0] in ("bpy", "bmesh", "mathutils", "gpu")]
    assert not found, "\n".join(found)


def test_solvers_import_only_solvers_and_libraries():
    found = [f"{p.name}:{line} {m}" for p in _modules("solvers") for m, line in _imports(p)
             if m.startswith(PACKAGE + ".") and not m.startswith(PACKAGE + ".solvers")]
    assert not found, "\n".join(found)


def test_constraints_use_only_the_row_format_errors_and_geometry_of_solvers():
    found = []
    for p in _modules("constraints"):
        for m, line in _imports(p):
            if not m.startswith(PACKAGE + "."):
                continue
            parts = m.split(".")
            if parts[1] == "constraints":
                continue
            if parts[1] == "solvers" and len(parts) > 2 and parts[2] in CONSTRAINT_USES:
                continue
            found.append(f"{p.name}:{line} {m}")
    assert not found, "\n".join(found)


def test_no_solver_sees_a_constraint_type():
    """`c.type`, `.mode ==` and constraint type names as strings are the compiler's
    business; a solver reads rows and the facts `constraints.compile` records."""
    words = ('.type ==', '.type in', '"keep_region"', '"keep_shape"', '"rectangle"',
             'c.mode', 'c.hard')
    found = [f"{p.name}:{i} {line.strip()}" for p in _modules("solvers")
             for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
             if any(w in line for w in words)]
    assert not found, "\n".join(found)


def _functions(path: Path):
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            a = node.args
            params = [*a.posonlyargs, *a.args, *a.kwonlyargs]
            count = len(params) + bool(a.vararg) + bool(a.kwarg)
            if params and params[0].arg in ("self", "cls"):
                count -= 1
            yield node.name, node.lineno, node.end_lineno - node.lineno + 1, count


@pytest.mark.parametrize("folder", ["solvers", "constraints", "bridge"])
def test_small_functions(folder):
    found = [f"{p.name}:{line} {name}: {n} lines, {k} parameters"
             for p in _modules(folder) for name, line, n, k in _functions(p)
             if n > MAX_LINES or k > MAX_PARAMETERS]
    assert not found, "\n".join(found)


def test_version_checks_only_in_compat():
    found = [f"{p.relative_to(ROOT)}:{i}"
             for p in sorted(ROOT.glob("*.py")) + _modules("bridge") + _modules("operators")
             + _modules("panels") + _modules("solvers") + _modules("constraints")
             if p.name != "compat.py"
             for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
             if "bpy.app.version" in line]
    assert not found, "\n".join(found)
