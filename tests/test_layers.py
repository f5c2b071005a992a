"""The package's subpackages form layers, and imports run downward only.

The order, lowest layer first, is :data:`LAYERS` (written out in docs/package.md): a module may import from
its own subpackage or a lower one. ``ptzlab/__init__.py``, ``__main__.py`` and ``cli.py`` are the top and
may import anything; importing the top package itself (``import ptzlab``) from a subpackage is an import
upward. Four rules, each checked over every module of ``ptzlab/`` by reading its syntax tree (nothing is
imported), each failure listing every offender:

(a) every ``ptzlab`` import, at module level or inside a function, targets the importer's own layer or a
    lower one;
(b) no private name (``_x``: a module, a name imported from one, or an attribute of an imported module) is
    taken from another subpackage;
(c) a ``ptzlab`` import inside a function carries a comment on its lines, or on the line above it or
    above the run of adjacent imports it belongs to, saying why it is deferred (it defers torch or pymunk,
    or a module the caller may not need);
(d) the module-level imports (those under ``if TYPE_CHECKING:`` left out) form no circle.

An import names its target as Python resolves it: ``from ptzlab.base import threads`` imports the module
``ptzlab.base.threads``; ``from ptzlab.noise import fractal`` imports ``ptzlab.noise.fields``, the module that
the package's lazy re-exports (``_EXPORTS``) name for ``fractal``; ``importlib.import_module("ptzlab.x")``
with a literal name counts as an import. The tests at the bottom feed the checks small made-up packages
and require each to fail.
"""

from __future__ import annotations

import ast
import functools
import io
import tokenize
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "ptzlab"
LAYERS = (
    "base",
    "noise",
    "ptz",
    "world",
    "data",
    "training",
    "navigation",
    "paper",
    "viz",
    "exercises",
    "course",
    "bench",
)
"""The subpackages, lowest layer first; the top (``ptzlab``, ``ptzlab.cli``, ``ptzlab.__main__``) is above."""
TOP = len(LAYERS)


# ----------------------------------------------------------------------------------------- reading
def package_sources(package: Path = PACKAGE) -> dict[str, str]:
    """Dotted module name -> source text of every module under ``package`` (``__init__`` as the package)."""
    out = {}
    for path in sorted(package.rglob("*.py")):
        parts = path.relative_to(package.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path.read_text()
    return out


def layer(module: str) -> int:
    """The layer index of a dotted module name: its subpackage's place in LAYERS, TOP for the top."""
    parts = module.split(".")
    if len(parts) == 1 or parts[1] in ("cli", "__main__"):
        return TOP
    return LAYERS.index(parts[1]) if parts[1] in LAYERS else -1


def subpackage(module: str) -> str:
    """'noise' for ``ptzlab.noise.fields``; '' for the top."""
    parts = module.split(".")
    return "" if layer(module) == TOP else parts[1]


@functools.cache
def parse(source: str) -> ast.Module:
    return ast.parse(source)


@functools.cache
def exports(source: str) -> dict[str, str]:
    """A package's ``_EXPORTS`` (public name -> submodule) as written in its ``__init__``; {} if none."""
    for node in parse(source).body:
        targets = (
            node.targets
            if isinstance(node, ast.Assign)
            else [node.target]
            if isinstance(node, ast.AnnAssign)
            else []
        )
        if any(isinstance(t, ast.Name) and t.id == "_EXPORTS" for t in targets):
            return ast.literal_eval(node.value)
    return {}


@dataclass(frozen=True)
class Import:
    """One ``ptzlab`` import of ``module``: its resolved target, the names it takes, where it is."""

    module: str  # the importer
    target: str  # the module it loads, dotted
    names: tuple[
        str, ...
    ]  # names taken from the target (``from X import a, b``); () for ``import X``
    line: int
    end_line: int
    local: bool  # inside a function
    type_checking: bool  # under ``if TYPE_CHECKING:``

    def where(self) -> str:
        return f"{self.module}:{self.line}"


def is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def resolve(base: str, name: str, sources: dict[str, str]) -> str:
    """The module that ``from base import name`` loads: a submodule, a lazily re-exported one, or base."""
    if f"{base}.{name}" in sources:
        return f"{base}.{name}"
    sub = exports(sources[base]).get(name) if base in sources else None
    return f"{base}.{sub}" if sub else base


def absolute(module: str, level: int, name: str | None, is_package: bool) -> str:
    """The absolute dotted name of a relative import ``from .name`` written in ``module``."""
    if level == 0:
        return name or ""
    parts = module.split(".")
    base = parts if is_package else parts[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([name] if name else []))


def imports_of(module: str, sources: dict[str, str]) -> list[Import]:
    """Every ``ptzlab`` import written in ``module`` (one per target)."""
    tree = parse(sources[module])
    is_package = any(m.startswith(module + ".") for m in sources)
    out: list[Import] = []

    def add(node, target, names, local, checking):
        if target == "ptzlab" or target.startswith("ptzlab."):
            out.append(
                Import(module, target, tuple(names), node.lineno, node.end_lineno, local, checking)
            )

    def visit(node, local, checking):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(node, alias.name, (), local, checking)
        elif isinstance(node, ast.ImportFrom):
            base = absolute(module, node.level, node.module, is_package)
            by_target: dict[str, list[str]] = {}
            for alias in node.names:
                target = resolve(base, alias.name, sources)
                names = by_target.setdefault(target, [])
                if target != f"{base}.{alias.name}":  # a name from the module, not the module
                    names.append(alias.name)
            for target, names in by_target.items():
                add(node, target, names, local, checking)
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, (ast.Attribute, ast.Name))
            and (getattr(node.func, "attr", None) or getattr(node.func, "id", None))
            == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            add(node, node.args[0].value, (), local, checking)
        for child in ast.iter_child_nodes(node):
            inner = local or isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            under = checking or (
                isinstance(node, ast.If) and is_type_checking(node.test) and child in node.body
            )
            visit(child, inner, under)

    visit(tree, False, False)
    return out


