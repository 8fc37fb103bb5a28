"""Layering of the packages, read from the source (AST only: nothing here is imported or run).

The rules (docs/design-notes.md, DESIGN.md "Layout and layering"): arrows point down only,
analysis -> ocp -> vifs_sym; no import cycles among the project's modules; and `vifs` must start
quickly for every command, so python-control (~1.7 s to import) is imported only inside the
functions that use it, never at module level of a module that the CLI loads at start-up.

An import counts wherever it is written: at module level (including class bodies and `if` or
`try` blocks, which run at import) or inside a function (lazy). `if TYPE_CHECKING:` imports
count like any other, so the rules hold for type checkers too. Every failure names the module,
the file and the line.
"""

from __future__ import annotations

import ast
import textwrap
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("vifs_sym", "ocp", "analysis")
CLI = "analysis.cli"
SLOW_TO_IMPORT = "control"  # python-control, ~1.7 s


@dataclass(frozen=True)
class Import:
    module: str  # the importing module
    target: str  # the imported module, absolute (a project module, or a top-level library name)
    path: str  # of the importing file, relative to the root
    line: int
    lazy: bool  # inside a function body, so it runs only when the function is called

    def where(self) -> str:
        return f"{self.path}:{self.line}" + (", inside a function" if self.lazy else "")


def project_modules(root: Path, packages=PACKAGES) -> dict[str, Path]:
    """Dotted module name -> file, for every .py file of the packages (a package is its
    __init__.py)."""
    out = {}
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _source(package: str, node: ast.ImportFrom) -> str:
    """The absolute module of `from ... import`, written relative to `package` or not."""
    if not node.level:
        return node.module
    base = package.split(".")
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


class _Collector(ast.NodeVisitor):
    def __init__(self, module: str, is_package: bool, known: set[str], path: str):
        self.module, self.known, self.path = module, known, path
        self.package = module if is_package else module.rpartition(".")[0]
        self.depth = 0  # function nesting
        self.imports: list[Import] = []

    def _add(self, target: str, node: ast.stmt) -> None:
        self.imports.append(Import(self.module, target, self.path, node.lineno, self.depth > 0))

    def _function(self, node) -> None:
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _function

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(alias.name, node)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        source = _source(self.package, node)
        if source == "__future__":
            return
        # `from X import n`: n is either a submodule of X (then that module is what is used) or
        # a name defined in X (then X's own code must have run)
        names_in_source = False
        for alias in node.names:
            sub = f"{source}.{alias.name}"
            if sub in self.known:
                self._add(sub, node)
            else:
                names_in_source = True
        if names_in_source:
            self._add(source, node)


def scan(root: Path = ROOT, packages=PACKAGES) -> tuple[dict[str, Path], list[Import]]:
    """(the project's modules, every import statement in them)."""
    modules = project_modules(root, packages)
    known = set(modules)
    imports = []
    for name, path in modules.items():
        c = _Collector(name, path.name == "__init__.py", known, str(path.relative_to(root)))
        c.visit(ast.parse(path.read_text(), filename=str(path)))
        imports += c.imports
    return modules, imports


