"""Grade submitted notebooks: the student's code returns data in a sandbox, the grader scores it.

For each grading run the grader draws every exercise's cases with a fresh secret seed
(:func:`secrets.randbits`; the notebooks' own checks keep their visible seed) and computes the package's
answers, in its own process. For each student and lesson, a confined child process
(:mod:`ptzlab.exercises.sandbox`, :mod:`ptzlab.exercises.runner`) executes only the notebook's exercise
cells (:func:`ptzlab.exercises.notebooks.exercise_cells`), calls each exercise's function on the cases
and writes the outputs as plain data (:mod:`ptzlab.exercises.plain_data`). The grader reads them with
size limits and compares them with :func:`ptzlab.exercises.checking.judge`. Nothing the child prints,
writes or patches sets a point: a forged output is only as good as the student's own answers.

A child that crashes, loops, prints without end or hits a limit costs the exercise it was on (the
others are run again in a fresh child); a notebook that cannot be read costs its lesson; every student
folder gets a row (:mod:`ptzlab.exercises.submissions`).

Output
    ``scores.csv``: one row per student: ``student``, one column per exercise id (``01.perlin_octave``
    ...) with the points earned, ``total`` and ``max``. ``scores.details.csv`` next to it: one row per
    student and exercise with ``notebook``, ``points``, ``max_points``, ``passed`` and ``message``.
    Rows are written (and flushed) as each student finishes; a text cell starting with ``= + - @`` (a
    spreadsheet formula) gets a leading ``'``.
"""
from __future__ import annotations

import csv
import json
import os
import secrets
import tempfile
import threading
import types
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ptzlab.exercises import exercises, total_points
from ptzlab.exercises.checking import Exercise, Outcome, judge, student_arguments
from ptzlab.exercises.notebooks import exercise_cells
from ptzlab.exercises.plain_data import PlainDataError, decode, dumps
from ptzlab.exercises.sandbox import Limits, Sandbox, read_limited
from ptzlab.exercises.submissions import Notebook, Submission, find_submissions
from ptzlab.progress import progress_bar

DEFAULT_TIMEOUT = 120.0  # seconds per notebook (one child process; NumPy only, no torch)
DEFAULT_CHECK_TIMEOUT = 30.0  # seconds per exercise
SCORE_FIELDS = ["student", "notebook", "exercise", "points", "max_points", "passed", "message"]


@dataclass
class CaseSet:
    """The cases of one grading run: per exercise its cases and the package's answers, and the file for the child."""

    cases: dict[str, list]
    wants: dict[str, list]
    file: Path


def draw_cases(folder: Path, seed: int | None = None) -> CaseSet:
    """Every exercise's cases drawn with ``seed`` (a fresh secret when None), answered by the package here."""
    seed = secrets.randbits(63) if seed is None else seed
    cases, wants, arguments = {}, {}, {}
    for exercise in exercises():
        drawn = exercise.cases(np.random.default_rng(seed))
        cases[exercise.name] = drawn
        wants[exercise.name] = [exercise.want(case) for case in drawn]
        arguments[exercise.name] = [student_arguments(case) for case in drawn]
    path = Path(folder) / "cases.json"
    path.write_text(dumps(arguments))
    return CaseSet(cases, wants, path)


# ------------------------------------------------------------------------------------------ one lesson
def grade_lesson(sandbox: Sandbox, slot: int, notebook: Notebook, items: list[Exercise], caseset: CaseSet,
                 check_timeout: float) -> dict[str, dict]:
    """``{exercise name: row}`` for one submitted notebook, run in as many children as its failures need."""
    nb = types.SimpleNamespace(cells=[types.SimpleNamespace(cell_type=t, source=s) for t, s in notebook.cells])
    cells = exercise_cells(nb, [e.name for e in items])
    rows: dict[str, dict] = {}
    pending = list(items)
    while pending:
        box = sandbox.make_box(slot, [notebook.path])
        try:
            run = sandbox.run(box, {"cells": cells, "exercises": [e.name for e in pending],
                                    "check_timeout": check_timeout}, caseset.file)
            found, started = _collect(box.out, pending, caseset, sandbox.limits, notebook)
        finally:
            sandbox.remove_box(box)
        rows.update(found)
        rest = [e for e in pending if e.name not in found]
        if not rest:
            break
        why = run.stopped or f"the graded process ended without its outputs ({_last_line(run)})"
        culprit = next((e for e in rest if e.name in started), None)
        if culprit is not None:  # stopped inside this exercise: it scores 0, the others run again
            rows[culprit.name] = _row(culprit, False, 0, f"{culprit.name} was stopped: {why}")
        elif not found:  # stopped before any exercise began (in the cells): all of them
            for exercise in rest:
                rows[exercise.name] = _row(exercise, False, 0, f"{exercise.name}: not graded: {why}")
            break
        pending = [e for e in rest if e is not culprit]
    return rows


