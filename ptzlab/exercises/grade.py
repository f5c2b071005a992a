"""Grade submitted notebooks: the student's code returns data in a sandbox, the grader scores it.

For each grading run the grader draws every exercise's cases with a fresh secret seed
(:func:`secrets.randbits`; the notebooks' own checks keep their visible seed) and computes the package's
answers, in its own process; neither is ever written to disk. For each student and lesson, a child
process in an allowlist box (:mod:`ptzlab.exercises.sandbox`, :mod:`ptzlab.exercises.runner`) executes
only the notebook's exercise cells (found by :mod:`ptzlab.exercises.submissions` in a memory-capped
reader), calls each exercise's function on the case inputs and sends the outputs back as plain data
(:mod:`ptzlab.exercises.plain_data`). The grader reads them with size limits and compares them with
:func:`ptzlab.exercises.checking.judge`. Nothing the child prints, writes or patches sets a point: a
forged output is only as good as the student's own answers.

A child that crashes, loops (past ``check_timeout``, enforced by the grader too), prints without end or
hits a limit costs the exercise it was on (the others are run again in a fresh child, all of them
within the notebook's ``timeout``); a notebook that cannot be read costs its lesson; every student
folder gets a row.

Output
    ``scores.csv``: one row per student: ``student``, one column per exercise id (``01.perlin_octave``
    ...) with the points earned, ``total`` and ``max``. ``scores.details.csv`` next to it: one row per
    student and exercise with ``notebook``, ``points``, ``max_points``, ``passed`` and ``message``
    (scrubbed of the grader's paths). One grading run at a time writes them (a lock beside each);
    they are rewritten whole and renamed into place as each student finishes, so that a stopped run
    leaves a whole table of the students finished. Text cells are neutralised
    (:func:`spreadsheet_safe`).
"""

from __future__ import annotations

import contextlib
import csv
import glob
import os
import re
import secrets
import threading
import time
import unicodedata
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ptzlab.base.data_paths import package_dir
from ptzlab.base.output_files import acquire_lock, lock_path
from ptzlab.base.progress import progress_bar
from ptzlab.exercises import exercises, total_points
from ptzlab.exercises.checking import Exercise, Outcome, judge, student_arguments
from ptzlab.exercises.plain_data import PlainDataError, decode, dumps
from ptzlab.exercises.sandbox import Limits, Sandbox
from ptzlab.exercises.submissions import Notebook, Submission, find_submissions

DEFAULT_TIMEOUT = 120.0  # seconds per notebook (one child process; NumPy only, no torch)
DEFAULT_CHECK_TIMEOUT = 30.0  # seconds per exercise
SCORE_FIELDS = ["student", "notebook", "exercise", "points", "max_points", "passed", "message"]


@dataclass
class CaseSet:
    """The cases of one grading run: per exercise its cases, the package's answers and the student's arguments.

    Nothing of it is written to disk: each graded child gets its lesson's arguments through an
    anonymous in-memory file (:meth:`text`), the answers never leave the grader's process.
    """

    cases: dict[str, list]
    wants: dict[str, list]
    arguments: dict[str, list]

    def text(self, names) -> str:
        """The arguments of the exercises ``names`` as plain-data text."""
        return dumps({name: self.arguments[name] for name in names})


def draw_cases(folder=None, seed: int | None = None) -> CaseSet:
    """Every exercise's cases drawn with ``seed`` (a fresh secret when None), answered by the package here.

    ``folder`` is accepted for compatibility and not used: nothing of the cases is written anywhere.
    """
    seed = secrets.randbits(63) if seed is None else seed
    cases, wants, arguments = {}, {}, {}
    for exercise in exercises():
        drawn = exercise.cases(np.random.default_rng(seed))
        cases[exercise.name] = drawn
        wants[exercise.name] = [exercise.want(case) for case in drawn]
        arguments[exercise.name] = [student_arguments(case) for case in drawn]
    return CaseSet(cases, wants, arguments)


