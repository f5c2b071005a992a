"""Grade submitted notebooks: run the exercise cells, check each function, write a score table.

Grading does not execute the whole notebook. For each submitted notebook a fresh Python process
(``python -m ptzlab.exercises.grade NOTEBOOK``) runs only its exercise cells
(:func:`ptzlab.exercises.notebooks.exercise_cells`), in order and in one namespace, with the test flag
set, then calls each exercise's checker on the function the cells defined. A crash, an endless loop
(each check is stopped after ``check_timeout`` seconds, the whole notebook after ``timeout``) or a
syntax error costs that exercise's points and is reported in its message; it never stops the grading
of the others. This is isolation, not a sandbox: student code runs with the grader's rights.

Layout of a submission folder: ``DIR/<student>/*.ipynb`` (one folder per student, any depth), or
notebooks directly in ``DIR`` (one student, named after ``DIR``). A notebook is matched to its lesson by
the two digits its name starts with (``01_noise.ipynb``, ``01-alice.ipynb``); names without them are
matched by the exercise markers inside.

Output
    ``scores.csv``: one row per student: ``student``, one column per exercise id (``01.perlin_octave``
    ...) with the points earned, ``total`` and ``max``. ``scores.details.csv`` next to it: one row per
    student and exercise with ``notebook``, ``points``, ``max_points``, ``passed`` and ``message``.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from ptzlab.exercises import exercises, get, total_points
from ptzlab.exercises.checking import run_check
from ptzlab.exercises.notebooks import exercise_cells, exercise_name

DEFAULT_TIMEOUT = 180.0  # seconds per notebook (importing torch and the checks take a few)
DEFAULT_CHECK_TIMEOUT = 30.0  # seconds per exercise


class _CheckTimeout(BaseException):  # not an Exception: the checks catch those from student code
    pass


def _alarm(seconds: float):
    if not hasattr(signal, "SIGALRM"):
        return None

    def handler(signum, frame):
        raise _CheckTimeout()

    previous = signal.signal(signal.SIGALRM, handler)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    return previous


def _disarm(previous) -> None:
    if previous is None:
        return
    signal.setitimer(signal.ITIMER_REAL, 0)
    signal.signal(signal.SIGALRM, previous)


def notebook_key(path: Path, nb=None) -> str | None:
    """The lesson a submitted notebook belongs to, as its two digits ('01' ... '05'), or None."""
    lessons = {e.notebook[:2] for e in exercises()}
    if path.name[:2] in lessons:
        return path.name[:2]
    if nb is not None:
        for cell in nb.cells:
            name = exercise_name(cell.source) if cell.cell_type == "code" else None
            if name is not None:
                try:
                    return get(name).notebook[:2]
                except KeyError:
                    continue
    return None


def grade_notebook(path, check_timeout: float = DEFAULT_CHECK_TIMEOUT) -> list[dict]:
    """Grade one notebook in this process (the grader runs it in a fresh one).

    Returns
    -------
    list of dict
        One per exercise of the notebook's lesson: ``exercise``, ``points``, ``max_points``, ``passed``,
        ``message``.
    """
    import nbformat

    path = Path(path)
    nb = nbformat.read(path, as_version=4)
    key = notebook_key(path, nb)
    if key is None:
        return []
    items = exercises(key)
    namespace = {"__name__": "__exercises__"}
    cell_errors: list[str] = []
    for index, source in exercise_cells(nb, [e.name for e in items]):
        previous = _alarm(check_timeout)
        try:
            exec(compile(source, f"{path.name} cell {index}", "exec"), namespace)
        except _CheckTimeout:
            cell_errors.append(f"cell {index} ran longer than {check_timeout:.0f} s")
        except BaseException as err:  # SystemExit, KeyboardInterrupt from student code too
            cell_errors.append(f"cell {index} raised {type(err).__name__}: {err}")
        finally:
            _disarm(previous)
    rows = []
    for exercise in items:
        fn = namespace.get(exercise.name)
        if not callable(fn):
            why = f"{exercise.name} is not defined in the notebook's exercise cells"
            if cell_errors:
                why += " (" + "; ".join(cell_errors) + ")"
            rows.append(_row(exercise, False, 0, why))
            continue
        previous = _alarm(check_timeout)
        try:
            result = run_check(exercise, fn)
            rows.append(_row(exercise, result.passed, result.points, result.message))
        except _CheckTimeout:
            rows.append(_row(exercise, False, 0, f"{exercise.name}: the check ran longer than {check_timeout:.0f} s"))
        except BaseException as err:
            rows.append(_row(exercise, False, 0, f"{exercise.name}: grading failed with {type(err).__name__}: {err}"))
        finally:
            _disarm(previous)
    return rows


def _row(exercise, passed: bool, points: int, message: str) -> dict:
    return {"exercise": exercise.id, "points": int(points), "max_points": exercise.points, "passed": bool(passed),
            "message": message}


def _grade_in_subprocess(path: Path, timeout: float, check_timeout: float) -> list[dict] | str:
    env = dict(os.environ, PTZLAB_TEST="1", MPLBACKEND="Agg")
    cmd = [sys.executable, "-m", "ptzlab.exercises.grade", str(path), "--check-timeout", str(check_timeout)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return f"grading {path.name} took longer than {timeout:.0f} s"
    lines = [line for line in proc.stdout.splitlines() if line.startswith("PTZLAB_GRADE ")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        return f"grading {path.name} failed ({tail})"
    return json.loads(lines[-1][len("PTZLAB_GRADE "):])


def find_submissions(folder) -> dict[str, list[Path]]:
    """``{student: [notebooks]}`` for a submission folder (see the module docstring)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder} is not a folder")
    found: dict[str, list[Path]] = {}
    for path in sorted(folder.rglob("*.ipynb")):
        if ".ipynb_checkpoints" in path.parts:
            continue
        parent = path.parent.relative_to(folder).as_posix()
        student = folder.resolve().name if parent == "." else parent
        found.setdefault(student, []).append(path)
    return found


