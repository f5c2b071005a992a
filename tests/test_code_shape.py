"""The package stays readable: no function over 80 lines and no module over 700 lines in ptzlab/.

A function's length runs from its ``def`` (decorators not counted) to its last line, docstring included; a
module's is its number of lines. An exception is listed below with the reason one idea needs the length.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "ptzlab"
MAX_FUNCTION_LINES = 80
MAX_MODULE_LINES = 700

#: module (relative to ptzlab/) -> why it may be longer than MAX_MODULE_LINES
LONG_MODULES: dict[str, str] = {}
#: "module:function" -> why it may be longer than MAX_FUNCTION_LINES
LONG_FUNCTIONS = {}


def modules():
    return sorted(PACKAGE.rglob("*.py"))


def name_of(path: Path) -> str:
    return path.relative_to(PACKAGE).as_posix()


def function_lengths(source: str):
    """(qualified name, lines) of every function and method in ``source``, nested ones included."""
    out = []

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out.append((prefix + child.name, child.end_lineno - child.lineno + 1))
                visit(child, prefix + child.name + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, prefix + child.name + ".")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return out


def test_the_scan_sees_methods_nested_functions_and_lengths():
    source = "class A:\n    def f(self):\n        def g():\n            pass\n        return 1\n"
    assert function_lengths(source) == [("A.f", 4), ("A.f.g", 2)]


def test_no_module_is_longer_than_700_lines_unless_listed():
    long = {name_of(p): len(p.read_text().splitlines()) for p in modules()}
    over = {
        name: n for name, n in long.items() if n > MAX_MODULE_LINES and name not in LONG_MODULES
    }
    assert not over, (
        f"modules over {MAX_MODULE_LINES} lines (split them by idea, or list them with a reason): {over}"
    )


def test_no_function_is_longer_than_80_lines_unless_listed():
    over = {}
    for path in modules():
        for name, n in function_lengths(path.read_text()):
            key = f"{name_of(path)}:{name}"
            if n > MAX_FUNCTION_LINES and key not in LONG_FUNCTIONS:
                over[key] = n
    assert not over, (
        f"functions over {MAX_FUNCTION_LINES} lines (split them into named steps, or list them "
        f"with a reason): {over}"
    )


@pytest.mark.parametrize("listed", sorted(LONG_MODULES))
def test_every_listed_module_exists_and_still_needs_its_exception(listed):
    path = PACKAGE / listed
    assert path.is_file(), f"{listed} is listed in LONG_MODULES but does not exist"
    assert len(path.read_text().splitlines()) > MAX_MODULE_LINES, (
        f"{listed} is short now: drop it from LONG_MODULES"
    )


def test_every_listed_function_still_needs_its_exception():
    lengths = {
        f"{name_of(p)}:{name}": n for p in modules() for name, n in function_lengths(p.read_text())
    }
    stale = [key for key in LONG_FUNCTIONS if lengths.get(key, 0) <= MAX_FUNCTION_LINES]
    assert not stale, f"LONG_FUNCTIONS entries that are gone or short now: {stale}"