# ------------------------------------------------------------------------------------------ one lesson
def grade_lesson(
    sandbox: Sandbox,
    slot: int,
    notebook: Notebook,
    items: list[Exercise],
    caseset: CaseSet,
    check_timeout: float,
    timeout: float | None = None,
) -> dict[str, dict]:
    """``{exercise name: row}`` for one submitted notebook, run in as many children as its failures need.

    Each exercise (and each cell) is stopped after ``check_timeout`` seconds, by the child's alarm or,
    should the child ignore it, by the grader; all the children of the lesson share ``timeout`` seconds
    (default the sandbox's wall limit).
    """
    budget = sandbox.limits.wall_seconds if timeout is None else timeout
    began = time.perf_counter()
    rows: dict[str, dict] = {}
    pending = list(items)
    while pending:
        left = budget - (time.perf_counter() - began)
        if left <= 0:
            for exercise in pending:
                rows[exercise.name] = _row(
                    exercise,
                    False,
                    0,
                    f"{exercise.name}: not graded: the notebook's {budget:.0f} s ran out",
                )
            break
        box = sandbox.make_box(slot)
        try:
            names = [e.name for e in pending]
            run = sandbox.run(
                box,
                {"cells": notebook.cells, "exercises": names, "check_timeout": check_timeout},
                caseset.text(names),
                phase_seconds=check_timeout,
                wall_seconds=left,
            )
        finally:
            sandbox.remove_box(box)
        found, started = _collect(run.records, pending, caseset, sandbox, notebook)
        rows.update(found)
        rest = [e for e in pending if e.name not in found]
        if not rest:
            break
        why = run.stopped or f"the graded process ended without its outputs ({_last_line(run)})"
        culprit = next((e for e in rest if e.name == run.phase), None) or next(
            (e for e in rest if e.name in started), None
        )
        if culprit is not None:  # stopped inside this exercise: it scores 0, the others run again
            rows[culprit.name] = _row(culprit, False, 0, f"{culprit.name} was stopped: {why}")
        elif not found:  # stopped before any exercise began (in the cells): all of them
            for exercise in rest:
                rows[exercise.name] = _row(
                    exercise, False, 0, f"{exercise.name}: not graded: {why}"
                )
            break
        pending = [e for e in rest if e is not culprit]
    return rows


def _last_line(run) -> str:
    lines = [line for line in run.tail.strip().splitlines() if line.strip()]
    return (lines[-1][:200] if lines else "no output") + (
        f", exit status {run.returncode}" if run.returncode else ""
    )


def _collect(
    records: list, items: list[Exercise], caseset: CaseSet, sandbox: Sandbox, notebook: Notebook
) -> tuple[dict[str, dict], set[str]]:
    """The rows of the exercises whose records the child sent, and the names of those it started."""
    limits = sandbox.limits
    wanted = {e.name: e for e in items}
    started = {
        r["start"] for r in records if isinstance(r, dict) and isinstance(r.get("start"), str)
    }
    cell_errors = next(
        (
            [sandbox.scrub(str(e)[:300]) for e in r["cells"][:10]]
            for r in records
            if isinstance(r, dict) and isinstance(r.get("cells"), list)
        ),
        [],
    )
    rows = {}
    for record in records:
        if (
            not (isinstance(record, dict) and record.get("exercise") in wanted)
            or record["exercise"] in rows
        ):
            continue
        exercise = wanted[record["exercise"]]
        try:
            defined, calls, outcomes = _parse_record(record.get("record"), limits)
        except (ValueError, TypeError, RecursionError, PlainDataError) as err:
            rows[exercise.name] = _row(
                exercise, False, 0, f"{exercise.name}: its outputs are malformed ({err})"
            )
            continue
        if calls:
            rows[exercise.name] = _row(
                exercise,
                False,
                0,
                (
                    f"{exercise.name} called {', '.join(calls)}: the package's own answers are not available to "
                    f"graded code, so this exercise scores 0"
                ),
            )
        elif not defined:
            why = f"{exercise.name} is not defined in the exercise cells of {notebook.path.name}"
            notes = cell_errors + ([notebook.note] if notebook.note else [])
            rows[exercise.name] = _row(
                exercise, False, 0, why + (f" ({'; '.join(notes)})" if notes else "")
            )
        else:
            result = judge(
                exercise, caseset.cases[exercise.name], outcomes, caseset.wants[exercise.name]
            )
            rows[exercise.name] = _row(
                exercise, result.passed, result.points, sandbox.scrub(result.message)
            )
    for (
        record
    ) in records:  # a record cut short or not JSON: the exercise whose record it was, if named
        if isinstance(record, dict) and "malformed" in record:
            for name in wanted:
                if f'"exercise": "{name}"' in record["malformed"] and name not in rows:
                    rows[name] = _row(wanted[name], False, 0, f"{name}: its outputs are malformed")
    return rows, started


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
    return {
        "exercise": exercise.id,
        "points": int(points),
        "max_points": exercise.points,
        "passed": bool(passed),
        "message": message,
    }


