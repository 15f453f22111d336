"""The house rules of docs/architecture.md, checked on the source: which part may import which,
no import of another module's private name, and room sizes (modules and functions)."""

from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

import pytest
from conftest import REPO

#: Source folders and the import name each is installed under (pyproject's package-dir).
ROOTS = {"gisslip": "gisslip", "layers": "gisslip.layers", "viewer": "gisslip.viewer"}

#: Parts, by module name pattern (first match wins), in docs/architecture.md's order.
PARTS = [
    ("cli", r"gisslip\.cli(\..*)?"),
    ("viewer", r"gisslip\.viewer(\..*)?"),
    ("layers", r"gisslip\.layers(\..*)?"),
    ("thermal", r"gisslip\.thermal(\..*)?"),
    ("slip", r"gisslip\.slip(\..*)?"),
    ("base", r"gisslip\.(errors|crs|pose|_atomic|overwrite|limits|net|progress|memory|windows|cache|geoinput|solar_time"
             r"|layer|table_checks)"),
    ("io", r"gisslip\.(raster_io|raster_warp|vector_io|dtmcast|layer_raster|layer_vector)"),
    ("geometry", r"gisslip\.(footprint|slope)"),
    ("pipeline", r"gisslip\.(scene|match|riskmap|route|export|query|pipeline|samplegen|samplegen_files|run|testing"
                 r"|qgis_project|notebook)(\..*)?"),
    ("root", r"gisslip"),
]

#: What each part may import (besides itself and the package root, which loads nothing until asked: PEP 562).
MAY_IMPORT = {
    "base": {"base"},
    "io": {"base", "io"},
    "geometry": {"base", "io", "geometry"},
    "thermal": {"base", "thermal"},
    "slip": {"base", "slip"},
    "layers": {"base", "io", "layers"},
    "pipeline": {"base", "io", "geometry", "thermal", "slip", "layers", "pipeline"},
    "viewer": {"base", "io", "geometry", "thermal", "slip", "layers", "pipeline", "viewer"},
    "cli": {"base", "io", "geometry", "thermal", "slip", "layers", "pipeline", "viewer", "cli"},
    "root": {"base", "io", "geometry", "thermal", "slip", "layers", "pipeline"},
}

MAX_MODULE_CODE_LINES = 600
MAX_FUNCTION_LINES = 80


def _modules() -> dict[str, Path]:
    found = {}
    for folder, package in ROOTS.items():
        for path in sorted((REPO / folder).rglob("*.py")):
            parts = [p for p in path.relative_to(REPO / folder).with_suffix("").parts if p != "__init__"]
            found[".".join([package, *parts])] = path
    return found


MODULES = _modules()


def part_of(module: str) -> str:
    for part, pattern in PARTS:
        if re.fullmatch(pattern, module):
            return part
    raise AssertionError(f"{module} belongs to no part of docs/architecture.md: add it to PARTS")


def _imports(module: str, path: Path) -> list[tuple[str, list[str], int]]:
    """(module imported, names taken from it, line) for every gisslip import, relative ones resolved."""
    tree = ast.parse(path.read_text())
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    # names for type checkers only load nothing at run time
    typing_only = {id(n) for block in ast.walk(tree) if isinstance(block, ast.If)
                   and ast.unparse(block.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING")
                   for stmt in block.body for n in ast.walk(stmt)}
    out = []
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names if a.name.startswith("gisslip")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                target = f"{base}.{node.module}" if node.module else base
            else:
                target = node.module or ""
            if target.startswith("gisslip"):
                out.append((target, [a.name for a in node.names], node.lineno))
    return out


def _target_module(target: str, name: str) -> str:
    """``from pkg import name`` names a module when ``pkg.name`` is one."""
    return f"{target}.{name}" if f"{target}.{name}" in MODULES else target


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_follow_the_parts(module):
    part = part_of(module)
    wrong = []
    for target, names, line in _imports(module, MODULES[module]):
        for dep in {_target_module(target, n) for n in names} or {target}:
            dep_part = part_of(dep) if dep in MODULES else part_of(dep.rpartition(".")[0] or dep)
            if dep_part not in (part, "root") and dep_part not in MAY_IMPORT[part]:
                wrong.append(f"line {line}: {dep} ({dep_part})")
    assert not wrong, f"{module} ({part}) may import only {sorted(MAY_IMPORT[part])}: " + "; ".join(wrong)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_name_of_another_module(module):
    taken = []
    for target, names, line in _imports(module, MODULES[module]):
        if target == module:
            continue
        taken += [f"line {line}: {target}.{n}" for n in names if n.startswith("_") and not n.startswith("__")
                  and (_target_module(target, n) == target or not _same_package(module, f"{target}.{n}"))]
        if target.rpartition(".")[2].startswith("_") and not _same_package(module, target):
            taken.append(f"line {line}: module {target}")
    assert not taken, f"{module} imports private names: " + "; ".join(taken)


def _same_package(module: str, target: str) -> bool:
    """A package's own private modules (``gisslip.cli._options``) are for the package's modules."""
    return module.startswith(target.rpartition(".")[0] + ".")


def code_lines(source: str) -> int:
    """Lines holding code: no blanks, comments or docstrings."""
    tree = ast.parse(source)
    docstrings = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and body \
                and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                and isinstance(body[0].value.value, str):
            docstrings.update(range(body[0].lineno, body[0].end_lineno + 1))
    skip = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT, tokenize.ENDMARKER}
    lines = set()
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type not in skip:
            lines.update(n for n in range(token.start[0], token.end[0] + 1) if n not in docstrings)
    return len(lines)


def test_code_lines_counts_only_code():
    source = ('"""Doc\n\nstring."""\n\n# a comment\nx = 1  # trailing\n\n'
              'def f():\n    """Doc."""\n    return (1,\n            2)\n')
    assert code_lines(source) == 4


@pytest.mark.parametrize("module", sorted(MODULES))
def test_module_and_function_sizes(module):
    source = MODULES[module].read_text()
    assert code_lines(source) <= MAX_MODULE_CODE_LINES, f"{module}: {code_lines(source)} code lines"
    lines = source.splitlines()
    long = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = node.end_lineno - node.lineno + 1
            header = lines[node.lineno - 1] + (lines[node.lineno - 2] if node.lineno > 1 else "")
            if length > MAX_FUNCTION_LINES and "#" not in header:  # the reason is a comment beside the def
                long.append(f"{node.name} ({length} lines, line {node.lineno})")
    assert not long, f"{module}: over {MAX_FUNCTION_LINES} lines without a comment beside the def saying why: {long}"
