"""The package's layering (docs/architecture.md, "Layers"), read from its imports.

Every ``import`` and ``from ... import`` in ``synthair_companion/`` counts, at module
level or inside a function (a lazy import is still a dependency), except those under
``if TYPE_CHECKING:``, which never run. A failure names the importing module, its line
and the import.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

PKG = "synthair_companion"
ROOT = Path(__file__).resolve().parents[2] / PKG

#: Inner layers: the estimator, the force models and the monitors.
INNER = ("core", "models", "monitors")
#: What the inner layers never import: offline runs, I/O, the service and the CLI.
OUTER = ("offline", "fitting", "links", "outputs", "service", "commands", "cli", "demo")
#: The only module that imports numba.
AOT_BUILD = "synthair_companion.kernels_build"
NUMBA_SHIM = f"{PKG}.compiled"
#: Code that benchmarks peers or scores accuracy: never imported by the run-time package.
SCORING = ("tools", "benchmarks", "tests")
#: MAVLink on the wire: the libraries that frame, check and sign, and the names a module
#: that builds or checks frames by hand uses. Outside mavlink/ a module may build
#: messages from the dialect and have mavlink/ encode them, but not touch the bytes.
WIRE_MODULES = ("pymavlink", "fastcrc")
WIRE_NAMES = ("MAGIC_V1", "MAGIC_V2", "x25crc", "crc_extra", "MAVLINK_IFLAG_SIGNED",
              "MAVLINK_SIGNATURE_BLOCK_LEN")


@dataclass(frozen=True)
class Import:
    importer: str  # dotted module name
    line: int
    target: str  # the dotted module imported (relative imports and submodules resolved)
    names: tuple[str, ...]  # names taken from target by ``from target import ...``
    bound: tuple[str, ...]  # local names that refer to the module ``target``
    lazy: bool  # inside a function or method
    text: str  # the statement as written

    def __str__(self) -> str:
        where = "function-level" if self.lazy else "module-level"
        return f"{self.importer} (line {self.line}, {where}): {self.text}"


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _is_package(name: str) -> bool:
    return name in MODULES and MODULES[name].name == "__init__.py"


def _package_of(module: str) -> str:
    """The package a module's private names belong to: itself for a package's
    ``__init__``, else its parent."""
    return module if _is_package(module) else module.rpartition(".")[0]


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports_of(module: str, tree: ast.Module) -> list[Import]:
    out: list[Import] = []
    package = _package_of(module)

    def visit(node: ast.AST, lazy: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                for orelse in child.orelse:
                    visit(orelse, lazy)
                continue
            inner = lazy or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef
                                       | ast.Lambda)
            if isinstance(child, ast.Import):
                text = ast.unparse(child)
                for a in child.names:
                    # ``import a.b`` binds ``a``, not the module ``a.b``
                    bound = (a.asname,) if a.asname else () if "." in a.name else (a.name,)
                    out.append(Import(module, child.lineno, a.name, (), bound, inner, text))
            elif isinstance(child, ast.ImportFrom):
                text = ast.unparse(child)
                if child.level:
                    base = package.split(".")
                    base = base[: len(base) - child.level + 1]
                    target = ".".join(base + ([child.module] if child.module else []))
                else:
                    target = child.module or ""
                attrs = []
                for a in child.names:
                    sub = f"{target}.{a.name}"
                    if sub in MODULES:  # ``from pkg import submodule``
                        out.append(Import(module, child.lineno, sub, (),
                                          (a.asname or a.name,), inner, text))
                    else:
                        attrs.append(a.name)
                if attrs:
                    out.append(Import(module, child.lineno, target, tuple(attrs), (), inner,
                                      text))
            visit(child, inner)

    visit(tree, False)
    return out


TREES = {m: ast.parse(p.read_text(), str(p)) for m, p in MODULES.items()}
IMPORTS = {m: _imports_of(m, t) for m, t in TREES.items()}


def _in(module: str, area: str) -> bool:
    full = f"{PKG}.{area}"
    return module == full or module.startswith(full + ".")


def _fail(rule: str, offences: list[str]) -> None:
    if offences:
        pytest.fail(f"{rule}:\n  " + "\n  ".join(offences), pytrace=False)


def test_inner_layers_do_not_import_outer_ones() -> None:
    offences = [
        f"{imp}  -> imports {imp.target}"
        for module, imps in IMPORTS.items() if any(_in(module, a) for a in INNER)
        for imp in imps if any(_in(imp.target, a) for a in OUTER)
    ]
    _fail(f"{'/, '.join(INNER)}/ must not import {', '.join(OUTER)}", offences)


def test_links_do_not_import_outputs() -> None:
    offences = [str(imp) for module, imps in IMPORTS.items() if _in(module, "links")
                for imp in imps if _in(imp.target, "outputs")]
    _fail("links/ must not import outputs/", offences)


def _edges(module: str) -> list[Import]:
    """The package modules ``module`` imports, with the ``__init__`` of each other
    package on the way (importing ``a.b.c`` runs ``a.b``; a module's own packages are
    already being imported)."""
    out = []
    for imp in IMPORTS[module]:
        if imp.target not in MODULES or imp.target == module:
            continue
        out.append(imp)
        parts = imp.target.split(".")
        for k in range(2, len(parts)):
            parent = ".".join(parts[:k])
            if parent in MODULES and not (module + ".").startswith(parent + "."):
                out.append(Import(module, imp.line, parent, (), (), imp.lazy,
                                  f"{imp.text}  [runs {parent.replace('.', '/')}/__init__.py]"))
    return out


def _cycles() -> list[list[str]]:
    """Strongly connected components (Tarjan) of more than one module in the graph of
    all imports between package modules."""
    graph = {m: sorted({i.target for i in _edges(m)}) for m in IMPORTS}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def strongconnect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in graph:
        if v not in index:
            strongconnect(v)
    return found


def test_no_import_cycles() -> None:
    offences = []
    for comp in _cycles():
        members = set(comp)
        edges = [f"    {imp}" for m in comp for imp in _edges(m) if imp.target in members]
        offences.append("cycle among " + ", ".join(comp) + ":\n" + "\n".join(edges))
    _fail("import cycles (a function-level import that breaks a cycle is still one)",
          offences)


def test_only_the_shim_imports_numba() -> None:
    """The shim, and the ahead-of-time build it runs (numba's compiler, at install)."""
    offences = [str(imp) for module, imps in IMPORTS.items()
                if module not in (NUMBA_SHIM, AOT_BUILD)
                for imp in imps if imp.target == "numba" or imp.target.startswith("numba.")]
    _fail(f"numba is imported only by {NUMBA_SHIM} and {AOT_BUILD}", offences)


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _private_definitions(tree: ast.Module) -> set[str]:
    """The private names a module defines: functions, classes, methods, module and
    class attributes, and ``self._x`` attributes."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            out.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            out.add(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) and (
                isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
            out.add(node.attr)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out.add(node.target.id)
        elif isinstance(node, ast.keyword) and node.arg:  # ``set_defaults(_run=...)``
            out.add(node.arg)
    return {n for n in out if _private(n)}


def test_no_private_names_across_packages() -> None:
    """``from x import _name``, ``mod._name`` on a module of another package, and
    ``obj._name`` / ``getattr(obj, "_name")`` where ``_name`` is defined only in other
    packages of ours (a method or attribute of another package's object)."""
    defined: dict[str, set[str]] = {}
    for module, tree in TREES.items():
        defined.setdefault(_package_of(module), set()).update(_private_definitions(tree))
    offences = []
    for module, tree in TREES.items():
        mine = _package_of(module)
        modules_bound: dict[str, str] = {}
        for imp in IMPORTS[module]:
            if not imp.target.startswith(PKG) or _package_of(imp.target) == mine:
                continue
            offences += [f"{imp}  -> private {n!r} of {imp.target}"
                         for n in imp.names if _private(n)]
            modules_bound.update(dict.fromkeys(imp.bound, imp.target))
        elsewhere = set().union(*(v for k, v in defined.items() if k != mine))
        own = defined.get(mine, set())
        for node in ast.walk(tree):
            obj, attr = None, None
            if isinstance(node, ast.Attribute) and _private(node.attr):
                obj, attr = node.value, node.attr
            elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                    and node.func.id in ("getattr", "setattr", "hasattr", "delattr")
                    and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant)
                    and isinstance(node.args[1].value, str) and _private(node.args[1].value)):
                obj, attr = node.args[0], node.args[1].value
            if attr is None:
                continue
            name = obj.id if isinstance(obj, ast.Name) else None
            if name in ("self", "cls"):
                continue
            if name in modules_bound:
                offences.append(f"{module} (line {node.lineno}): {name}.{attr} is private "
                                f"to {modules_bound[name]}")
            elif attr in elsewhere and attr not in own:
                offences.append(f"{module} (line {node.lineno}): {ast.unparse(node)} uses "
                                f"{attr!r}, private to another package")
    _fail("private names (_name) are not used outside their package", offences)