# ------------------------------------------------------------------------------------------ one student
def grade_student(
    sandbox: Sandbox,
    slot: int,
    submission: Submission,
    caseset: CaseSet,
    check_timeout: float,
    timeout: float | None = None,
) -> tuple[dict, list[dict]]:
    """``(score line, detail rows)`` of one student; never raises for anything the student submitted.

    ``timeout``: seconds for each notebook, all its children together (default the sandbox's wall limit).
    """
    graded: dict[str, tuple[str, dict]] = {}
    for lesson, notebook in sorted(submission.notebooks.items()):
        items = exercises(lesson)
        try:
            rows = grade_lesson(sandbox, slot, notebook, items, caseset, check_timeout, timeout)
        except (
            Exception
        ) as err:  # the grader's own failure on this notebook: it costs this lesson only
            why = (
                f"{notebook.path.name} could not be graded ({type(err).__name__}: {str(err)[:120]})"
            )
            rows = {e.name: _row(e, False, 0, f"{e.name}: {why}") for e in items}
        for row in rows.values():
            graded[row["exercise"]] = (notebook.path.name, row)
    missing = "notebook not submitted" + (
        f" ({'; '.join(submission.notes)})" if submission.notes else ""
    )
    line, details = {"student": submission.student}, []
    for exercise in exercises():
        name, row = graded.get(exercise.id, ("", _row(exercise, False, 0, missing)))
        line[exercise.id] = row["points"]
        details.append(
            {
                "student": submission.student,
                "notebook": name,
                **row,
                "message": sandbox.scrub(row["message"]),
            }
        )
    line["total"] = sum(line[e.id] for e in exercises())
    line["max"] = total_points()
    return line, details


class ScoreTables:
    """``scores.csv`` and its details file: one writer each, always whole, safe to open in a spreadsheet.

    Creating it takes an exclusive lock beside each file (``<file>.lock``, opened without following
    links; :class:`ptzlab.base.output_files.OutputBusy` at once when another grading run holds it). Each
    :meth:`add` writes both tables anew to a private file beside the old one and renames it over it
    (which replaces a link planted at the name rather than following it): a reader, a kill or a full
    disk only ever sees the previous table or the new one. Every text cell is :func:`spreadsheet_safe`.
    """

    def __init__(self, out: Path):
        self.paths = [Path(out), details_path(out)]
        self.fields = [["student", *[e.id for e in exercises()], "total", "max"], SCORE_FIELDS]
        self.rows: list[list[dict]] = [[], []]
        self.lock = threading.Lock()
        self.locks = []
        try:
            for path in self.paths:
                self.locks.append(acquire_lock(path, "--out", "another grading run"))
        except BaseException:
            self.close()
            raise
        for path in (
            self.paths
        ):  # files of a writer that was killed mid-write (we hold the lock: no one writes)
            for stale in path.parent.glob(f".{glob.escape(path.name)}.*.part"):
                with contextlib.suppress(OSError):
                    os.unlink(stale)

    def add(self, line: dict, details: list[dict]) -> None:
        with self.lock:
            self.rows[0].append(spreadsheet_safe(line))
            self.rows[1].extend(spreadsheet_safe(d) for d in details)
            for path, fields, rows in zip(self.paths, self.fields, self.rows):
                _write_whole(path, fields, rows)

    def close(self) -> None:
        for fd, lock in reversed(self.locks):
            with contextlib.suppress(OSError):
                os.unlink(lock)
            with contextlib.suppress(OSError):
                os.close(fd)
        self.locks = []


def _write_whole(path: Path, fields: list[str], rows: list[dict]) -> None:
    part = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.part")
    fd = os.open(part, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
    try:
        with open(fd, "w", newline="", encoding="utf-8", closefd=False) as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)
            f.flush()
            os.fsync(fd)
        os.close(fd)
        fd = -1
        os.replace(part, path)
    except BaseException:
        if fd >= 0:
            os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(part)
        raise


#: Characters a terminal or a spreadsheet acts on: ANSI escape sequences, then every control and format
#: character (CR, LF and tab become spaces; bidi overrides, zero-width and other invisible ones go).
ANSI = re.compile(r"\x1b(\[[0-?]*[ -/]*[@-~]|\][^\x07\x1b]*(\x07|\x1b\\)?|[@-_]?)")
FORMULA_START = ("=", "+", "-", "@")


def neutral_text(text: str) -> str:
    """``text`` safe for a terminal and a spreadsheet (see :func:`spreadsheet_safe`)."""
    try:
        text = text.encode("utf-8", "surrogateescape").decode("utf-8", "replace")
    except UnicodeError:  # a lone surrogate that no file name made
        text = text.encode("utf-8", "replace").decode("utf-8", "replace")
    text = ANSI.sub("", text)
    kept = []
    for c in text:
        kind = unicodedata.category(c)
        if c in "\t\r\n" or kind in ("Zl", "Zp"):
            kept.append(" ")
        elif kind not in ("Cc", "Cf"):
            kept.append(c)
    parts = "".join(kept).split(";")
    return ";".join("'" + p if p.lstrip(" ").startswith(FORMULA_START) else p for p in parts)


