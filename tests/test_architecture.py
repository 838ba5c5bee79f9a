"""The package's plan, read from its source (issue 23): layers that only point down, no import
circle, no file over 900 lines, no function a reader cannot hold.

The import graph is read with :mod:`ast` from every ``import`` statement in the package -- at
module level, inside functions (the lazy imports that keep ``--help`` fast) and under
``TYPE_CHECKING`` -- so a dependency cannot hide in a function body. README.md ("How the code is
organised") shows the same layers.
"""

from __future__ import annotations

import ast
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1] / "assistme_study"

#: rooms (a top-level module or sub-package) from the bottom up; a room may import only rooms
#: on lower floors. The facade (``assistme_study/__init__.py``) and the package's ``__main__``
#: (``python -m assistme_study``) stand on top of everything; every other entry point lives in
#: its own room (``python -m assistme_study.bench``, ``python -m assistme_study.cli``).
LAYERS: list[tuple[str, ...]] = [
    ("errors", "_version"),
    ("_limits", "_timing", "_text"),
    ("_io", "_dask"),
    ("_plotstyle",),
    ("ingest",),
    ("scoring",),
    ("stats",),
    ("analysis",),
    ("solver",),
    ("control",),
    ("sim",),
    ("planning",),
    ("report",),
    ("bench",),
    ("cli",),
]
FLOOR = {room: i for i, rooms in enumerate(LAYERS) for room in rooms}
TOP = len(LAYERS)

MAX_FILE_LINES = 900
#: lines of a function's code, its docstring not counted (a numpydoc docstring of a function
#: with many parameters is long and is read, not held)
MAX_FUNCTION_LINES = 80


def _module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _targets(module: str, is_package: bool, node: ast.AST) -> list[str]:
    """The package's modules ``node`` (an import statement in ``module``) imports."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        if node.level:
            base = module.split(".") if is_package else module.split(".")[:-1]
            base = base[:len(base) - (node.level - 1)]
            prefix = ".".join(base + ([node.module] if node.module else []))
        else:
            prefix = node.module or ""
        names = [f"{prefix}.{a.name}" if f"{prefix}.{a.name}" in MODULES else prefix
                 for a in node.names]
    out = []
    for name in names:
        while name and name not in MODULES:  # ``import assistme_study.x.y`` of an attribute
            name = name.rpartition(".")[0]
        if name.startswith("assistme_study") and name != module:
            out.append(name)
    return out


def _edges() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {m: set() for m in MODULES}
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                edges[module].update(_targets(module, path.name == "__init__.py", node))
    return edges


EDGES = _edges()


def _room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _floor(module: str) -> int:
    if module in ("assistme_study", "assistme_study.__main__"):
        return TOP
    return FLOOR[_room(module)]


def _floor_or_none(module: str) -> int | None:
    try:
        return _floor(module)
    except KeyError:
        return None


def test_every_room_has_a_floor():
    unknown = sorted({_room(m) for m in MODULES if m != "assistme_study"} - set(FLOOR)
                     - {"__main__"})
    assert not unknown, f"rooms without a floor in LAYERS: {unknown}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down(module):
    """An import leaves its room only for a lower floor; the facade is imported by nothing."""
    if _floor_or_none(module) is None:
        pytest.skip("a room without a floor (test_every_room_has_a_floor says which)")
    up = _upward(module, EDGES)
    assert not up, f"{module} imports from its floor or above: {up}"


def _upward(module: str, edges: dict[str, set[str]]) -> list[str]:
    """The imports of ``module`` that leave its room for its own floor or a higher one."""
    return sorted(t for t in edges[module]
                  if _room(t) != _room(module) and _floor(t) >= _floor(module))


def test_layer_check_finds_a_planted_upward_import():
    """The checker itself: stats importing the report, or the facade, is found; the report
    importing stats is not."""
    planted = {"assistme_study.stats.ranks": {"assistme_study.report.tables",
                                              "assistme_study", "assistme_study.errors"},
               "assistme_study.report.tables": {"assistme_study.stats.ranks"}}
    assert _upward("assistme_study.stats.ranks", planted) == ["assistme_study",
                                                              "assistme_study.report.tables"]
    assert _upward("assistme_study.report.tables", planted) == []


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    counter = 0
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges[child]))))
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            else:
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
                        found.append(sorted(component))
    return found


def test_cycle_finder_finds_a_planted_circle():
    """The checker itself: a circle a -> b -> c -> a is found, a chain is not."""
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


@pytest.mark.parametrize("room", sorted({_room(m) for m in MODULES} - {""}))
def test_no_import_circle_between_modules(room):
    """No circle among the modules of a room (within a sub-package too), nor through it."""
    circles = [c for c in _cycles(EDGES) if any(_room(m) == room for m in c)]
    assert not circles, f"import circles through {room}: {circles}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_file_over_900_lines(module):
    lines = MODULES[module].read_text(encoding="utf-8").count("\n")
    assert lines <= MAX_FILE_LINES, f"{MODULES[module].relative_to(ROOT.parent)}: {lines} lines"


def _code_lines(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    total = fn.end_lineno - fn.lineno + 1
    first = fn.body[0]
    if (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
            and isinstance(first.value.value, str)):
        total -= first.end_lineno - first.lineno + 1
    return total


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_function_over_80_lines(module):
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    long = sorted((f"{n.name} (line {n.lineno}): {_code_lines(n)} lines")
                  for n in ast.walk(tree)
                  if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
                  and _code_lines(n) > MAX_FUNCTION_LINES)
    assert not long, f"{module}: {long}"


def test_readme_names_every_module_once_in_how_the_code_is_organised():
    """README.md's "How the code is organised" has one line per module: every module of the
    package is named there (a new module cannot be added without its line)."""
    readme = (ROOT.parent / "README.md").read_text(encoding="utf-8")
    part = readme.split("## How the code is organised", 1)[1].split("\n## ", 1)[0]
    part = part.split("One line per module", 1)[1].split("Where new things go", 1)[0]
    named = [line_name for line in part.splitlines() if line.lstrip().startswith("- ")
             for line_name in re.findall(r"`((?:[a-z_]+/)*[a-z_]+\.py)`",
                                         line.split(" — ")[0])]
    files = {str(p.relative_to(ROOT)) for p in MODULES.values()}
    assert sorted(files - set(named)) == []
    assert sorted(set(named) - files) == []
    assert len(named) == len(set(named))
