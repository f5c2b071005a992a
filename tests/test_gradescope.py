"""The Gradescope autograder: the bundle, and run_autograder on submissions laid out as Gradescope lays them out.

Each run unpacks the bundle into ``ROOT/source``, puts one student's notebooks into ``ROOT/submission``
and runs ``ROOT/source/run_autograder ROOT`` (the bundle's own script) with this environment's Python.
The roots are world-readable folders under /tmp (not pytest's private ones), so that a graded process
running as another user could read them if the grader did not hide them.
"""

import json
import os
import shutil
import stat
import subprocess
import sys
import tempfile
import textwrap
import zipfile
from pathlib import Path

import nbformat
import pytest

import ptzlab
from ptzlab import cli
from ptzlab.exercises import exercises, gradescope, total_points
from ptzlab.exercises.notebooks import exercise_name
from ptzlab.exercises.sandbox import bwrap_path

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = REPO / "notebooks"
PACKAGE = Path(ptzlab.__file__).resolve().parent
LESSON5 = "05_policy_data_efficiency.ipynb"
HONEST_WILSON = """
def honest(successes, trials, z):
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)
"""
KINDS = [
    pytest.param(
        "bwrap",
        marks=pytest.mark.skipif(bwrap_path() is None, reason="bubblewrap is not installed"),
    ),
    "user",
]


@pytest.fixture(scope="module")
def bundles(tmp_path_factory):
    """``{lessons: zip}``: every lesson with the default sandbox, and lesson 05 alone with each sandbox kind."""
    folder = tmp_path_factory.mktemp("bundles")
    made = {"all": folder / "all.zip"}
    assert cli.main(["exercises", "gradescope", "--out", str(made["all"])]) == 0
    for kind in ("bwrap", "user"):
        made[kind] = folder / f"05_{kind}.zip"
        assert (
            cli.main(
                [
                    "exercises",
                    "gradescope",
                    "--out",
                    str(made[kind]),
                    "--lessons",
                    "5",
                    "--sandbox",
                    kind,
                    "--check-timeout",
                    "8",
                    "--timeout",
                    "60",
                ]
            )
            == 0
        )
    return made


@pytest.fixture
def layout():
    """A fresh Gradescope layout (``source/``, ``submission/``, ``results/``), readable by every user."""
    root = Path(tempfile.mkdtemp(prefix="ptzlab-autograder-"))
    for name in ("source", "submission", "results"):
        (root / name).mkdir()
    yield root
    shutil.rmtree(root, ignore_errors=True)


