"""Grading on Gradescope: an autograder bundle that runs ptzlab's sandboxed grader, one student per container.

``python -m ptzlab exercises gradescope --out autograder.zip`` writes the zip an instructor uploads as a
Gradescope programming assignment's autograder (Gradescope's "Autograder Specifications": ``setup.sh``
and ``run_autograder`` at the root of the zip, unpacked into ``/autograder/source``)::

    setup.sh          run once, as root, when Gradescope builds the image: apt-get Python (3.11 where
                      the archive has it) and bubblewrap; a venv in /opt/ptzlab-venv with the CPU build
                      of torch, the pinned environment (requirements.txt) and ptzlab-src/ installed in place
    run_autograder    run once per submission, as root: ``python -m ptzlab exercises autograde``
    gradescope.json   the grading settings: lessons, time limits, sandbox kind, visibility
    requirements.txt  environment.txt without its editable install
    ptzlab-src/       the package's source (pyproject.toml, README.md, ptzlab/) and the data grading
                      reads (assets/textures/: the exercises' cases render room views), laid out as a
                      checkout and installed in place (pip install -e): no notebook, no weights

``python -m ptzlab exercises autograde [--root /autograder]`` (what ``run_autograder`` calls; the root is
its first argument or ``$PTZLAB_AUTOGRADER_ROOT``, so a test can lay the folders out anywhere) copies the
submission's notebooks (``ROOT/submission``, at any depth; links kept as links, so the grader refuses those
leading out) into a private folder as one student, and grades it with :func:`ptzlab.exercises.grade.grade`
- the same grader as ``exercises grade``: fresh secret cases, the student's functions run in the sandbox,
their outputs compared in the grader's own process. The sandbox also hides ``ROOT/source`` (the package's
source: the reference implementations), ``ROOT/results`` and ``ROOT/submission`` from graded code. Then it
writes ``ROOT/results/results.json`` (through a temporary file and a rename, replacing whatever was there)::

    {"score": 25, "execution_time": 4, "output": "25 / 27 points ...", "stdout_visibility": "hidden",
     "visibility": "visible",
     "tests": [{"name": "01.perlin_octave: ...", "number": "1.1", "score": 3, "max_score": 3,
                "status": "passed", "output": "the check's message", "visibility": "visible"}, ...]}

one test per exercise of the bundle's lessons, its output the grader's message (what differs and a hint,
never the answer). Nothing the student's code prints or writes reaches this file. When grading cannot run
(the sandbox does not start), results.json says so with a score of 0 and the command exits 1.

The reference implementations ship in ``ptzlab-src/`` because the grader computes the answers; graded code
never sees them (the tests grade hostile submissions in a Gradescope layout to show it).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import stat
import tempfile
import time
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

from ptzlab.base.runtime import repo_root
from ptzlab.exercises import exercises
from ptzlab.exercises.grade import DEFAULT_CHECK_TIMEOUT, DEFAULT_TIMEOUT, details_path, grade
from ptzlab.exercises.sandbox import KINDS
from ptzlab.exercises.submissions import MAX_NOTEBOOK_BYTES

CONFIG = "gradescope.json"
VENV = "/opt/ptzlab-venv"
CPU_INDEX = "https://download.pytorch.org/whl/cpu"
VISIBILITIES = ("visible", "hidden", "after_due_date", "after_published")
STUDENT = "submission"  # the one student folder's name in the private copy
MAX_NOTEBOOKS = 100  # notebooks copied from one submission
#: The checkout's data folders that grading reads (the room world's textures); installed with the source.
RUNTIME_ASSETS = ("assets/textures",)
SKIPPED_PACKAGE_BYTES = (
    4 << 20
)  # package files this large (weights) stay out of the bundle: grading needs none
ZIP_DATE = (2020, 1, 1, 0, 0, 0)  # every entry's date: the same source gives the same zip


@dataclass
class Settings:
    """What ``gradescope.json`` holds: the bundle's grading settings.

    Attributes
    ----------
    lessons : list of str
        The notebooks' two digits ('01' ... '05') whose exercises the assignment grades.
    timeout, check_timeout : float
        Seconds per notebook and per exercise (``exercises grade --timeout / --check-timeout``).
    sandbox : str
        'auto', 'bwrap' or 'user' (:mod:`ptzlab.exercises.sandbox`).
    visibility : str
        Gradescope's visibility of the tests and the score: visible, hidden, after_due_date, after_published.
    """

    lessons: list
    timeout: float = DEFAULT_TIMEOUT
    check_timeout: float = DEFAULT_CHECK_TIMEOUT
    sandbox: str = "auto"
    visibility: str = "visible"

    def check(self) -> Settings:
        """The settings themselves; ValueError naming the first one out of range."""
        known = all_lessons()
        if (
            not isinstance(self.lessons, list)
            or not self.lessons
            or any(x not in known for x in self.lessons)
        ):
            raise ValueError(
                f"lessons must be a non-empty list of {', '.join(known)}, got {self.lessons!r}"
            )
        for name in ("timeout", "check_timeout"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not 0 < value <= 3600
            ):
                raise ValueError(f"{name} must be a number of seconds in (0, 3600], got {value!r}")
        if self.sandbox not in KINDS:
            raise ValueError(f"sandbox must be one of {', '.join(KINDS)}, got {self.sandbox!r}")
        if self.visibility not in VISIBILITIES:
            raise ValueError(
                f"visibility must be one of {', '.join(VISIBILITIES)}, got {self.visibility!r}"
            )
        return self


def all_lessons() -> list[str]:
    """The lessons that have exercises, as their two digits, in order."""
    return sorted({e.notebook[:2] for e in exercises()})


def parse_lessons(text: str | None) -> list[str]:
    """``'1,05'`` -> ``['01', '05']``; None or ``'all'`` -> every lesson; ValueError for an unknown one."""
    if text is None or text.strip() == "all":
        return all_lessons()
    found = []
    for part in (p.strip() for p in text.split(",")):
        digits = part.split("_", 1)[0]
        lesson = digits.zfill(2) if digits.isdigit() else part
        if lesson not in all_lessons():
            raise ValueError(
                f"--lessons: no lesson {part!r} (one of {', '.join(all_lessons())}, or all)"
            )
        if lesson not in found:
            found.append(lesson)
    return sorted(found)


# ------------------------------------------------------------------------------------------ the bundle
SETUP_SH = """#!/usr/bin/env bash
# Gradescope runs this once, as root, when it builds the autograder's image (Ubuntu): Python, bubblewrap
# (the grader's sandbox), and in {venv} the CPU build of torch, the pinned environment and ptzlab.
set -euo pipefail
SOURCE="$(cd "$(dirname "${{BASH_SOURCE[0]}}")" && pwd)"
VENV="${{PTZLAB_AUTOGRADER_VENV:-{venv}}}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq python3 python3-venv python3-pip bubblewrap
PYTHON=python3  # the course's Python 3.11 where the image's archive has it (Ubuntu 22.04), else the image's own
if apt-get install -y -qq python3.11 python3.11-venv >/dev/null 2>&1; then PYTHON=python3.11; fi
"$PYTHON" -m venv "$VENV"
"$VENV/bin/pip" install --no-cache-dir -q --upgrade pip
"$VENV/bin/pip" install --no-cache-dir -q '{torch}' --index-url {index}
"$VENV/bin/pip" install --no-cache-dir -q -r "$SOURCE/requirements.txt" --extra-index-url {index}
"$VENV/bin/pip" install --no-cache-dir -q --no-deps -e "$SOURCE/ptzlab-src"
"$VENV/bin/python" -m ptzlab exercises list
"""

RUN_AUTOGRADER = """#!/usr/bin/env bash
# Gradescope runs this once per submission, as root: grade ROOT/submission/ into ROOT/results/results.json.
# ROOT is /autograder unless the first argument or PTZLAB_AUTOGRADER_ROOT names another folder.
set -euo pipefail
ROOT="${{1:-${{PTZLAB_AUTOGRADER_ROOT:-/autograder}}}}"
PYTHON="${{PTZLAB_AUTOGRADER_PYTHON:-{venv}/bin/python}}"
cd /
exec "$PYTHON" -m ptzlab exercises autograde --root "$ROOT"
"""


def source_files(checkout: Path) -> list[tuple[Path, str]]:
    """``(file, name in the zip)`` for the package's source and :data:`RUNTIME_ASSETS` under ``ptzlab-src/``;
    ValueError outside a checkout."""
    package = checkout / "ptzlab"
    if not (checkout / "pyproject.toml").is_file() or not package.is_dir():
        raise ValueError(
            f"{checkout} is not a ptzlab checkout (no pyproject.toml beside ptzlab/): build the "
            f"bundle from a clone of the repository"
        )
    files = [(checkout / "pyproject.toml", "ptzlab-src/pyproject.toml")]
    files += [
        (checkout / n, f"ptzlab-src/{n}")
        for n in ("README.md", "LICENSE")
        if (checkout / n).is_file()
    ]
    # pyproject maps a package-data folder onto notebooks/: the folder must exist for the source to build, but the
    # instructor's notebooks (the solutions) never go into the bundle, only the folder's README
    files.append((checkout / "notebooks" / "README.md", "ptzlab-src/notebooks/README.md"))
    paths = [
        *package.rglob("*"),
        *(p for folder in RUNTIME_ASSETS for p in (checkout / folder).rglob("*")),
    ]
    for path in sorted(paths):
        if (
            path.is_file()
            and not path.is_symlink()
            and "__pycache__" not in path.parts
            and path.suffix not in (".pyc", ".lock")
            and path.stat().st_size < SKIPPED_PACKAGE_BYTES
        ):
            files.append((path, f"ptzlab-src/{path.relative_to(checkout).as_posix()}"))
    return files


def requirements(checkout: Path) -> tuple[str, str]:
    """``(requirements.txt text, the torch requirement)`` from the checkout's environment.txt."""
    path = checkout / "environment.txt"
    if not path.is_file():
        raise ValueError(f"{path} is missing: the bundle installs the pinned environment it names")
    lines = [
        line
        for line in path.read_text().splitlines()
        if not line.strip().startswith(("-e", "--editable"))
    ]
    torch = next(
        (
            line.split("#", 1)[0].split(";", 1)[0].strip()
            for line in lines
            if line.strip().startswith("torch")
            and line.strip()[5:6] in ("=", ">", "<", "~", "!", "")
        ),
        "torch",
    )
    return "\n".join(lines) + "\n", torch or "torch"