def all_imports(sources: dict[str, str]) -> list[Import]:
    return [imp for module in sorted(sources) for imp in imports_of(module, sources)]


# ------------------------------------------------------------------------------------------ checks
def upward_imports(sources: dict[str, str]) -> list[str]:
    """(a) Imports whose target lies in a higher layer than the importer (the top excepted)."""
    out = []
    for imp in all_imports(sources):
        here, there = layer(imp.module), layer(imp.target)
        if here == TOP:
            continue
        if here < 0:
            out.append(f"{imp.where()}: {subpackage(imp.module)!r} is not in LAYERS")
        elif there < 0 or there > here:
            out.append(
                f"{imp.where()} imports {imp.target} "
                f"({subpackage(imp.module)} imports {subpackage(imp.target) or 'the top'})"
            )
    return out


def is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_imports(sources: dict[str, str]) -> list[str]:
    """(b) Private modules, names and module attributes taken across subpackages."""
    out = []
    for module in sorted(sources):
        imports = [
            i for i in imports_of(module, sources) if subpackage(i.target) != subpackage(module)
        ]
        aliases: dict[str, str] = {}  # local name bound to an imported module -> that module
        for imp in imports:
            if any(is_private(p) for p in imp.target.split(".")):
                out.append(f"{imp.where()} imports the private module {imp.target}")
            for name in imp.names:
                if is_private(name):
                    out.append(f"{imp.where()} imports {name} from {imp.target}")
        tree = parse(sources[module])
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.asname:
                        aliases[alias.asname] = alias.name
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                for alias in node.names:
                    if f"{node.module}.{alias.name}" in sources:
                        aliases[alias.asname or alias.name] = f"{node.module}.{alias.name}"
        foreign = {
            name: target
            for name, target in aliases.items()
            if target.startswith("ptzlab.") and subpackage(target) != subpackage(module)
        }
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in foreign
                and is_private(node.attr)
            ):
                out.append(f"{module}:{node.lineno} uses {foreign[node.value.id]}.{node.attr}")
    return sorted(set(out), key=out.index)


def comment_lines(source: str) -> dict[int, bool]:
    """Line number -> True where the line holds a comment (False: the comment follows code on it too)."""
    out: dict[int, bool] = {}
    lines = source.splitlines()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            row = tok.start[0]
            out[row] = lines[row - 1].lstrip().startswith("#")
    return out


def uncommented_local_imports(sources: dict[str, str]) -> list[str]:
    """(c) Function-local ptzlab imports with no comment on their lines and no comment line right above
    them or above the run of import statements they close (one comment may speak for adjacent imports)."""
    out = []
    for module in sorted(sources):
        comments = comment_lines(sources[module])
        statements = sorted(
            {(i.line, i.end_line): i for i in imports_of(module, sources)}.values(),
            key=lambda i: i.line,
        )
        ends = {i.end_line: i for i in statements}  # statement ending on a line -> it
        for imp in statements:
            if not imp.local:
                continue
            first = imp
            while first.line - 1 in ends and ends[first.line - 1].local:
                first = ends[first.line - 1]  # an import statement right above: the same run
            on_it = any(row in comments for row in range(imp.line, imp.end_line + 1))
            if not (on_it or comments.get(first.line - 1, False)):
                out.append(f"{imp.where()} imports {imp.target} inside a function, with no comment")
    return out