def grade(folder, out, timeout: float = DEFAULT_TIMEOUT, check_timeout: float = DEFAULT_CHECK_TIMEOUT,
          progress: bool = True) -> list[dict]:
    """Grade every submitted notebook under ``folder`` and write the score tables.

    Parameters
    ----------
    folder : path-like
        Submissions (module docstring).
    out : path-like
        The CSV score table; the per-exercise details go to ``<out without .csv>.details.csv``.
    timeout, check_timeout : float
        Seconds per notebook and per exercise.

    Returns
    -------
    list of dict
        The rows of the score table (``student``, one key per exercise id, ``total``, ``max``).
    """
    items = exercises()
    submissions = find_submissions(folder)
    if not submissions:
        raise FileNotFoundError(f"no notebooks under {folder}")
    table, details = [], []
    for student, paths in submissions.items():
        by_lesson: dict[str, Path] = {}
        for path in paths:  # one notebook per lesson: the last one by name
            key = path.name[:2] if path.name[:2] in {e.notebook[:2] for e in items} else None
            if key is None:
                import nbformat

                key = notebook_key(path, nbformat.read(path, as_version=4))
            if key is not None:
                by_lesson[key] = path
        graded: dict[str, tuple[str, dict]] = {}
        for key, path in sorted(by_lesson.items()):
            if progress:
                print(f"grading {student}: {path.name}", file=sys.stderr)
            rows = _grade_in_subprocess(path, timeout, check_timeout)
            if isinstance(rows, str):
                rows = [_row(e, False, 0, rows) for e in exercises(key)]
            for row in rows:
                graded[row["exercise"]] = (path.name, row)
        line = {"student": student}
        for exercise in items:
            name, row = graded.get(exercise.id, ("", _row(exercise, False, 0, "notebook not submitted")))
            line[exercise.id] = row["points"]
            details.append({"student": student, "notebook": name, **row})
        line["total"] = sum(line[e.id] for e in items)
        line["max"] = total_points()
        table.append(line)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["student", *[e.id for e in items], "total", "max"])
        writer.writeheader()
        writer.writerows(table)
    with details_path(out).open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["student", "notebook", "exercise", "points", "max_points", "passed",
                                               "message"])
        writer.writeheader()
        writer.writerows(details)
    return table


def details_path(out) -> Path:
    out = Path(out)
    return out.with_name(out.name[:-4] + ".details.csv" if out.name.endswith(".csv") else out.name + ".details.csv")


def main(argv: list[str] | None = None) -> int:
    """``python -m ptzlab.exercises.grade NOTEBOOK``: grade one notebook, print one ``PTZLAB_GRADE <json>`` line."""
    parser = argparse.ArgumentParser(prog="python -m ptzlab.exercises.grade")
    parser.add_argument("notebook")
    parser.add_argument("--check-timeout", type=float, default=DEFAULT_CHECK_TIMEOUT)
    args = parser.parse_args(argv)
    rows = grade_notebook(args.notebook, args.check_timeout)
    sys.stdout.flush()
    print("PTZLAB_GRADE " + json.dumps(rows), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
