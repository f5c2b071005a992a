"""Every public function and class of a lesson subpackage names, in its docstring, the lesson that teaches it.

The lesson subpackages are ``noise/ ptz/ world/ data/ training/ navigation/ viz/``. A public name is a
``def`` or ``class`` at a module's top level (also inside a top-level ``if`` / ``try`` / ``with``) whose
name has no leading underscore. Its docstring must carry ``Lesson N`` or ``Lesson N §k`` (N in 1..5: the
notebook ``0N_*.ipynb``), and every ``§k`` it gives must be one of that notebook's numbered ``##`` sections
(a markdown heading ``## k · Title`` or ``## k. Title``).

The modules are read with :mod:`ast`, not imported, so the check loads neither torch nor pymunk. The
tests at the bottom feed the checker a module without a tag and one naming a section that does not
exist, and require a failure: a checker that cannot fail would pass anything.
"""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
LESSON_PACKAGES = ("noise", "ptz", "world", "data", "training", "navigation", "viz")

#: a lesson tag: group 1 the notebook (1-5), group 2 the section number, when given
TAG = re.compile(r"Lesson ([1-5])(?: §(\d+))?")
#: a numbered section heading of a notebook's markdown: ``## 3 · Title`` or ``## 3. Title``
SECTION = re.compile(r"^## (\d+)(?: ·|\.) ", re.M)


def notebook_sections(notebook: dict) -> set[int]:
    """The numbers k of the ``## k · Title`` / ``## k. Title`` headings of a notebook's markdown cells."""
    return {
        int(m.group(1))
        for cell in notebook["cells"]
        if cell["cell_type"] == "markdown"
        for m in SECTION.finditer("".join(cell["source"]))
    }


def lesson_sections(folder: Path = NOTEBOOKS) -> dict[int, set[int]]:
    """Lesson N (1-5) -> the section numbers of notebook ``0N_*.ipynb`` in ``folder``."""
    sections = {}
    for n in range(1, 6):
        (path,) = folder.glob(f"0{n}_*.ipynb")
        sections[n] = notebook_sections(json.loads(path.read_text(encoding="utf-8")))
    return sections


def public_definitions(
    tree: ast.Module,
) -> list[ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef]:
    """The module-level ``def`` / ``class`` nodes whose names have no leading underscore."""
    found, todo = [], list(tree.body)
    while todo:
        node = todo.pop(0)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            if not node.name.startswith("_"):
                found.append(node)
        elif isinstance(node, (ast.If, ast.Try, ast.With)):
            todo.extend(ast.iter_child_nodes(node))
        elif isinstance(node, ast.ExceptHandler):
            todo.extend(node.body)
    return sorted(found, key=lambda node: node.lineno)


def tag_problems(source: str, module: str, sections: dict[int, set[int]]) -> list[str]:
    """``'module.name: why'`` for each public definition of ``source`` without a valid lesson tag."""
    problems = []
    for node in public_definitions(ast.parse(source)):
        where = f"{module}.{node.name}"
        doc = ast.get_docstring(node)
        if not doc:
            problems.append(f"{where}: no docstring")
            continue
        tags = TAG.findall(doc)
        if not tags:
            problems.append(f"{where}: no 'Lesson N' or 'Lesson N §k' in the docstring")
        for lesson, section in tags:
            if section and int(section) not in sections[int(lesson)]:
                problems.append(
                    f"{where}: Lesson {lesson} §{section}, but notebook 0{lesson} has sections "
                    f"{sorted(sections[int(lesson)])}"
                )
    return problems


def package_problems(package: str, sections: dict[int, set[int]], root: Path = ROOT) -> list[str]:
    """The :func:`tag_problems` of every ``.py`` file of ``root/ptzlab/<package>/`` and its subfolders."""
    modules = sorted(
        p for p in (root / "ptzlab" / package).rglob("*.py") if "__pycache__" not in p.parts
    )
    assert modules, f"ptzlab/{package}/ has no modules"
    return [
        problem
        for path in modules
        for problem in tag_problems(
            path.read_text(encoding="utf-8"),
            ".".join(path.relative_to(root).with_suffix("").parts),
            sections,
        )
    ]