def _in(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def upward_imports(imports: list[Import], lower: str, uppers: tuple[str, ...]) -> list[str]:
    """Imports from a module of package `lower` of a module of any of `uppers`."""
    return [f"{i.module} imports {i.target} at {i.where()}" for i in imports
            if _in(i.module, lower) and any(_in(i.target, u) for u in uppers)]


def import_cycles(modules: dict[str, Path], imports: list[Import]) -> list[str]:
    """Every strongly connected component of the intra-project import graph (lazy imports
    included) with more than one module, or a module importing itself, each shown as one
    cycle through it with the line of every import on the way."""
    edges: dict[str, dict[str, Import]] = {m: {} for m in modules}
    for i in imports:
        if i.target in modules:
            edges[i.module].setdefault(i.target, i)
    index, low, stack, on_stack, sccs = {}, {}, [], set(), []

    def strongconnect(v):  # Tarjan; the graph has ~50 nodes, recursion is fine
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            scc = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                scc.append(w)
                if w == v:
                    break
            sccs.append(set(scc))

    for v in sorted(edges):
        if v not in index:
            strongconnect(v)
    out = []
    for scc in sccs:
        start = min(scc)
        if len(scc) == 1 and start not in edges[start]:
            continue
        # breadth-first from start back to start inside the component: a shortest cycle
        came_from: dict[str, str] = {}
        frontier, goal = [start], None
        while frontier and goal is None:
            nxt = []
            for v in frontier:
                for w in sorted(edges[v]):
                    if w not in scc:
                        continue
                    if w == start:
                        goal = v
                        break
                    if w not in came_from:
                        came_from[w] = v
                        nxt.append(w)
                if goal is not None:
                    break
            frontier = nxt
        path = [start]
        v = goal
        while v != start:
            path.insert(1, v)
            v = came_from[v]
        path.append(start)
        steps = " -> ".join(
            f"{a} ({edges[a][b].where()})" for a, b in zip(path, path[1:], strict=False))
        out.append(f"cycle among {sorted(scc)}: {steps} -> {start}")
    return out


def loaded_at_start(modules: dict[str, Path], imports: list[Import], entry: str) -> set[str]:
    """The project modules that importing `entry` runs: its module-level imports, transitively,
    and the package __init__ of every module reached (Python runs those first)."""
    eager: dict[str, set[str]] = {m: set() for m in modules}
    for i in imports:
        if not i.lazy and i.target in modules:
            eager[i.module].add(i.target)
    seen, todo = set(), [entry]
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        parts = m.split(".")
        parents = {".".join(parts[:k]) for k in range(1, len(parts))} & set(modules)
        todo += sorted((eager[m] | parents) - seen)
    return seen


def slow_imports_at_start(modules, imports, entry: str = CLI,
                          library: str = SLOW_TO_IMPORT) -> list[str]:
    start = loaded_at_start(modules, imports, entry)
    return [f"{i.module} imports {i.target} at module level, {i.where()}" for i in imports
            if i.module in start and not i.lazy and _in(i.target, library)]


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_uses(modules: dict[str, Path], root: Path = ROOT) -> list[str]:
    """Every use of another project module's private name (one with a leading underscore):
    `from m import _x`, and `m._x` where m is a name bound to a project module by an import
    (`import a.m as m`, `from a import m`). A module's own private names are its business."""
    out = []
    for name, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        where = path.relative_to(root)
        bound = {}  # local name -> the project module it stands for
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                bound.update({a.asname: a.name for a in node.names
                              if a.asname and a.name in modules})
            elif isinstance(node, ast.ImportFrom):
                source = _source(package, node)
                for a in node.names:
                    if f"{source}.{a.name}" in modules:
                        bound[a.asname or a.name] = f"{source}.{a.name}"
                    elif source in modules and source != name and _private(a.name):
                        out.append(f"{where}:{node.lineno}: from {source} import {a.name}")
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and _private(node.attr)
                    and isinstance(node.value, ast.Name) and node.value.id in bound
                    and bound[node.value.id] != name):
                out.append(f"{where}:{node.lineno}: {bound[node.value.id]}.{node.attr}")
    return sorted(out)


def _report(what: str, found: list[str]) -> str:
    return what + ":\n  " + "\n  ".join(found)


# ----------------------------------------------------------------------------------------------
# The checker itself, on a made-up project with one of each violation


def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(text))