def import_graph(sources: dict[str, str]) -> dict[str, set[str]]:
    """Module -> the modules its module-level imports load (TYPE_CHECKING imports left out)."""
    graph: dict[str, set[str]] = {m: set() for m in sources}
    for imp in all_imports(sources):
        if not imp.local and not imp.type_checking and imp.target != imp.module:
            graph[imp.module].add(imp.target)
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One circle (a, b, ..., a) through every strongly connected group of modules, sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[set[str]] = []

    def connect(v):  # Tarjan; the package's graph is shallow, recursion is fine
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in graph:
                continue
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.add(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(group)

    for v in sorted(graph):
        if v not in index:
            connect(v)
    out = []
    for group in groups:
        start = min(group)
        path, seen = [start], {start}
        while True:  # walk inside the group until the start comes round again
            nxt = sorted(w for w in graph[path[-1]] if w in group)
            if start in nxt and len(path) > 1:
                break
            fresh = [w for w in nxt if w not in seen]
            if not fresh:
                break
            path.append(fresh[0])
            seen.add(fresh[0])
        out.append(path + [start])
    return sorted(out)


# --------------------------------------------------------------------------------- the package
@pytest.fixture(scope="module")
def sources():
    return package_sources()


def test_every_subpackage_has_a_layer_and_every_layer_a_subpackage():
    found = sorted(p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file())
    assert found == sorted(LAYERS)


def test_docs_package_md_states_the_layer_order():
    text = (ROOT / "docs" / "package.md").read_text()
    order = " < ".join(f"`{name}/`" for name in LAYERS)
    assert order in text, f"docs/package.md should state the layer order: {order}"


def test_a_imports_run_downward_only(sources):
    offenders = upward_imports(sources)
    assert not offenders, "imports from a higher layer:\n" + "\n".join(offenders)


def test_b_no_private_name_crosses_a_subpackage(sources):
    offenders = private_imports(sources)
    assert not offenders, "private names from another subpackage:\n" + "\n".join(offenders)


def test_c_function_local_imports_say_why_they_are_deferred(sources):
    offenders = uncommented_local_imports(sources)
    assert not offenders, "function-local imports without a comment:\n" + "\n".join(offenders)


def test_d_no_import_circle(sources):
    found = circles(import_graph(sources))
    assert not found, "import circles:\n" + "\n".join(" -> ".join(c) for c in found)


def test_the_scan_sees_the_package():
    sources = package_sources()
    assert {"ptzlab", "ptzlab.noise.fields", "ptzlab.paper.fig4.driver"} <= set(sources)
    targets = {i.target for i in all_imports(sources)}
    assert {"ptzlab.base.runtime", "ptzlab.ptz.crops"} <= targets


# ------------------------------------------------------------------------ the checks can fail
def made_up(modules: dict[str, str]) -> dict[str, str]:
    """A small package from {"noise.a": source}: the module ``ptzlab.noise.a``; a subpackage not given
    (``"noise"``) gets an empty ``__init__``."""
    out = {"ptzlab": ""}
    for key, source in modules.items():
        out["ptzlab." + key] = source
        out.setdefault("ptzlab." + key.split(".")[0], "")
    return out


def test_an_upward_import_is_found_at_module_level_and_in_a_function():
    pkg = made_up(
        {
            "world.physics": "from ptzlab.navigation.policy import ACTIONS\n",
            "noise.fields": "def f():\n    import ptzlab.ptz.crops  # torch\n",
            "ptz.crops": "from ptzlab.noise import fields\nfrom ptzlab.ptz import models\n",
            "ptz.models": "from ptzlab.base.runtime import device\nimport ptzlab\n",
            "navigation.policy": "ACTIONS = 4\n",
            "base.runtime": "",
        }
    )
    assert upward_imports(pkg) == [
        "ptzlab.noise.fields:2 imports ptzlab.ptz.crops (noise imports ptz)",
        "ptzlab.ptz.models:2 imports ptzlab (ptz imports the top)",
        "ptzlab.world.physics:1 imports ptzlab.navigation.policy (world imports navigation)",
    ]


def test_a_re_exported_name_resolves_to_the_module_that_defines_it():
    pkg = made_up(
        {
            "navigation": '_EXPORTS = {"OraclePTZPolicy": "rules"}\n',
            "navigation.rules": "class OraclePTZPolicy: ...\n",
            "world.geometry": "from ptzlab.navigation import OraclePTZPolicy\n",
            "base.io": "import importlib\nimportlib.import_module('ptzlab.world.geometry')\n",
        }
    )
    assert [i.target for i in imports_of("ptzlab.world.geometry", pkg)] == [
        "ptzlab.navigation.rules"
    ]
    assert upward_imports(pkg) == [
        "ptzlab.base.io:2 imports ptzlab.world.geometry (base imports world)",
        "ptzlab.world.geometry:1 imports ptzlab.navigation.rules (world imports navigation)",
    ]


def test_private_names_modules_and_attributes_across_subpackages_are_found():
    pkg = made_up(
        {
            "data.sets": "from ptzlab.base.files import _sha256, write\nimport ptzlab.base.files as f\n"
            "f._atomic(1)\nfrom ptzlab.base import _hidden\n",
            "data.pairs": "from ptzlab.data.sets import _cache\n",  # same subpackage: fine
            "base.files": "",
            "base._hidden": "",
        }
    )
    assert private_imports(pkg) == [
        "ptzlab.data.sets:1 imports _sha256 from ptzlab.base.files",
        "ptzlab.data.sets:4 imports the private module ptzlab.base._hidden",
        "ptzlab.data.sets:3 uses ptzlab.base.files._atomic",
    ]


def test_function_local_imports_without_a_comment_are_found():
    pkg = made_up(
        {
            "ptz.a": (
                "def f():\n"
                "    from ptzlab.base import b  # defers torch\n"
                "    # pymunk loads only here\n"
                "    from ptzlab.base import c\n"
                "    x = 1  # a comment on other code\n"
                "    from ptzlab.base import d\n"
                "    from ptzlab.base.b import (\n"
                "        e,\n"
                "    )  # torch\n"
                "    from ptzlab.base.b import g\n"
                "    # one comment for the two imports below\n"
                "    from ptzlab.base import b\n"
                "    from ptzlab.base import c\n"
                "\n"
                "    from ptzlab.base import d\n"
            ),
            "base.b": "",
            "base.c": "",
            "base.d": "",
        }
    )
    assert uncommented_local_imports(pkg) == [
        "ptzlab.ptz.a:6 imports ptzlab.base.d inside a function, with no comment",
        "ptzlab.ptz.a:10 imports ptzlab.base.b inside a function, with no comment",
        "ptzlab.ptz.a:15 imports ptzlab.base.d inside a function, with no comment",
    ]


def test_import_circles_are_found_and_deferred_or_type_checking_imports_break_none():
    pkg = made_up(
        {
            "data.sets": "from ptzlab.data.pairs import load\n",
            "data.pairs": "from ptzlab.data import sets\n",
            "paper.table1": "from ptzlab.training.motion import train\n",
            "training.motion": "from ptzlab.paper.table1 import recipe\n",
            "ptz.a": "def f():\n    from ptzlab.ptz import b  # deferred\n",
            "ptz.b": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ptzlab.ptz import a\n",
        }
    )
    assert circles(import_graph(pkg)) == [
        ["ptzlab.data.pairs", "ptzlab.data.sets", "ptzlab.data.pairs"],
        ["ptzlab.paper.table1", "ptzlab.training.motion", "ptzlab.paper.table1"],
    ]


def test_no_re_exported_name_is_also_a_submodule_name():
    """``from ptzlab.paper import reproduce`` must mean one thing: a subpackage's ``_EXPORTS`` never holds a
    name that is also one of its submodules (the module would shadow it once imported)."""
    import importlib

    clashes = []
    for init in sorted(PACKAGE.rglob("__init__.py")):
        folder = init.parent
        dotted = ".".join(folder.relative_to(ROOT).parts)
        exports = getattr(importlib.import_module(dotted), "_EXPORTS", {})
        submodules = {p.stem for p in folder.glob("*.py")} | {
            p.name for p in folder.iterdir() if (p / "__init__.py").is_file()
        }
        clashes += [f"{dotted}.{name}" for name in sorted(set(exports) & submodules)]
    assert not clashes, f"re-exported names that are also submodules: {clashes}"
