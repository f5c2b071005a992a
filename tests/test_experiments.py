"""The experiment scripts stay runnable against the package, and each is one that docs/results.md needs.

The scripts run their experiment when imported (they are programs, not modules), so the smoke test does
not import them whole: it compiles each script and runs every import statement in it, at module level
and inside functions, with ``experiments/`` on the path as ``python experiments/<script>.py`` has it. A
name the package no longer has, or a module that moved, fails here. The script list is docs/results.md's:
every script is the command of a finding there, and experiments/README.md lists each once.
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"
SCRIPTS = sorted(p for p in EXPERIMENTS.glob("*.py") if not p.name.startswith("_"))
CITED = re.compile(r"experiments/(\w+\.py)")


def import_statements(source: str, filename: str) -> list:
    """Each import statement of ``source`` (anywhere in it), compiled alone, in source order."""
    tree = ast.parse(source, filename)
    nodes = [n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))]
    out = []
    for node in sorted(nodes, key=lambda n: n.lineno):
        if isinstance(node, ast.ImportFrom) and node.module == "__future__":
            continue
        statement = ast.Module(body=[node], type_ignores=[])
        ast.fix_missing_locations(statement)
        out.append((node.lineno, compile(statement, filename, "exec")))
    return out


def run_imports(source: str, filename: str) -> None:
    """Compile ``source`` whole, then run its import statements one by one (ImportError names the line)."""
    compile(source, filename, "exec")
    for line, code in import_statements(source, filename):
        try:
            exec(code, {"__name__": "experiment_imports"})
        except ImportError as e:
            raise ImportError(f"{filename}:{line}: {e}") from e


@pytest.fixture
def experiments_on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    monkeypatch.delitem(sys.modules, "_common", raising=False)


@pytest.mark.parametrize("path", SCRIPTS + [EXPERIMENTS / "_common.py"], ids=lambda p: p.name)
def test_every_import_of_the_script_resolves(path, experiments_on_path):
    run_imports(path.read_text(), str(path.relative_to(ROOT)))


def test_every_script_is_the_command_of_a_finding_and_every_cited_script_exists():
    cited = set(CITED.findall((ROOT / "docs" / "results.md").read_text()))
    scripts = {p.name for p in SCRIPTS}
    assert scripts - cited == set(), "scripts that docs/results.md does not cite: delete them"
    assert cited - scripts == set(), "docs/results.md cites scripts that are gone"


def test_the_readme_lists_every_script_once():
    listed = re.findall(r"^\| `(\w+\.py)` \|", (EXPERIMENTS / "README.md").read_text(), re.M)
    assert sorted(listed) == sorted(p.name for p in SCRIPTS) and len(set(listed)) == len(listed)


def test_a_missing_name_or_module_fails_and_a_script_body_does_not_run(experiments_on_path):
    with pytest.raises(ImportError, match=r"x\.py:2: .*no_such_name"):
        run_imports("import json\nfrom ptzlab.ptz import no_such_name\n", "x.py")
    with pytest.raises(ImportError, match=r"x\.py:3"):
        run_imports("def f():\n    pass\n    from ptzlab.gone import thing\n", "x.py")
    run_imports("from _common import Run\nraise SystemExit('the body ran')\n", "x.py")
    with pytest.raises(SyntaxError):
        run_imports("from ptzlab.ptz import sample_pairs\nif\n", "x.py")