@pytest.fixture(scope="module")
def sections() -> dict[int, set[int]]:
    return lesson_sections()


@pytest.mark.parametrize("package", LESSON_PACKAGES)
def test_public_names_name_their_lesson(package, sections):
    problems = package_problems(package, sections)
    if problems:
        pytest.fail(
            f"ptzlab/{package}/: {len(problems)} public names\n" + "\n".join(problems),
            pytrace=False,
        )


def test_every_lesson_notebook_has_numbered_sections(sections):
    assert sorted(sections) == [1, 2, 3, 4, 5]
    for n, found in sections.items():
        assert found, f"notebook 0{n} has no '## k · Title' heading"
        assert found == set(range(1, max(found) + 1)), f"notebook 0{n}'s sections: {sorted(found)}"


def test_headings_both_styles_parse():
    notebook = {
        "cells": [
            {"cell_type": "markdown", "source": ["# 09 · Title\n", "\n", "## 1 · First\n"]},
            {"cell_type": "code", "source": ["## 7 · not a heading: a code cell\n"]},
            {"cell_type": "markdown", "source": ["text\n", "## 2. Second\n", "### 3 · sub\n"]},
            {"cell_type": "markdown", "source": ["## Summary\n", "## 12 · Twelfth"]},
        ]
    }
    assert notebook_sections(notebook) == {1, 2, 12}


SECTIONS = {1: {1, 2}, 2: {1}, 3: set(), 4: set(), 5: {4}}


def test_tagged_module_passes():
    source = '''
def gaussian(count):
    """Noise images, uint8 (N, S, S, 3). Lesson 1 §2."""

class Encoder:
    """(N, 6, C, C) float32 in [-1, 1] -> (N, 3).

    Lesson 5 §4.
    """

def machinery():
    """Used by the whole lesson. Lesson 3."""

def _private():
    pass

class Outer:
    """Lesson 2."""
    def method(self):
        pass
'''
    assert tag_problems(source, "m", SECTIONS) == []


def test_untagged_and_wrongly_tagged_names_fail():
    source = '''
import numpy as np

def untagged():
    """Returns float32 (N,)."""

def bare():
    return 1

class WrongSection:
    """Lesson 1 §9."""

def wrong_lesson():
    """Lesson 7 §1."""

def second_tag_wrong():
    """Lesson 1 §1, built on in Lesson 2 §3."""

if np:
    def inside_if():
        """Nothing."""
else:
    def inside_else():
        """Lesson 3."""

try:
    import torch
except ImportError:
    def in_handler():
        """Nothing."""

def _private():
    """No tag needed."""
'''
    problems = tag_problems(source, "ptzlab.x.m", SECTIONS)
    names = [p.split(":")[0] for p in problems]
    assert names == [
        "ptzlab.x.m.untagged",
        "ptzlab.x.m.bare",
        "ptzlab.x.m.WrongSection",
        "ptzlab.x.m.wrong_lesson",
        "ptzlab.x.m.second_tag_wrong",
        "ptzlab.x.m.inside_if",
        "ptzlab.x.m.in_handler",
    ], problems
    assert "no docstring" in problems[1] and "[1, 2]" in problems[2]


def test_package_check_fails_on_an_untagged_module(tmp_path, sections):
    pkg = tmp_path / "ptzlab" / "noise"
    pkg.mkdir(parents=True)
    good = '"""A module."""\n\n\ndef shown():\n    """Lesson 1 §1."""\n'
    bad = good + '\n\ndef hidden():\n    """uint8 (N, S, S, 3), no tag."""\n'
    (pkg / "good.py").write_text(good)
    (pkg / "bad.py").write_text(bad)
    (pkg / "__pycache__").mkdir()
    (pkg / "__pycache__" / "stale.py").write_text(bad)
    assert package_problems("noise", sections, root=tmp_path) == [
        "ptzlab.noise.bad.hidden: no 'Lesson N' or 'Lesson N §k' in the docstring"
    ]