def spreadsheet_safe(row: dict) -> dict:
    """``row`` with every text neutralised: ANSI escapes, control and bidi characters stripped (CR, LF, tab
    as spaces), and a ``'`` before any text, or part after a ``;``, that a spreadsheet would read as a
    formula (``= + - @``)."""
    return {k: neutral_text(v) if isinstance(v, str) else v for k, v in row.items()}


def grade(
    folder,
    out,
    timeout: float = DEFAULT_TIMEOUT,
    check_timeout: float = DEFAULT_CHECK_TIMEOUT,
    progress: bool = True,
    sandbox: str = "auto",
    jobs: int = 1,
    limits: Limits | None = None,
    hide=(),
) -> list[dict]:
    """Grade every student under ``folder`` and write the score tables.

    Parameters
    ----------
    folder : path-like
        Submissions (:mod:`ptzlab.exercises.submissions`).
    out : path-like
        The CSV score table; the per-exercise details go to ``<out without .csv>.details.csv``.
    timeout, check_timeout : float
        Seconds per notebook (wall clock and CPU, all its children together) and per exercise.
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

    Raises
    ------
    OutputBusy
        another grading run writes ``out``; ValueError when no box can be built here; FileNotFoundError
        when ``folder`` holds no student.
    """
    out = Path(os.path.abspath(out))
    tables = ScoreTables(out)  # first: a second writer of the same tables refuses before any work
    try:
        lessons = {e.name: e.notebook[:2] for e in exercises()}
        skip = [out, details_path(out), lock_path(out), lock_path(details_path(out))]
        submissions = find_submissions(folder, lessons, skip=skip)
        if not submissions:
            raise FileNotFoundError(f"no student folders or notebooks under {folder}")
        limits = limits or Limits(wall_seconds=timeout, cpu_seconds=int(timeout) + 1)
        package = package_dir()
        hide = [package.parent, Path(folder).resolve(), *(Path(p).resolve() for p in hide)]
        boxes = Sandbox(sandbox, hide=hide, hide_files=[out, details_path(out)], limits=limits)
        try:
            caseset = draw_cases()
            check_sandbox(boxes, caseset)
            lines = _grade_all(
                boxes,
                submissions,
                caseset,
                check_timeout,
                timeout,
                tables,
                max(1, int(jobs)),
                progress,
            )
        finally:
            boxes.close()
    finally:
        tables.close()
    return [lines[s.student] for s in submissions]


def check_sandbox(sandbox: Sandbox, caseset: CaseSet) -> None:
    """Run an empty job; ValueError with the child's last line when the sandbox cannot start here."""
    box = sandbox.make_box(0)
    try:
        run = sandbox.run(
            box, {"cells": [], "exercises": [], "check_timeout": 5.0}, caseset.text([])
        )
    finally:
        sandbox.remove_box(box)
    if not any(isinstance(r, dict) and r.get("cells") == [] for r in run.records):
        raise ValueError(
            f"the {sandbox.kind} sandbox does not start here ({_last_line(run)}); "
            f"try --sandbox user as root, or install bubblewrap"
        )


def _grade_all(boxes, submissions, caseset, check_timeout, timeout, tables, jobs, progress) -> dict:
    slots = list(range(jobs))
    slot_lock = threading.Lock()
    lines = {}

    def one(submission):
        with slot_lock:
            slot = slots.pop()
        try:
            return grade_student(boxes, slot, submission, caseset, check_timeout, timeout)
        except (
            Exception
        ) as err:  # a failure of the grader's own on one student costs that student's row only
            return _failed_student(
                submission, f"could not be graded ({type(err).__name__}: {str(err)[:120]})"
            )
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


def _failed_student(submission: Submission, why: str) -> tuple[dict, list[dict]]:
    line, details = {"student": submission.student}, []
    for exercise in exercises():
        line[exercise.id] = 0
        details.append(
            {"student": submission.student, "notebook": "", **_row(exercise, False, 0, why)}
        )
    line["total"], line["max"] = 0, total_points()
    return line, details


def details_path(out) -> Path:
    out = Path(out)
    return out.with_name(
        out.name[:-4] + ".details.csv" if out.name.endswith(".csv") else out.name + ".details.csv"
    )