def test_checker_finds_each_kind_of_violation(tmp_path):
    """On a small fake project: a lazy upward import, a relative from-import of a submodule, a
    cycle through a lazy import, a slow library at module level in a module that the entry
    loads only through a package __init__ (and none where it is lazy, or in a module the entry
    does not load at start)."""
    _write(tmp_path, {
        "low/__init__.py": "from .a import A\n",
        "low/a.py": """\
            import numpy as np
            from . import b

            class A:
                def f(self):
                    from high.top import T  # lazy and upward
                    return T
            """,
        "low/b.py": """\
            import control

            def g():
                from .a import A  # closes the cycle low.a -> low.b -> low.a
                return A
            """,
        "low/c.py": "import control\n",  # loaded by nobody at start
        "low/leaf.py": "LEAF = 1\n",
        "high/__init__.py": "",
        "high/top.py": """\
            from low.leaf import LEAF  # runs low/__init__.py, hence low.a and low.b

            def h():
                import control
                from low import c
                return c

            class T:
                pass
            """,
    })
    modules, imports = scan(tmp_path, ("low", "high"))
    assert set(modules) == {"low", "low.a", "low.b", "low.c", "low.leaf", "high", "high.top"}
    assert upward_imports(imports, "low", ("high",)) == [
        "low.a imports high.top at low/a.py:6, inside a function"]
    cycles = import_cycles(modules, imports)
    assert cycles == ["cycle among ['low.a', 'low.b']: low.a (low/a.py:2) -> "
                      "low.b (low/b.py:4, inside a function) -> low.a"]
    assert loaded_at_start(modules, imports, "high.top") == {"high", "high.top", "low",
                                                             "low.a", "low.b", "low.leaf"}
    assert slow_imports_at_start(modules, imports, "high.top") == [
        "low.b imports control at module level, low/b.py:1"]


def test_checker_finds_private_names_used_across_modules(tmp_path):
    """A private name imported from another module, or read through a module bound by an
    import, is found with its file and line; a module's own, a dunder and a public name are
    not."""
    _write(tmp_path, {
        "low/__init__.py": "",
        "low/a.py": "_X = 1\nY = 2\n\ndef _f():\n    return _X\n",
        "low/b.py": """\
            from . import a
            from .a import Y, _f
            import low.a as la

            def g():
                return a._X + la._f() + a.Y + a.__name__.count("x") + Y
            """,
    })
    modules, _ = scan(tmp_path, ("low",))
    assert private_uses(modules, tmp_path) == [
        "low/b.py:2: from low.a import _f", "low/b.py:6: low.a._X", "low/b.py:6: low.a._f"]


def test_checker_reads_this_project():
    """The scan sees imports that are known to be there (so the rules below are not passing
    on an empty list): vifs_sym.model's module-level `from . import actuator as act`, and
    vifs_sym.actuator's lazy `import control`."""
    modules, imports = scan()
    assert {"vifs_sym", "vifs_sym.model", "vifs_sym.actuator", "ocp.trim", CLI} <= set(modules)
    found = {(i.module, i.target, i.lazy) for i in imports}
    assert ("vifs_sym.model", "vifs_sym.actuator", False) in found
    assert ("vifs_sym.actuator", "control", True) in found


# ----------------------------------------------------------------------------------------------
# The rules


def test_vifs_sym_imports_neither_ocp_nor_analysis():
    _, imports = scan()
    found = upward_imports(imports, "vifs_sym", ("ocp", "analysis"))
    assert not found, _report("vifs_sym (the model) must not import ocp or analysis", found)


def test_ocp_does_not_import_analysis():
    _, imports = scan()
    found = upward_imports(imports, "ocp", ("analysis",))
    assert not found, _report("ocp (the solvers) must not import analysis", found)


def test_sensors_do_not_import_the_flight_model():
    """vifs_sym.model builds on the sensors (vifs_sym.sensors.base); a sensor module, the harness
    that drives a sensor without the flight model among them, must not build on the model."""
    _, imports = scan()
    found = upward_imports(imports, "vifs_sym.sensors", ("vifs_sym.model",))
    assert not found, _report("vifs_sym.sensors must not import vifs_sym.model", found)


def test_no_import_cycles():
    modules, imports = scan()
    found = import_cycles(modules, imports)
    assert not found, _report("import cycles among the project's modules", found)


def test_no_module_uses_another_modules_private_name():
    """A name with a leading underscore is its module's own; what other modules need is made
    public where it is defined."""
    modules, _ = scan()
    found = private_uses(modules)
    assert not found, _report("private names used outside their module", found)


def test_cli_start_up_does_not_import_python_control():
    """Every `vifs` command pays for what analysis.cli imports at module level; python-control
    belongs inside the functions that need it."""
    modules, imports = scan()
    assert {CLI, "analysis.forces", "vifs_sym", "vifs_sym.model"} <= loaded_at_start(
        modules, imports, CLI)
    found = slow_imports_at_start(modules, imports)
    assert not found, _report(f"modules that `vifs` loads for every command import "
                              f"{SLOW_TO_IMPORT} at module level", found)
