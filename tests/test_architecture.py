"""The house rules of docs/architecture.md, checked on the source: which part may import which,
no import of another module's private name, no attribute reach-in to one (``obj._x``), no
third-party private import, and room sizes (modules and functions)."""

from __future__ import annotations

import ast
import functools
import io
import itertools
import re
import tokenize
from collections.abc import Iterator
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
    ("base", r"gisslip\.(errors|crs|pose|_atomic|overwrite|limits|net|progress|memory|runlock|windows|cache|geoinput"
             r"|digest|solar_time|layer|table_checks|pds_table|floatbits)"),
    ("io", r"gisslip\.(raster_io|raster_warp|vector_io|dtmcast|pds3|layer_raster|layer_vector)"),
    ("geometry", r"gisslip\.(footprint|slope|rems_products)"),
    ("pipeline", r"gisslip\.(scene|match|riskmap|route|export|query|pipeline|samplegen|samplegen_files|run|testing"
                 r"|qgis_project|samplegen_rems|samplegen_products|scene_rems|notebook|history|drift|watch|incremental"
                 r"|scene_sols|site_conditions)(\..*)?"),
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
#: Span lines (``def`` to last line) a function may have; past it only a compiled kernel with a reason.
MAX_FUNCTION_LINES = 70
#: numba's compiling decorators: a kernel is one loop nest, a call per step would cost its speed.
KERNEL_DECORATORS = frozenset({"njit", "jit", "vectorize", "guvectorize"})
#: The reason a kernel is long, on its ``def`` line: ``# long: <at least three words>``.
LONG_REASON = re.compile(r"#\s*long:\s*(?P<reason>.*)$")


def _modules() -> dict[str, Path]:
    found = {}
    for folder, package in ROOTS.items():
        for path in sorted((REPO / folder).rglob("*.py")):
            parts = [p for p in path.relative_to(REPO / folder).with_suffix("").parts if p != "__init__"]
            found[".".join([package, *parts])] = path
    return found


MODULES = _modules()


@functools.cache
def _tree(module: str) -> ast.Module:
    """A module's syntax tree, parsed once for the tests that read it."""
    return ast.parse(MODULES[module].read_text())


def part_of(module: str) -> str:
    for part, pattern in PARTS:
        if re.fullmatch(pattern, module):
            return part
    raise AssertionError(f"{module} belongs to no part of docs/architecture.md: add it to PARTS")


def _imports(module: str, path: Path, *, typing_too: bool = False) -> list[tuple[str, list[str], int]]:
    """(module imported, names taken from it, line) for every gisslip import, relative ones resolved;
    those under ``if TYPE_CHECKING:`` only with ``typing_too``."""
    tree = ast.parse(path.read_text())
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    # names for type checkers only load nothing at run time
    typing_only = set() if typing_too else {
        id(n) for block in ast.walk(tree) if isinstance(block, ast.If)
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


def dependencies(module: str, path: Path) -> dict[str, int]:
    """Every gisslip module ``module`` imports -> the first line: at the top, inside functions
    (lazy), under ``if TYPE_CHECKING:`` (a type checker follows those), and the module names a
    module hands to ``importlib.import_module`` (a PEP 562 re-export). Naming the package root
    (``from gisslip import __version__``) loads nothing until asked, so it is no edge."""
    deps: dict[str, int] = {}
    for target, names, line in _imports(module, path, typing_too=True):
        for dep in {_target_module(target, n) for n in names} or {target}:
            if dep == "gisslip":
                continue
            dep = dep if dep in MODULES else dep.rpartition(".")[0]
            if dep in MODULES and dep != module:
                deps.setdefault(dep, line)
    tree = ast.parse(path.read_text())
    if any(isinstance(n, ast.Attribute) and n.attr == "import_module" for n in ast.walk(tree)):
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and node.value in MODULES and node.value != module:
                deps.setdefault(node.value, node.lineno)
    return deps


def import_cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative),
    each as one cycle through it: ``[a, b, ..., a]``."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, {})))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    components.append(_a_cycle_through(set(component), graph))
    return components


def _a_cycle_through(component: set[str], graph: dict[str, dict[str, int]]) -> list[str]:
    """A shortest path from the component's first module back to itself, inside the component."""
    start = min(component)
    paths = {start: [start]}
    queue = [start]
    while queue:
        node = queue.pop(0)
        for child in sorted(graph.get(node, {})):
            if child == start:
                return [*paths[node], start]
            if child in component and child not in paths:
                paths[child] = [*paths[node], child]
                queue.append(child)
    raise AssertionError(f"no cycle in {sorted(component)}")  # pragma: no cover - a component has one


