"""Find each student's notebooks in a submission folder, trusting none of it.

Layout: ``DIR/<student>/`` holds a student's notebooks (at any depth inside it), or the notebooks lie
directly in ``DIR`` (one student, named after ``DIR``). Every student folder gets a :class:`Submission`,
with notes for what could not be used: a file that is not a notebook (not JSON, too large, a folder named
``x.ipynb``), a link that leads out of the student's folder (refused: it would grade someone else's
work), a student folder that is itself a link. A notebook's lesson is the two digits its name starts with
(``01_noise.ipynb``, ``01-alice.ipynb``); a name without them is matched by the exercise markers inside.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from ptzlab.exercises.notebooks import exercise_name

MAX_NOTEBOOK_BYTES = 32 << 20


@dataclass
class Notebook:
    """A submitted notebook that could be read: its file, lesson ('01' ...) and cells as ``(type, source)``."""

    path: Path
    lesson: str | None
    cells: list[tuple[str, str]]
    note: str = ""


@dataclass
class Submission:
    """One student: a name, the readable notebooks by lesson, and notes on what was refused."""

    student: str
    folder: Path
    notebooks: dict[str, Notebook] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def find_submissions(folder, lessons: dict[str, str], skip=()) -> list[Submission]:
    """Every student of ``folder`` (module docstring), in name order.

    Parameters
    ----------
    folder : path-like
    lessons : dict
        ``{exercise name: lesson digits}`` (the markers' names and the lessons they belong to).
    skip : paths
        Files to leave out (the grader's own outputs, when they lie inside ``folder``).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder} is not a folder")
    skip = {Path(p).resolve() for p in skip}
    entries = sorted(os.scandir(folder), key=lambda e: e.name)
    loose = [e for e in entries if e.name.endswith(".ipynb") and not e.is_dir(follow_symlinks=False)]
    found = []
    if loose:  # links among them are refused: they could lead into a student folder beside them
        found.append(_submission(folder.resolve().name, folder, [Path(e.path) for e in loose], lessons,
                                 links=False))
    for entry in entries:
        path = Path(entry.path)
        if path.resolve() in skip or entry.name.startswith(".") or not (entry.is_dir() or entry.is_symlink()):
            continue
        if entry.is_symlink():
            found.append(Submission(entry.name, path, notes=[f"the folder {entry.name} is a link: refused"]))
            continue
        found.append(_submission(entry.name, path, _notebook_paths(path), lessons))
    return found


def _notebook_paths(folder: Path) -> list[Path]:
    paths = []
    for here, dirs, files in os.walk(folder, followlinks=False):
        dirs[:] = sorted(d for d in dirs if d != ".ipynb_checkpoints")
        paths += [Path(here) / name for name in sorted(files + dirs) if name.endswith(".ipynb")]
    return paths


def _submission(student: str, folder: Path, paths: list[Path], lessons: dict, links: bool = True) -> Submission:
    submission = Submission(student, folder)
    real_folder = folder.resolve()
    for path in paths:
        if not links and path.is_symlink():
            submission.notes.append(f"{path.name} is a link: refused")
            continue
        notebook, note = read_notebook(path, real_folder, lessons)
        if note:
            submission.notes.append(note)
        if notebook is not None:
            if notebook.lesson is None:
                submission.notes.append(f"{path.name} holds no exercise of any lesson")
            else:  # one notebook per lesson: the last one by name
                submission.notebooks[notebook.lesson] = notebook
    return submission


def read_notebook(path: Path, student_folder: Path, lessons: dict) -> tuple[Notebook | None, str]:
    """``(notebook, note)``: the notebook when ``path`` is one inside ``student_folder``, else a note why not."""
    name = path.name
    if path.is_symlink():
        target = path.resolve()
        if not target.is_relative_to(student_folder):
            return None, f"{name} is a link to a file outside the student's folder: refused"
        path = target
    if not path.is_file():
        return None, f"{name} is not a notebook file (a folder or a special file)"
    if path.stat().st_size > MAX_NOTEBOOK_BYTES:
        return None, f"{name} is larger than {MAX_NOTEBOOK_BYTES >> 20} MB"
    try:
        with open(path, "rb") as f:
            nb = json.loads(f.read(MAX_NOTEBOOK_BYTES + 1))
        cells = [(str(c.get("cell_type")), _source(c)) for c in nb["cells"] if isinstance(c, dict)]
    except (OSError, ValueError, RecursionError, KeyError, TypeError) as err:
        return None, f"{name} is not a notebook ({type(err).__name__}: {str(err)[:80]})"
    marked = [lessons[n] for n in (exercise_name(s) for t, s in cells if t == "code") if n in lessons]
    by_name = name[:2] if name[:2] in set(lessons.values()) else None
    most_marked = max(set(marked), key=marked.count) if marked else None
    lesson = by_name or most_marked
    note = ""
    if by_name and marked and by_name not in marked:
        note = f"{name} holds the exercises of lesson {most_marked}, not {by_name}"
    return Notebook(path, lesson, cells, note), note


def _source(cell: dict) -> str:
    source = cell.get("source", "")
    if isinstance(source, list):
        source = "".join(s for s in source if isinstance(s, str))
    if not isinstance(source, str):
        raise TypeError("a cell's source is not text")
    return source