def build_bundle(out, settings: Settings, checkout: Path | None = None) -> list[str]:
    """Write the autograder zip to ``out`` (through a temporary name); return the names inside it.

    Parameters
    ----------
    out : path-like
        The zip to write.
    settings : Settings
        Written to ``gradescope.json``.
    checkout : Path, optional
        The repository whose package goes into ``ptzlab-src/`` (default: the one this package runs from).
    """
    settings.check()
    checkout = Path(checkout or repo_root())
    reqs, torch = requirements(checkout)
    texts = {
        "setup.sh": SETUP_SH.format(venv=VENV, torch=torch, index=CPU_INDEX),
        "run_autograder": RUN_AUTOGRADER.format(venv=VENV),
        CONFIG: json.dumps(asdict(settings), indent=1) + "\n",
        "requirements.txt": reqs,
    }
    files = source_files(checkout)
    out = Path(out)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.part")
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name, text in texts.items():
                info = zipfile.ZipInfo(name, ZIP_DATE)
                info.external_attr = (
                    (0o755 if name in ("setup.sh", "run_autograder") else 0o644) | stat.S_IFREG
                ) << 16
                info.compress_type = zipfile.ZIP_DEFLATED
                zf.writestr(info, text)
            for path, name in files:
                info = zipfile.ZipInfo(name, ZIP_DATE)
                info.external_attr = (0o644 | stat.S_IFREG) << 16
                info.compress_type = zipfile.ZIP_DEFLATED
                zf.writestr(info, path.read_bytes())
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return [*texts, *(name for _, name in files)]