def test_import_cycles_are_found():
    graph = {"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3, "d": 4}, "d": {}, "e": {"d": 5}, "f": {"g": 6}, "g": {"f": 7}}
    assert import_cycles(graph) == [["a", "b", "c", "a"], ["f", "g", "f"]]
    assert import_cycles({"a": {"b": 1}, "b": {}}) == []


def test_lazy_typing_and_importlib_imports_are_dependencies(tmp_path):
    path = tmp_path / "mod.py"
    path.write_text("from typing import TYPE_CHECKING\nimport importlib\nif TYPE_CHECKING:\n"
                    "    from gisslip.scene import Scene\n"
                    "def f():\n    from gisslip import __version__, route\n"
                    "    return importlib.import_module('gisslip.slope')\n")
    assert dependencies("gisslip.crs", path) == {"gisslip.scene": 4, "gisslip.route": 6, "gisslip.slope": 7}


def test_no_import_cycles():
    """Arrows run one way, between any two modules: no module reaches itself through its imports,
    lazy ones and those for type checkers included."""
    graph = {module: dependencies(module, path) for module, path in MODULES.items()}
    cycles = import_cycles(graph)
    shown = ["; ".join(f"{a} imports {b} (line {graph[a][b]})" for a, b in itertools.pairwise(c)) for c in cycles]
    assert not cycles, "import cycles: " + " | ".join(shown)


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


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_names_defined(tree: ast.Module) -> set[str]:
    """The private names a module binds: its functions, classes and assigned names (module, class or
    local), the attributes it assigns on ``self``/``cls``, keyword arguments (``set_defaults(_run=...)``)
    and import aliases."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) and _is_self(node.value):
            names.add(node.attr)
        elif isinstance(node, ast.keyword) and node.arg:
            names.add(node.arg)
        elif isinstance(node, ast.alias):
            names.add(node.asname or node.name)
    return {n for n in names if _private(n)}


def _is_self(node: ast.expr) -> bool:
    """``self``, ``cls`` or ``super()``: an object reaching its own (inherited) attributes."""
    return (isinstance(node, ast.Name) and node.id in ("self", "cls")) or (
        isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "super")


def private_reach_ins(tree: ast.Module, elsewhere: dict[str, set[str]]) -> list[str]:
    """``obj._x`` (read, written or through ``getattr``/``setattr``/``hasattr``/``delattr`` with a
    literal name) where ``obj`` is not ``self``/``cls``/``super()``, ``_x`` is not bound in this
    module and another module binds it (``elsewhere``: module -> its private names). Private names
    no module of gisslip binds (a namedtuple's ``_asdict``) are another library's API."""
    own = private_names_defined(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr) and not _is_self(node.value):
            obj, name = ast.unparse(node.value), node.attr
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in ("getattr", "setattr", "hasattr", "delattr") and len(node.args) > 1 \
                and isinstance(node.args[1], ast.Constant) and isinstance(node.args[1].value, str) \
                and _private(node.args[1].value) and not _is_self(node.args[0]):
            obj, name = ast.unparse(node.args[0]), node.args[1].value
        else:
            continue
        owners = sorted(m for m, names in elsewhere.items() if name in names)
        if name not in own and owners:
            found.append(f"line {node.lineno}: {obj}.{name} ({name} is {owners[0]}'s)")
    return found


def test_private_reach_ins_are_found():
    other = {"gisslip.a": {"_data", "_hook"}, "gisslip.b": {"_kept"}}
    tree = ast.parse("class C(Base):\n    def f(self, clone, args):\n        self._hook()\n"
                     "        super()._hook()\n        clone._data = 1\n        args._mine(getattr(clone, '_data'))\n"
                     "        self._kept = clone._kept\n        return clone._asdict()\n"
                     "def g(p):\n    p.set_defaults(_mine=1)\n")
    assert private_reach_ins(tree, other) == ["line 5: clone._data (_data is gisslip.a's)",
                                              "line 6: clone._data (_data is gisslip.a's)"]


#: Reach-ins still to mend, by module: only the viewer's (issue 29's viewer rooms), each as ``obj._name``.
#: A listed one no longer found fails too, so that the list only shrinks.
ALLOWED_REACH_INS: dict[str, frozenset[str]] = {}


def test_allowed_reach_ins_are_the_viewers():
    assert all(m.startswith("gisslip.viewer") for m in ALLOWED_REACH_INS), sorted(ALLOWED_REACH_INS)


@pytest.fixture(scope="module")
def private_names() -> dict[str, set[str]]:
    return {m: private_names_defined(_tree(m)) for m in MODULES}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_attribute_of_another_module(module, private_names):
    """No ``obj._x`` across modules: what another module needs of an object is public."""
    elsewhere = {m: names for m, names in private_names.items() if m != module}
    found = private_reach_ins(_tree(module), elsewhere)
    allowed = ALLOWED_REACH_INS.get(module, frozenset())
    shown = {f.split(": ", 1)[1].split(" (")[0] for f in found}
    wrong = [f for f in found if f.split(": ", 1)[1].split(" (")[0] not in allowed]
    assert not wrong, f"{module} reaches into another module's private names: " + "; ".join(wrong)
    assert allowed <= shown, f"{module}: mended, drop from ALLOWED_REACH_INS: {sorted(allowed - shown)}"


def private_third_party_imports(tree: ast.Module) -> list[str]:
    """Imports of a third-party package's private modules or names (``rasterio._err``,
    ``from numpy import _x``), and private attributes of a module imported whole (``np._core``)."""
    found, modules = [], {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("gisslip"):
                    continue
                modules[alias.asname or alias.name.partition(".")[0]] = alias.name
                if any(_private(part) for part in alias.name.split(".")):
                    found.append(f"line {node.lineno}: import {alias.name}")
        elif isinstance(node, ast.ImportFrom) and not node.level and not (node.module or "").startswith("gisslip"):
            names = [a.name for a in node.names if _private(a.name)]
            if any(_private(part) for part in (node.module or "").split(".")) or names:
                found.append(f"line {node.lineno}: from {node.module} import {', '.join(names) or '...'}")
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr) and isinstance(node.value, ast.Name) \
                and node.value.id in modules:
            found.append(f"line {node.lineno}: {node.value.id}.{node.attr}")
    return found


def test_private_third_party_imports_are_found():
    tree = ast.parse("import numpy as np\nimport rasterio._err\nfrom rasterio._err import CPLE_BaseError\n"
                     "from os import _exit\nfrom rasterio.errors import RasterioIOError\nx = np._core\n"
                     "from gisslip._atomic import atomic_path\n")
    assert private_third_party_imports(tree) == [
        "line 2: import rasterio._err", "line 3: from rasterio._err import ...", "line 4: from os import _exit",
        "line 6: np._core"]


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_name_of_a_third_party_package(module):
    """Another package's private modules and names change without notice: use what it documents."""
    found = private_third_party_imports(_tree(module))
    assert not found, f"{module} imports third-party private names: " + "; ".join(found)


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


def _numba_names(tree: ast.Module) -> tuple[set[str], dict[str, str]]:
    """The names numba is bound to (``import numba as nb``) and the numba names imported
    bare (``from numba import njit as nj``: alias -> name)."""
    modules, names = set(), {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules |= {a.asname or a.name for a in node.names if a.name == "numba"}
        elif isinstance(node, ast.ImportFrom) and node.module == "numba" and not node.level:
            names |= {a.asname or a.name: a.name for a in node.names}
    return modules, names


def _is_kernel(node: ast.FunctionDef | ast.AsyncFunctionDef, numba_names: tuple[set[str], dict[str, str]]) -> bool:
    """Decorated with numba's ``njit``/``jit``/``vectorize``/``guvectorize``, bare or called
    (``@numba.njit(cache=True)``); ``numpy.vectorize`` compiles nothing."""
    modules, names = numba_names
    for decorator in node.decorator_list:
        func = decorator.func if isinstance(decorator, ast.Call) else decorator
        if isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name) and func.value.id in modules \
                and func.attr in KERNEL_DECORATORS:
            return True
        if isinstance(func, ast.Name) and names.get(func.id) in KERNEL_DECORATORS:
            return True
    return False


def _long_reason(comment: str | None) -> str | None:
    """The reason a ``# long: ...`` comment gives, if it says something (three words at least)."""
    match = LONG_REASON.match(comment or "")
    return match["reason"].strip() if match and len(match["reason"].split()) >= 3 else None


def _functions(tree: ast.Module) -> Iterator[tuple[str, ast.FunctionDef | ast.AsyncFunctionDef]]:
    """Every function with its qualified name (``Class.method``, ``outer.inner``)."""
    stack: list[tuple[ast.AST, str]] = [(tree, "")]
    while stack:
        node, prefix = stack.pop()
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                if not isinstance(child, ast.ClassDef):
                    yield prefix + child.name, child
                stack.append((child, f"{prefix}{child.name}."))
            else:
                stack.append((child, prefix))


def long_functions(source: str) -> dict[str, str]:
    """Functions over ``MAX_FUNCTION_LINES`` span lines that the rule refuses, by qualified name
    -> why. Only a numba kernel whose ``def`` line says ``# long: <reason>`` may be longer."""
    tree = ast.parse(source)
    numba_names = _numba_names(tree)
    # comments by line, from the tokens: a "#" in a string is no comment
    comments = {t.start[0]: t.string for t in tokenize.generate_tokens(io.StringIO(source).readline)
                if t.type == tokenize.COMMENT}
    found = {}
    for name, node in _functions(tree):
        length = node.end_lineno - node.lineno + 1
        if length <= MAX_FUNCTION_LINES:
            continue
        if not _is_kernel(node, numba_names):
            found[name] = f"{length} lines, line {node.lineno}: not a numba kernel"
        elif not _long_reason(comments.get(node.lineno)):
            found[name] = f"{length} lines, line {node.lineno}: a kernel without '# long: <reason>' on its def line"
    return found


def _module_with(header: str, def_line: str, body_lines: int = MAX_FUNCTION_LINES) -> str:
    """A module of ``header`` lines (imports, decorators) and one function, ``def_line`` and
    ``body_lines`` more: one line over the limit by default."""
    indent = " " * (len(def_line) - len(def_line.lstrip()) + 4)
    return "".join(f"{line}\n" for line in [*header.splitlines(), def_line, *(f"{indent}x{i} = {i}"
                                                                                for i in range(body_lines))])


def test_long_functions_are_only_reasoned_kernels():
    why = "# long: one loop nest, its state in locals"
    cases = {
        "kernel": ("import numba\n@numba.njit(cache=True)", f"def k(a):  {why}"),
        "kernel_by_bare_name": ("from numba import njit as nj\n@nj", f"def k(a):  {why}"),
        "guvectorized": ("import numba as nb\n@nb.guvectorize(['f8[:]'], '(n)')", f"def k(a):  {why}"),
        "multiline_signature": ("import numba\n@numba.njit", f"def k(  {why}\n        a, b):"),
        "not_a_kernel": ("", f"def f(a):  {why}"),
        "numpy_vectorize": ("import numpy as np\n@np.vectorize", f"def f(a):  {why}"),
        "method": ("class C:", f"    def m(self):  {why}"),
        "kernel_without_reason": ("import numba\n@numba.njit", "def k(a):  # numba kernel, one loop nest"),
        "trivial_reason": ("import numba\n@numba.njit", "def k(a):  # long: kernel"),
        "reason_on_the_line_above": (f"import numba\n@numba.njit\n{why}", "def k(a):"),
        "reason_in_a_string": ("import numba\n@numba.njit", f"def k(a='{why}'):"),
    }
    found = {case: long_functions(_module_with(*parts)) for case, parts in cases.items()}
    assert [case for case, refused in found.items() if not refused] == [
        "kernel", "kernel_by_bare_name", "guvectorized", "multiline_signature"]
    assert found["not_a_kernel"] == {"f": f"{MAX_FUNCTION_LINES + 1} lines, line 1: not a numba kernel"}
    assert found["kernel_without_reason"] == {
        "k": f"{MAX_FUNCTION_LINES + 1} lines, line 3: a kernel without '# long: <reason>' on its def line"}
    assert list(found["method"]) == ["C.m"]
    # at the limit, any function passes
    assert long_functions(_module_with("", "def f(a):", MAX_FUNCTION_LINES - 1)) == {}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_module_and_function_sizes(module):
    source = MODULES[module].read_text()
    assert code_lines(source) <= MAX_MODULE_CODE_LINES, f"{module}: {code_lines(source)} code lines"
    wrong = [f"{name} ({why})" for name, why in long_functions(source).items()]
    assert not wrong, f"{module}: over {MAX_FUNCTION_LINES} lines, split it into named steps: {wrong}"


#: Folders of scripts beside the package (benchmarks, the KRC recipe, the QGIS plugin): no
#: part of the architecture, but the same rule for the length of their functions.
SCRIPT_ROOTS = ("benchmarks", "tools", "qgis_plugin")


@pytest.mark.parametrize("root", SCRIPT_ROOTS)
def test_function_sizes_of_the_scripts(root):
    paths = sorted((REPO / root).rglob("*.py"))
    assert paths, root
    wrong = {str(p.relative_to(REPO)): found for p in paths if (found := long_functions(p.read_text()))}
    assert not wrong, f"over {MAX_FUNCTION_LINES} lines, split them into named steps: {wrong}"