def _last_line(run) -> str:
    lines = [line for line in run.tail.strip().splitlines() if line.strip()]
    return (lines[-1][:200] if lines else "no output") + (f", exit status {run.returncode}" if run.returncode else "")


def _collect(out: Path, items: list[Exercise], caseset: CaseSet, limits: Limits,
             notebook: Notebook) -> tuple[dict[str, dict], set[str]]:
    """The rows of the exercises whose outputs the child wrote, and the names of those it started."""
    started = {e.name for e in items if os.path.lexists(out / f"{e.name}.started")}
    cell_errors = _cell_errors(out)
    rows = {}
    for exercise in items:
        data = read_limited(out / f"{exercise.name}.json", limits.result_bytes)
        if data is None:
            continue
        try:
            record = json.loads(data)
            defined, calls, outcomes = _parse_record(record, limits)
        except (ValueError, RecursionError, PlainDataError) as err:
            rows[exercise.name] = _row(exercise, False, 0, f"{exercise.name}: its outputs are malformed ({err})")
            continue
        if calls:
            rows[exercise.name] = _row(exercise, False, 0, (
                f"{exercise.name} called {', '.join(calls)}: the package's own answers are not available to "
                f"graded code, so this exercise scores 0"))
        elif not defined:
            why = f"{exercise.name} is not defined in the exercise cells of {notebook.path.name}"
            notes = cell_errors + ([notebook.note] if notebook.note else [])
            rows[exercise.name] = _row(exercise, False, 0, why + (f" ({'; '.join(notes)})" if notes else ""))
        else:
            result = judge(exercise, caseset.cases[exercise.name], outcomes, caseset.wants[exercise.name])
            rows[exercise.name] = _row(exercise, result.passed, result.points, result.message)
    return rows, started


def _cell_errors(out: Path) -> list[str]:
    data = read_limited(out / "cells.json", 1 << 20)
    try:
        errors = json.loads(data)["errors"] if data else []
        return [str(e)[:300] for e in errors][:10] if isinstance(errors, list) else []
    except (ValueError, TypeError, KeyError, RecursionError):
        return []


def _parse_record(record, limits: Limits) -> tuple[bool, list[str], list[Outcome]]:
    if not isinstance(record, dict) or not isinstance(record.get("outcomes"), list):
        raise ValueError("not an output record")
    calls = record.get("package_calls", [])
    if not isinstance(calls, list) or not all(isinstance(c, str) for c in calls):
        raise ValueError("a malformed list of package calls")
    outcomes = []
    for item in record["outcomes"]:
        if not isinstance(item, dict):
            raise ValueError("an outcome that is not a record")
        if "value" in item:
            outcomes.append(Outcome(value=decode(item["value"], max_items=limits.result_bytes)))
        elif item.get("not_solved") is True:
            outcomes.append(Outcome(not_solved=True))
        elif isinstance(item.get("error"), str):
            outcomes.append(Outcome(error=item["error"][:600]))
        else:
            raise ValueError("an outcome without a value or an error")
    return bool(record.get("defined")), [c[:80] for c in calls[:5]], outcomes


def _row(exercise: Exercise, passed: bool, points: int, message: str) -> dict:
    return {"exercise": exercise.id, "points": int(points), "max_points": exercise.points, "passed": bool(passed),
            "message": message}


# ------------------------------------------------------------------------------------------ one student
def grade_student(sandbox: Sandbox, slot: int, submission: Submission, caseset: CaseSet,
                  check_timeout: float) -> tuple[dict, list[dict]]:
    """``(score line, detail rows)`` of one student; never raises for anything the student submitted."""
    graded: dict[str, tuple[str, dict]] = {}
    for lesson, notebook in sorted(submission.notebooks.items()):
        items = exercises(lesson)
        try:
            rows = grade_lesson(sandbox, slot, notebook, items, caseset, check_timeout)
        except Exception as err:  # e.g. a cell the parser cannot take (null bytes, absurd nesting)
            why = f"{notebook.path.name} could not be graded ({type(err).__name__}: {str(err)[:120]})"
            rows = {e.name: _row(e, False, 0, f"{e.name}: {why}") for e in items}
        for row in rows.values():
            graded[row["exercise"]] = (notebook.path.name, row)
    missing = "notebook not submitted" + (f" ({'; '.join(submission.notes)})" if submission.notes else "")
    line, details = {"student": submission.student}, []
    for exercise in exercises():
        name, row = graded.get(exercise.id, ("", _row(exercise, False, 0, missing)))
        line[exercise.id] = row["points"]
        details.append({"student": submission.student, "notebook": name, **row})
    line["total"] = sum(line[e.id] for e in exercises())
    line["max"] = total_points()
    return line, details