# ------------------------------------------------------------------------------------------ grading
def load_settings(path: Path) -> Settings:
    """The bundle's ``gradescope.json``; ValueError naming what is wrong with it."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(
            f"{path} cannot be read as the bundle's settings ({type(err).__name__}: {err})"
        ) from None
    fields = set(Settings.__dataclass_fields__)
    if not isinstance(data, dict) or "lessons" not in data or set(data) - fields:
        raise ValueError(
            f"{path} must be a JSON object with lessons and at most {', '.join(sorted(fields))}"
        )
    return Settings(**data).check()


def copy_notebooks(submission: Path, dest: Path) -> list[str]:
    """Copy the folders and ``*.ipynb`` entries under ``submission`` to ``dest``; return notes on what was left.

    Links are copied as links (the grader refuses those that lead out of the student's folder); special
    files, notebooks over the grader's size limit and notebooks past the :data:`MAX_NOTEBOOKS`-th are left
    out with a note. Nothing is followed or read but the notebooks' bytes.
    """
    notes, count = [], 0
    dest.mkdir(parents=True)
    for here, dirs, files in os.walk(submission, followlinks=False):
        rel = Path(here).relative_to(submission)
        for name in sorted(dirs):
            if not os.path.islink(os.path.join(here, name)):
                (dest / rel / name).mkdir()
        for name in sorted(files + [d for d in dirs if os.path.islink(os.path.join(here, d))]):
            if not name.endswith(".ipynb"):
                continue
            src, target = Path(here) / name, dest / rel / name
            info = os.lstat(src)
            if count >= MAX_NOTEBOOKS:
                notes.append(f"{rel / name}: more than {MAX_NOTEBOOKS} notebooks, left out")
            elif stat.S_ISLNK(info.st_mode):
                os.symlink(os.readlink(src), target)
                count += 1
            elif not stat.S_ISREG(info.st_mode):
                notes.append(f"{rel / name} is not a regular file: left out")
            elif info.st_size > MAX_NOTEBOOK_BYTES:
                notes.append(f"{rel / name} is larger than {MAX_NOTEBOOK_BYTES >> 20} MB: left out")
            else:
                with open(src, "rb") as f, open(target, "wb") as g:
                    shutil.copyfileobj(f, g)
                count += 1
    return notes


def _unquote(text: str) -> str:
    """A score table's text as the grader wrote it, before :func:`~ptzlab.exercises.grade.spreadsheet_safe`."""
    return text[1:] if text[:1] == "'" and text[1:2] in ("=", "+", "-", "@", "\t", "\r") else text


def results_json(details: list[dict], settings: Settings, seconds: float, notes=()) -> dict:
    """Gradescope's results.json for one student from the grader's detail rows (its score table's details)."""
    by_id = {row["exercise"]: row for row in details}
    tests, numbers = [], {}
    for exercise in exercises():
        lesson = exercise.notebook[:2]
        if lesson not in settings.lessons:
            continue
        numbers[lesson] = numbers.get(lesson, 0) + 1
        row = by_id.get(exercise.id)
        score = int(row["points"]) if row else 0
        passed = bool(row) and row["passed"] in (True, "True")
        message = _unquote(row["message"]) if row else "not graded"
        tests.append(
            {
                "name": f"{exercise.id}: {exercise.title}",
                "number": f"{int(lesson)}.{numbers[lesson]}",
                "score": score,
                "max_score": exercise.points,
                "status": "passed" if passed else "failed",
                "output": message,
                "visibility": settings.visibility,
            }
        )
    total, most = sum(t["score"] for t in tests), sum(t["max_score"] for t in tests)
    summary = (
        f"{total} / {most} points on the exercises of notebook{'s' if len(settings.lessons) > 1 else ''} "
        f"{', '.join(settings.lessons)}. Each exercise was run on cases drawn afresh for this grading "
        f"run and its outputs compared with ptzlab's own; only the exercise cells were run."
    )
    return {
        "score": total,
        "execution_time": round(seconds),
        "output": "\n".join([summary, *notes]),
        "stdout_visibility": "hidden",
        "visibility": settings.visibility,
        "tests": tests,
    }


def failed_json(settings: Settings | None, seconds: float, why: str) -> dict:
    """results.json when grading could not run: score 0 and the reason (for the instructor)."""
    return {
        "score": 0,
        "execution_time": round(seconds),
        "stdout_visibility": "hidden",
        "visibility": settings.visibility if settings else "visible",
        "output": f"The autograder could not grade this submission: {why}. Please tell your instructor.",
    }


def autograde(root, progress: bool = False) -> tuple[dict, bool]:
    """Grade ``ROOT/submission`` into ``ROOT/results/results.json`` (module docstring).

    Returns
    -------
    (dict, bool)
        The results written, and whether grading ran (False: the results say why it could not).

    Raises
    ------
    ValueError
        ``ROOT`` is not an autograder layout (no ``submission/`` folder, no readable ``source/gradescope.json``).
    """
    start = time.monotonic()
    root = Path(root).resolve()
    submission, results, source = root / "submission", root / "results", root / "source"
    if not submission.is_dir():
        raise ValueError(
            f"{submission} is not a folder: run_autograder needs Gradescope's layout under {root}"
        )
    settings = load_settings(source / CONFIG)
    results.mkdir(parents=True, exist_ok=True)
    ran = False
    try:
        with tempfile.TemporaryDirectory(prefix="ptzlab-gradescope-") as private:
            os.chmod(private, 0o700)
            classroom = Path(private) / "class"
            notes = copy_notebooks(submission, classroom / STUDENT)
            out = Path(private) / "scores.csv"
            grade(
                classroom,
                out,
                settings.timeout,
                settings.check_timeout,
                progress=progress,
                sandbox=settings.sandbox,
                hide=[source, results, submission],
            )
            with open(details_path(out), newline="") as f:
                details = list(csv.DictReader(f))
        data, ran = results_json(details, settings, time.monotonic() - start, notes), True
    except ValueError as err:  # the sandbox cannot start here
        data = failed_json(settings, time.monotonic() - start, str(err))
    _write_results(results / "results.json", data)
    return data, ran


def _write_results(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    if (
        os.path.lexists(path) and not path.is_file()
    ):  # a link or a folder planted there: replaced, not followed
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
    with open(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o644), "w") as f:
        json.dump(data, f, indent=1)
        f.write("\n")
    os.replace(tmp, path)