def test_mavlink_wire_level_only_in_mavlink_package() -> None:
    offences = []
    for module, tree in TREES.items():
        if _in(module, "mavlink"):
            continue
        offences += [str(imp) for imp in IMPORTS[module]
                     if imp.target.split(".")[0] in WIRE_MODULES]
        uses = sorted((node.lineno, ast.unparse(node)) for node in ast.walk(tree)
                      if (node.id if isinstance(node, ast.Name) else
                          node.attr if isinstance(node, ast.Attribute) else None)
                      in WIRE_NAMES)
        offences += [f"{module} (line {line}): {text}" for line, text in uses]
        offences += [f"{imp}  -> {n}" for imp in IMPORTS[module] for n in imp.names
                     if n in WIRE_NAMES]
    _fail("MAVLink framing, CRC and signing (pymavlink, fastcrc, frame bytes) are handled "
          f"only in {PKG}.mavlink", offences)


def test_run_time_package_does_not_import_scoring_code() -> None:
    offences = [str(imp) for imps in IMPORTS.values() for imp in imps
                if imp.target.split(".")[0] in SCORING
                or imp.target.rpartition(".")[2] in ("peers", "sim_accuracy")]
    _fail("the run-time package imports no benchmarking or scoring code "
          f"({', '.join(SCORING)}, peers, sim_accuracy)", offences)