class ScoreTables:
    """``scores.csv`` and its details file, written row by row (flushed) and safe to open in a spreadsheet."""

    def __init__(self, out: Path):
        self.lock = threading.Lock()
        self.files = []
        self.writers = []
        for path, fields in ((out, ["student", *[e.id for e in exercises()], "total", "max"]),
                             (details_path(out), SCORE_FIELDS)):
            f = open(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600), "w", newline="")
            os.chmod(path, 0o600)
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            f.flush()
            self.files.append(f)
            self.writers.append(writer)

    def add(self, line: dict, details: list[dict]) -> None:
        with self.lock:
            self.writers[0].writerow(spreadsheet_safe(line))
            self.writers[1].writerows([spreadsheet_safe(d) for d in details])
            for f in self.files:
                f.flush()

    def close(self) -> None:
        for f in self.files:
            f.close()


def spreadsheet_safe(row: dict) -> dict:
    """``row`` with every text that a spreadsheet would read as a formula (``= + - @``, tab, CR) quoted by ``'``."""
    return {k: ("'" + v if isinstance(v, str) and v[:1] in ("=", "+", "-", "@", "\t", "\r") else v)
            for k, v in row.items()}


def grade(folder, out, timeout: float = DEFAULT_TIMEOUT, check_timeout: float = DEFAULT_CHECK_TIMEOUT,
          progress: bool = True, sandbox: str = "auto", jobs: int = 1, limits: Limits | None = None,
          hide=()) -> list[dict]:
    """Grade every student under ``folder`` and write the score tables.

    Parameters
    ----------
    folder : path-like
        Submissions (:mod:`ptzlab.exercises.submissions`).
    out : path-like
        The CSV score table; the per-exercise details go to ``<out without .csv>.details.csv``.
    timeout, check_timeout : float
        Seconds per notebook (wall clock and CPU) and per exercise.
    sandbox : str
        'auto', 'bwrap' or 'user' (:mod:`ptzlab.exercises.sandbox`).
    jobs : int
        Students graded at once (one child process each).
    hide : paths
        More folders graded code must not see, beside the package, its notebooks and ``folder`` (the
        Gradescope bundle's source and results folders, :mod:`ptzlab.exercises.gradescope`).

    Returns
    -------
    list of dict
        The rows of the score table (``student``, one key per exercise id, ``total``, ``max``), by student name.
    """
    import ptzlab

    out = Path(out).resolve()
    lessons = {e.name: e.notebook[:2] for e in exercises()}
    submissions = find_submissions(folder, lessons, skip=[out, details_path(out)])
    if not submissions:
        raise FileNotFoundError(f"no student folders or notebooks under {folder}")
    limits = limits or Limits(wall_seconds=timeout, cpu_seconds=int(timeout) + 1)
    package = Path(ptzlab.__file__).resolve().parent
    hide = [package, package.parent / "notebooks", Path(folder).resolve(), *(Path(p).resolve() for p in hide)]
    boxes = Sandbox(sandbox, hide=hide, hide_files=[out, details_path(out)], limits=limits)
    tables = ScoreTables(out)
    try:
        with tempfile.TemporaryDirectory(prefix="ptzlab-cases-") as private:
            caseset = draw_cases(Path(private))
            check_sandbox(boxes, caseset)
            lines = _grade_all(boxes, submissions, caseset, check_timeout, tables, max(1, int(jobs)), progress)
    finally:
        tables.close()
        boxes.close()
    return [lines[s.student] for s in submissions]


def check_sandbox(sandbox: Sandbox, caseset: CaseSet) -> None:
    """Run an empty job; ValueError with the child's last line when the sandbox cannot start here."""
    box = sandbox.make_box(0)
    try:
        run = sandbox.run(box, {"cells": [], "exercises": [], "check_timeout": 5.0}, caseset.file)
        if read_limited(box.out / "cells.json", 1 << 10) is None:
            raise ValueError(f"the {sandbox.kind} sandbox does not start here ({_last_line(run)}); "
                             f"try --sandbox user, or install bubblewrap")
    finally:
        sandbox.remove_box(box)


def _grade_all(boxes, submissions, caseset, check_timeout, tables, jobs, progress) -> dict:
    slots = list(range(jobs))
    slot_lock = threading.Lock()
    lines = {}

    def one(submission):
        with slot_lock:
            slot = slots.pop()
        try:
            return grade_student(boxes, slot, submission, caseset, check_timeout)
        finally:
            with slot_lock:
                slots.append(slot)

    bar = progress_bar(total=len(submissions), desc="grading", unit="student", disable=not progress)
    with bar, ThreadPoolExecutor(max_workers=jobs) as pool:
        for future in as_completed([pool.submit(one, s) for s in submissions]):
            line, details = future.result()
            tables.add(line, details)
            lines[line["student"]] = line
            bar.update(1)
    return lines


def details_path(out) -> Path:
    out = Path(out)
    return out.with_name(out.name[:-4] + ".details.csv" if out.name.endswith(".csv") else out.name + ".details.csv")
