"""No import cycles in robocal, and imports point down the layers of ARCHITECTURE.md (issue 23).

The graph has one node per module of ``src/robocal`` (a package is its ``__init__``) and one edge per
import statement, at module level or inside a function (a local import runs too, only later); ``if
TYPE_CHECKING:`` blocks are left out. Relative imports are resolved to full names. The rules:

* ``from p import n`` is an edge to the submodule ``p.n`` when there is one, else to ``p`` itself (its
  ``__init__``, also where that only re-exports ``n`` from a submodule);
* importing ``a.b.c`` runs ``a``, ``a.b`` and ``a.b.c``, so there are also edges to every package of the
  imported module that is not a package of the importer (the importer's own packages already run);
* a submodule importing a name from its own package (``from . import name``) is an edge to that package's
  ``__init__``: when the package imports the submodule back, that is a cycle (a real hazard: the name may not
  exist yet when the submodule runs).

* a package's lazy re-exports (``_EXPORTS = {"submodule": [names]}``, :mod:`robocal._lazy`) are edges to
  those submodules, as the eager ``from .submodule import name`` they replace were.

Other dynamic imports (``importlib.import_module``) are not seen.
"""

from __future__ import annotations

import ast
from collections import deque
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

#: ARCHITECTURE.md's layers, bottom (0) to top: a module may import its own layer and the layers below.
#: Keys are robocal's top-level modules and packages ("" is robocal/__init__.py). Not in the map:
#: robocal.numerics (kernel pinning, imports nothing of robocal) and robocal._lazy (the packages' lazy
#: re-exports, issue 27; imports nothing of robocal), put at the bottom with errors and
#: validation; robocal.robots (the robot catalog front, above kinematics), put between the kinematics
#: layer and simulate/measure/nn.
LAYERS = {
    "": 0, "errors": 0, "validation": 0, "numerics": 0, "_lazy": 0,
    "kinematics": 1, "optim": 1, "report": 1, "data": 1,
    "robots": 1.5,
    "simulate": 2, "measure": 2, "nn": 2,
    "calibrate": 3,
    "parallel": 4,
    "experiments": 5,
    "cli": 6,
}


# ---------------------------------------------------------------------- the import graph
def _modules(src: Path, top: str) -> dict[str, tuple[Path, bool]]:
    """Module name -> (file, is a package) for every ``.py`` file of package ``top`` under ``src``."""
    mods = {}
    for path in sorted((src / top).rglob("*.py")):
        parts = list(path.relative_to(src).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts.pop()
        mods[".".join(parts)] = (path, is_pkg)
    return mods


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST):
    """Every Import / ImportFrom node, at any depth, outside ``if TYPE_CHECKING:`` bodies."""
    todo = [tree]
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            todo.extend(node.orelse)
            continue
        todo.extend(ast.iter_child_nodes(node))