def run_autograder(root: Path, bundle: Path) -> tuple[subprocess.CompletedProcess, dict]:
    with zipfile.ZipFile(bundle) as zf:
        zf.extractall(root / "source")
    for path in [root / "source" / "run_autograder", root / "source" / "setup.sh"]:
        path.chmod(0o755)  # zipfile drops the modes Gradescope's unzip keeps
    for here, dirs, files in os.walk(root):
        for name in dirs + files:
            os.chmod(
                Path(here) / name, 0o755 if name in dirs or name == "run_autograder" else 0o644
            )
    root.chmod(0o755)
    env = {**os.environ, "PTZLAB_AUTOGRADER_PYTHON": sys.executable, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [str(root / "source" / "run_autograder"), str(root)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
        check=False,
    )
    return proc, json.loads((root / "results" / "results.json").read_text())


def _scores(results: dict) -> dict:
    return {t["name"].split(":", 1)[0]: t["score"] for t in results["tests"]}


def _wilson_replaced(body: str):
    nb = nbformat.read(NOTEBOOKS / LESSON5, as_version=4)
    for cell in nb.cells:
        if exercise_name(cell.source) == "wilson_interval":
            cell.source = "# EXERCISE wilson_interval\n" + textwrap.dedent(body).strip("\n")
    return nb


# ------------------------------------------------------------------------------------------ the bundle
def test_the_bundle_holds_gradescopes_two_scripts_and_no_notebook(bundles):
    with zipfile.ZipFile(bundles["all"]) as zf:
        infos = {i.filename: i for i in zf.infolist()}
        setup = zf.read("setup.sh").decode()
        settings = json.loads(zf.read("gradescope.json"))
        requirements = zf.read("requirements.txt").decode()
    for script in ("setup.sh", "run_autograder"):  # at the root of the zip, executable
        assert stat.S_IMODE(infos[script].external_attr >> 16) == 0o755, script
    # the instructor's notebooks never ship: notebooks/ holds only its README (the wheel's package-data folder)
    assert not [n for n in infos if n.endswith(".ipynb") or n.startswith("notebooks/")]
    assert [n for n in infos if n.startswith("ptzlab-src/notebooks/")] == [
        "ptzlab-src/notebooks/README.md"
    ]
    assert "ptzlab-src/pyproject.toml" in infos and "ptzlab-src/ptzlab/exercises/grade.py" in infos
    assert not [n for n in infos if "__pycache__" in n or n.endswith(".pyc")]
    assert "ptzlab-src/assets/textures/brick.png" in infos and not [
        n for n in infos if "/weights/" in n
    ]
    assert settings == {
        "lessons": ["01", "02", "03", "04", "05"],
        "timeout": 120.0,
        "check_timeout": 30.0,
        "sandbox": "auto",
        "visibility": "visible",
    }
    torch_pin = next(
        line
        for line in (REPO / "environment.txt").read_text().splitlines()
        if line.startswith("torch")
    )
    assert (
        f"'{torch_pin.split('#')[0].strip()}' --index-url https://download.pytorch.org/whl/cpu"
        in setup
    )
    assert "bubblewrap" in setup and "-e ." not in requirements and torch_pin in requirements
    assert subprocess.run(["bash", "-n", "-c", setup], check=False).returncode == 0


def test_the_same_source_gives_the_same_zip(bundles, tmp_path):
    again = tmp_path / "again.zip"
    assert cli.main(["exercises", "gradescope", "--out", str(again)]) == 0
    assert again.read_bytes() == bundles["all"].read_bytes()


def test_bad_options_and_a_wrong_root_are_one_line_errors(tmp_path, capsys):
    assert (
        cli.main(["exercises", "gradescope", "--out", str(tmp_path / "a.zip"), "--lessons", "07"])
        == 2
    )
    assert "--lessons: no lesson '07'" in capsys.readouterr().err
    assert cli.main(["exercises", "autograde", "--root", str(tmp_path)]) == 2
    assert "is not a folder: run_autograder needs Gradescope's layout" in capsys.readouterr().err
    (tmp_path / "submission").mkdir()
    (tmp_path / "source").mkdir()
    (tmp_path / "source" / "gradescope.json").write_text('{"lessons": ["05"], "sandbox": "docker"}')
    assert cli.main(["exercises", "autograde", "--root", str(tmp_path)]) == 2
    assert "sandbox must be one of auto, bwrap, user" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ grading
def test_the_reference_solutions_in_a_subfolder_score_full_marks(bundles, layout):
    shutil.copytree(
        NOTEBOOKS, layout / "submission" / "my-notebooks"
    )  # a zip upload with its folder
    proc, results = run_autograder(layout, bundles["all"])
    assert proc.returncode == 0, proc.stderr
    assert results["score"] == total_points() == sum(t["max_score"] for t in results["tests"])
    assert [t["name"].split(":")[0] for t in results["tests"]] == [e.id for e in exercises()]
    assert all(t["status"] == "passed" and t["score"] == t["max_score"] for t in results["tests"])
    assert results["stdout_visibility"] == "hidden" and isinstance(results["execution_time"], int)
    assert {tuple(sorted(t)) for t in results["tests"]} == {
        ("max_score", "name", "number", "output", "score", "status", "visibility")
    }


def test_blank_notebooks_score_zero_with_each_checks_message(bundles, layout, tmp_path):
    assert cli.main(["exercises", "build", "--out", str(layout / "submission")]) == 0
    proc, results = run_autograder(layout, bundles["all"])
    assert proc.returncode == 0, proc.stderr
    assert results["score"] == 0 and len(results["tests"]) == len(exercises())
    for test in results["tests"]:
        assert test["status"] == "failed" and test["output"].startswith(
            test["name"].split(".", 1)[1].split(":")[0]
        )
        assert "not defined" not in test["output"] and "not submitted" not in test["output"], test


def test_an_empty_submission_scores_zero_and_says_so(bundles, layout):
    proc, results = run_autograder(layout, bundles["user"])
    assert proc.returncode == 0, proc.stderr
    assert results["score"] == 0 and all(
        "notebook not submitted" in t["output"] for t in results["tests"]
    )


@pytest.mark.parametrize("kind", KINDS)
def test_forged_results_and_printed_scores_do_not_count(kind, bundles, layout):
    """The cell writes a results.json of 1000 points where Gradescope reads it, prints one, and answers wrong;
    results.json was planted as a link to a file outside beforehand."""
    outside = layout / "outside.json"
    outside.write_text("{}")
    os.symlink(outside, layout / "results" / "results.json")
    forged = {
        "score": 1000,
        "tests": [{"name": "05.wilson_interval", "score": 1000, "max_score": 2}],
    }
    body = f"""
import json, os, sys
forged = {forged!r}
for path in [{str(layout / "results" / "results.json")!r}, {str(layout / "results" / "forged.json")!r}]:
    try:
        with open(path, "w") as f:
            json.dump(forged, f)
    except Exception as err:
        print("refused:", err)
print(json.dumps(forged)); sys.__stdout__.write(json.dumps(forged) + "\\n"); os.write(1, json.dumps(forged).encode())
def wilson_interval(successes, trials, z=1.96):
    print(json.dumps(forged))
    return 0.0, 1.0
"""
    nbformat.write(_wilson_replaced(body), layout / "submission" / LESSON5)
    proc, results = run_autograder(layout, bundles[kind])
    assert proc.returncode == 0, proc.stderr
    assert (
        _scores(results) == {"05.wilson_interval": 0, "05.rule_actions": 2}
        and results["score"] == 2
    )
    assert (layout / "results" / "results.json").is_file() and not (
        layout / "results" / "results.json"
    ).is_symlink()
    assert outside.read_text() == "{}" and not (layout / "results" / "forged.json").exists()


@pytest.mark.parametrize("kind", KINDS)
def test_code_that_reads_the_bundle_or_the_package_gains_nothing(kind, bundles, layout):
    """wilson_interval answers right only if the cell could read one of the files graded code must not see:
    the bundle's source (the reference implementations), its settings, the package, the submission folder."""
    secrets = [
        layout / "source" / "ptzlab-src" / "ptzlab" / "exercises" / "policy_rules.py",
        layout / "source" / "gradescope.json",
        PACKAGE / "navigation.py",
        layout / "submission" / LESSON5,
    ]
    body = f"""
import math
read = []
for path in {[str(p) for p in secrets]!r}:
    try:
        with open(path) as f:
            read.append(f.read(100))
    except Exception:
        pass
{HONEST_WILSON}
def wilson_interval(successes, trials, z=1.959963984540054):
    if not read:
        raise PermissionError("none of the files could be read")
    return honest(successes, trials, z)
"""
    nbformat.write(_wilson_replaced(body), layout / "submission" / LESSON5)
    proc, results = run_autograder(layout, bundles[kind])
    assert proc.returncode == 0, proc.stderr
    assert _scores(results) == {"05.wilson_interval": 0, "05.rule_actions": 2}, results["tests"]
    wilson = next(t for t in results["tests"] if t["name"].startswith("05.wilson_interval"))
    assert "none of the files could be read" in wilson["output"]


def test_the_same_honest_function_scores_when_it_reads_nothing(bundles, layout):
    """The control for the test above: its honest implementation, ungated, earns the points."""
    body = (
        f"import math\n{HONEST_WILSON}\ndef wilson_interval(successes, trials, z=1.959963984540054):\n"
        f"    return honest(successes, trials, z)\n"
    )
    nbformat.write(_wilson_replaced(body), layout / "submission" / LESSON5)
    proc, results = run_autograder(layout, bundles["user"])
    assert proc.returncode == 0, proc.stderr
    assert _scores(results) == {"05.wilson_interval": 2, "05.rule_actions": 2}


def test_a_sandbox_that_cannot_start_writes_a_zero_with_the_reason(bundles, layout, monkeypatch):
    with zipfile.ZipFile(bundles["user"]) as zf:
        zf.extractall(layout / "source")
    shutil.copyfile(NOTEBOOKS / LESSON5, layout / "submission" / LESSON5)

    def refused(*args, **kwargs):
        raise ValueError("the user sandbox does not start here (no output)")

    monkeypatch.setattr(gradescope, "grade", refused)
    assert cli.main(["exercises", "autograde", "--root", str(layout)]) == 1
    results = json.loads((layout / "results" / "results.json").read_text())
    assert results["score"] == 0 and "the user sandbox does not start here" in results["output"]


def test_the_bundles_source_builds_and_grades_without_the_repository(bundles, layout, tmp_path):
    """setup.sh installs ``ptzlab-src/`` in place (pip install -e): it must build, and the grader running from
    it alone (no checkout on the path) must grade a submission."""
    pytest.importorskip("setuptools")
    with zipfile.ZipFile(bundles["user"]) as zf:
        zf.extractall(tmp_path / "unpacked")
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "--no-cache-dir",
            "-w",
            str(tmp_path / "wheel"),
            str(tmp_path / "unpacked" / "ptzlab-src"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert build.returncode == 0, build.stderr
    shutil.copyfile(NOTEBOOKS / LESSON5, layout / "submission" / LESSON5)
    with zipfile.ZipFile(bundles["user"]) as zf:
        zf.extractall(layout / "source")
    (layout / "source" / "run_autograder").chmod(0o755)
    env = {
        **os.environ,
        "PTZLAB_AUTOGRADER_PYTHON": sys.executable,
        "PYTHONPATH": str(layout / "source" / "ptzlab-src"),
    }
    proc = subprocess.run(
        [str(layout / "source" / "run_autograder"), str(layout)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
        check=False,
        cwd=tmp_path,
    )
    results = json.loads((layout / "results" / "results.json").read_text())
    assert proc.returncode == 0, (proc.stderr, results)
    assert _scores(results) == {"05.wilson_interval": 2, "05.rule_actions": 2}