def _packages_of(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _existing(name: str, mods) -> str | None:
    """``name`` or its nearest enclosing module that exists (``import a.b.c`` of a non-module attribute)."""
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def import_graph(src: Path = SRC, top: str = "robocal") -> dict[str, dict[str, int]]:
    """``{module: {imported module: line of the first such import}}`` among the modules of ``top``."""
    mods = _modules(src, top)
    graph: dict[str, dict[str, int]] = {}
    for name, (path, is_pkg) in mods.items():
        here = name if is_pkg else name.rpartition(".")[0]
        running = set(_packages_of(name)) | ({name} if is_pkg else set())
        out: dict[str, int] = {}

        def add(target: str | None, line: int) -> None:
            if target is None:
                return
            for t in [target, *(p for p in _packages_of(target) if p not in running and p in mods)]:
                if t != name:
                    out.setdefault(t, line)

        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        for node in sorted(_imports(tree), key=lambda n: (n.lineno, n.col_offset)):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name == top or alias.name.startswith(top + "."):
                        add(_existing(alias.name, mods), node.lineno)
                continue
            if node.level:
                base = here.split(".")
                base = base[:len(base) - (node.level - 1)] if node.level > 1 else base
                base_name = ".".join(base + ([node.module] if node.module else []))
            else:
                base_name = node.module or ""
            if not (base_name == top or base_name.startswith(top + ".")):
                continue
            for alias in node.names:
                sub = f"{base_name}.{alias.name}"
                add(sub if sub in mods else _existing(base_name, mods), node.lineno)
        if is_pkg:  # lazy re-exports (robocal._lazy): _EXPORTS's keys are submodules the package runs on first use
            for node in tree.body:
                if (isinstance(node, ast.Assign) and isinstance(node.value, ast.Dict)
                        and any(isinstance(t, ast.Name) and t.id == "_EXPORTS" for t in node.targets)):
                    for key in node.value.keys:
                        if isinstance(key, ast.Constant) and isinstance(key.value, str):
                            add(_existing(f"{name}.{key.value}", mods), key.lineno)
        graph[name] = out
    return graph


def _strongly_connected(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Tarjan's components with more than one module (iterative), each sorted, in a stable order."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    comps: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in graph:
                    continue
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        comps.append(sorted(comp))
    return sorted(comps)


def _cycle_path(graph, comp: list[str]) -> list[str]:
    """A shortest cycle through the first module of a strongly connected component (breadth first)."""
    start, members = comp[0], set(comp)
    prev = {start: None}
    queue = deque([start])
    while queue:
        v = queue.popleft()
        for w in sorted(graph[v]):
            if w == start:
                path = [v]
                while prev[path[-1]] is not None:
                    path.append(prev[path[-1]])
                return [*reversed(path), start]
            if w in members and w not in prev:
                prev[w] = v
                queue.append(w)
    raise AssertionError(f"no cycle through {start} in {comp}")  # pragma: no cover - a component has one


def import_cycles(graph) -> list[str]:
    """One line per cycle: ``a (line 12) -> b (line 40) -> a``, then the component's modules."""
    lines = []
    for comp in _strongly_connected(graph):
        path = _cycle_path(graph, comp)
        steps = " -> ".join(f"{a} (line {graph[a][b]})" for a, b in zip(path, path[1:])) + f" -> {path[-1]}"
        lines.append(steps + (f"   [component: {', '.join(comp)}]" if len(comp) > len(path) - 1 else ""))
    return lines


@pytest.fixture(scope="module")
def graph():
    return import_graph()


# ---------------------------------------------------------------------- the rules, on a made-up package
def _write_tree(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)


def test_the_graph_reads_local_relative_and_package_imports_and_skips_type_checking(tmp_path):
    _write_tree(tmp_path, {
        "pk/__init__.py": "from .a import f\n",
        "pk/a.py": ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .b import g\n"
                    "def f():\n    from .sub import c\n    from pk.sub.d import h\n"),
        "pk/b.py": "from . import a\nfrom .sub import VALUE\n",
        "pk/sub/__init__.py": "VALUE = 1\n",
        "pk/sub/c.py": "import pk.b as b\n",
        "pk/sub/d.py": "from .. import f\n",
    })
    g = import_graph(tmp_path, "pk")
    assert g["pk"] == {"pk.a": 1}
    assert g["pk.a"] == {"pk.sub.c": 5, "pk.sub": 5, "pk.sub.d": 6}  # local imports; TYPE_CHECKING left out
    assert g["pk.b"] == {"pk.a": 1, "pk.sub": 2}  # a submodule by name; a name from a package's __init__
    assert g["pk.sub.c"] == {"pk.b": 1}  # pk.sub and pk already run when pk.sub.c does
    assert g["pk.sub.d"] == {"pk": 1}  # a name from its own (grand)parent package: an edge to its __init__
    assert import_cycles(g) == [
        "pk (line 1) -> pk.a (line 6) -> pk.sub.d (line 1) -> pk"
        "   [component: pk, pk.a, pk.b, pk.sub.c, pk.sub.d]"]


def test_an_import_through_another_packages_init_is_seen(tmp_path):
    """``from pk.x.m import v`` runs pk/x/__init__.py: a cycle through that __init__ is a cycle."""
    _write_tree(tmp_path, {
        "pk/__init__.py": "",
        "pk/x/__init__.py": "from .n import w\n",
        "pk/x/m.py": "v = 1\n",
        "pk/x/n.py": "def w():\n    from pk.y import u\n",
        "pk/y.py": "from pk.x.m import v\n",
    })
    g = import_graph(tmp_path, "pk")
    assert g["pk.y"] == {"pk.x.m": 1, "pk.x": 1}
    assert import_cycles(g) == ["pk.x (line 1) -> pk.x.n (line 2) -> pk.y (line 1) -> pk.x"]


# ---------------------------------------------------------------------- robocal
def test_graph_covers_robocal(graph):
    assert len(graph) > 50 and "robocal" in graph and "robocal.cli" in graph
    assert "robocal.kinematics.chain" in graph["robocal.kinematics"]  # a package re-exporting a submodule
    assert any(graph.values()) and all(t in graph for out in graph.values() for t in out)


def test_no_import_cycles(graph):
    cycles = import_cycles(graph)
    assert not cycles, ("import cycles in robocal (what two modules both need belongs below both; "
                        "ARCHITECTURE.md):\n  " + "\n  ".join(cycles))


def _layer(module: str) -> float:
    unit = module.split(".")[1] if "." in module else ""
    if unit not in LAYERS:
        raise AssertionError(f"{module}: robocal.{unit} has no layer; add it to LAYERS in {Path(__file__).name} "
                             "where ARCHITECTURE.md places it.")
    return LAYERS[unit]


def test_report_imports_nothing_from_calibrate_experiments_cli_or_parallel(graph):
    upper = ("robocal.calibrate", "robocal.experiments", "robocal.cli", "robocal.parallel")
    bad = [f"{m} (line {line}) -> {t}" for m, out in sorted(graph.items())
           if m == "robocal.report" or m.startswith("robocal.report.")
           for t, line in sorted(out.items()) if any(t == u or t.startswith(u + ".") for u in upper)]
    assert not bad, "robocal.report imports from upper layers (pass it what it draws instead):\n  " + "\n  ".join(bad)


def test_imports_point_down_the_layers(graph):
    """cli -> experiments -> parallel -> calibrate -> simulate/measure/nn -> kinematics/optim/report/data ->
    validation/errors (ARCHITECTURE.md): no module imports a layer above its own."""
    bad = [f"{m} (layer {_layer(m):g}, line {line}) -> {t} (layer {_layer(t):g})"
           for m, out in sorted(graph.items()) for t, line in sorted(out.items()) if _layer(t) > _layer(m)]
    assert not bad, "imports that point up the layers of ARCHITECTURE.md:\n  " + "\n  ".join(bad)
