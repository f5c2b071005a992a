"""Find each student's notebooks in a submission folder, trusting none of it.

Layout: ``DIR/<student>/`` holds a student's notebooks (at any depth inside it, up to
:data:`MAX_DEPTH` folders down), or the notebooks lie directly in ``DIR`` (one student, named after
``DIR``). Every student folder gets a :class:`Submission`, with notes for what could not be used: a file
that is not a notebook (not JSON, too large, a folder named ``x.ipynb``), a link (refused: it could
lead into someone else's work, or change between the grader's look and its read), a student folder that
is itself a link, folders nested too deep or too many files. A notebook's lesson is the two digits its
name starts with (``01_noise.ipynb``, ``01-alice.ipynb``); a name without them is matched by the exercise
markers inside.

The folders are walked by descriptor, never by path, without following links (``openat`` with
``O_NOFOLLOW``), and each notebook is read once, here: what is graded is the bytes read then, whatever
the folder holds later. The bytes are parsed in a child process of capped memory and time
(:mod:`ptzlab.exercises.notebook_reader`), one per student: a notebook that would exhaust the grader
costs only its own lesson, a student whose notebooks the reader cannot take only their own row.
Names that are not valid UTF-8 are shown with ``\\ufffd`` in their place.
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

MAX_NOTEBOOK_BYTES = 32 << 20
MAX_DEPTH = 12
MAX_ENTRIES = 5000
READER_SECONDS = 120
DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC


@dataclass
class Notebook:
    """A submitted notebook that could be read: its file, lesson ('01' ...), exercise cells as ``(index, source)``."""

    path: Path
    lesson: str | None
    cells: list[tuple[int, str]]
    note: str = ""


@dataclass
class Submission:
    """One student: a name, the readable notebooks by lesson, and notes on what was refused."""

    student: str
    folder: Path
    notebooks: dict[str, Notebook] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def shown(name: str) -> str:
    """A file name as text: bytes that are not UTF-8 become ``\\ufffd``."""
    return name.encode("utf-8", "surrogateescape").decode("utf-8", "replace")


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
    skip = {os.path.abspath(p) for p in skip}
    top = os.open(
        folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC
    )  # the folder given may be a link
    try:
        entries = sorted(os.scandir(top), key=lambda e: e.name)
        real_top = os.path.realpath(folder)
        loose = [
            e.name
            for e in entries
            if e.name.endswith(".ipynb")
            and not e.is_dir(follow_symlinks=False)
            and os.path.join(os.path.abspath(folder), e.name) not in skip
        ]
        found = []
        if loose:  # links among them are refused: they could lead into a student folder beside them
            found.append(_student(shown(Path(real_top).name), folder, top, lessons, only=loose))
        for entry in entries:
            if (
                entry.name.startswith(".")
                or os.path.join(os.path.abspath(folder), entry.name) in skip
            ):
                continue
            name = shown(entry.name)
            if entry.is_symlink():
                found.append(
                    Submission(
                        name, folder / entry.name, notes=[f"the folder {name} is a link: refused"]
                    )
                )
            elif entry.is_dir(follow_symlinks=False):
                try:
                    fd = os.open(entry.name, DIR_FLAGS, dir_fd=top)
                except OSError as err:
                    found.append(
                        Submission(
                            name,
                            folder / entry.name,
                            notes=[f"the folder {name} cannot be read ({err.strerror})"],
                        )
                    )
                    continue
                try:
                    found.append(_student(name, folder / entry.name, fd, lessons))
                finally:
                    os.close(fd)
        return found
    finally:
        os.close(top)


def _student(student: str, folder: Path, fd: int, lessons: dict, only=None) -> Submission:
    """One student's submission from the open folder ``fd``; never raises for what the folder holds."""
    submission = Submission(student, folder)
    try:
        files = _notebook_files(fd, submission.notes, only)
        _parse(files, lessons, submission, folder)
    except Exception as err:  # noqa: BLE001 (whatever the folder does, it costs this student only)
        submission.notebooks.clear()
        submission.notes.append(
            f"the folder could not be read ({type(err).__name__}: {str(err)[:100]})"
        )
    return submission


def _notebook_files(top: int, notes: list[str], only=None) -> list[tuple[str, bytes]]:
    """``[(relative path, bytes)]`` of the notebooks under the open folder ``top``, walked without
    recursion and without following links (module docstring); what is refused goes to ``notes``."""
    found, stack, seen = [], [()], 0
    deep_noted = False
    while stack:
        parts = stack.pop()
        fd = _open_folder(top, parts)
        if fd is None:
            notes.append(f"the folder {shown('/'.join(parts))} cannot be read")
            continue
        try:
            entries = sorted(os.scandir(fd), key=lambda e: e.name)
            subfolders = []
            for entry in entries:
                seen += 1
                if seen > MAX_ENTRIES:
                    notes.append(
                        f"more than {MAX_ENTRIES} files and folders: the rest were not searched"
                    )
                    return found
                name = shown("/".join((*parts, entry.name)))
                if only is not None and (parts or entry.name not in only):
                    continue
                if entry.is_symlink():
                    if entry.name.endswith(".ipynb"):
                        notes.append(_link_note(fd, entry.name, name))
                    continue
                if entry.is_dir(follow_symlinks=False):
                    if entry.name.endswith(".ipynb"):
                        notes.append(
                            f"{shown(entry.name)} is not a notebook file (a folder or a special file)"
                        )
                    if entry.name == ".ipynb_checkpoints":
                        continue
                    if len(parts) + 1 >= MAX_DEPTH:
                        if not deep_noted:
                            notes.append(
                                f"folders nested deeper than {MAX_DEPTH} levels were not searched"
                            )
                            deep_noted = True
                        continue
                    subfolders.append((*parts, entry.name))
                elif entry.name.endswith(".ipynb"):
                    data, why = _read(fd, entry.name)
                    if data is None:
                        notes.append(f"{shown(entry.name)} {why}")
                    else:
                        found.append((name, data))
            stack.extend(reversed(subfolders))
        finally:
            os.close(fd)
    return found


def _open_folder(top: int, parts: tuple) -> int | None:
    fd = os.dup(top)
    try:
        for part in parts:
            next_fd = os.open(part, DIR_FLAGS, dir_fd=fd)
            os.close(fd)
            fd = next_fd
    except OSError:
        os.close(fd)
        return None
    return fd


def _link_note(fd: int, name: str, shown_name: str) -> str:
    try:
        target = os.readlink(name, dir_fd=fd)
    except OSError:
        target = ""
    leaves = target.startswith("/") or ".." in Path(target).parts
    where = " to a file outside the student's folder" if leaves else ""
    return f"{shown(Path(shown_name).name)} is a link{where}: refused"


def _read(fd: int, name: str) -> tuple[bytes | None, str]:
    """The bytes of regular file ``name`` in folder ``fd`` (not followed if a link), or None and why not."""
    try:
        file = os.open(name, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, dir_fd=fd)
    except OSError as err:
        return None, f"cannot be read ({err.strerror})"
    try:
        info = os.fstat(file)
        if not stat.S_ISREG(info.st_mode):
            return None, "is not a notebook file (a folder or a special file)"
        if info.st_size > MAX_NOTEBOOK_BYTES:
            return None, f"is larger than {MAX_NOTEBOOK_BYTES >> 20} MB"
        chunks, total = [], 0
        while total <= MAX_NOTEBOOK_BYTES:
            chunk = os.read(file, 1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > MAX_NOTEBOOK_BYTES:
            return None, f"is larger than {MAX_NOTEBOOK_BYTES >> 20} MB"
        return b"".join(chunks), ""
    except OSError as err:
        return None, f"cannot be read ({err.strerror})"
    finally:
        os.close(file)


def _parse(
    files: list[tuple[str, bytes]], lessons: dict, submission: Submission, folder: Path
) -> None:
    """Parse ``files`` in the capped reader child and fill ``submission`` (one notebook per lesson: the last
    by name)."""
    if not files:
        return
    names = [Path(name).name for name, _ in files]
    head = json.dumps(
        {"lessons": lessons, "names": names, "sizes": [len(d) for _, d in files]}
    ).encode()
    job = os.memfd_create("ptzlab-notebooks", os.MFD_CLOEXEC)
    try:
        os.write(job, head + b"\n")
        for _, data in files:
            view = memoryview(data)
            while view:
                view = view[os.write(job, view) :]
        os.lseek(job, 0, os.SEEK_SET)
        reader = Path(__file__).with_name("notebook_reader.py")
        try:
            done = subprocess.run(
                [sys.executable, "-I", str(reader)],
                stdin=job,
                capture_output=True,
                timeout=READER_SECONDS,
                check=False,
                env={"PATH": "/usr/bin:/bin", "LC_ALL": "C.UTF-8"},
            )
        except subprocess.TimeoutExpired:
            submission.notes.append(f"the notebooks could not be read within {READER_SECONDS} s")
            return
    finally:
        os.close(job)
    try:
        answers = json.loads(done.stdout)
        if not (isinstance(answers, list) and len(answers) == len(files)):
            raise ValueError("not one answer per notebook")
    except (ValueError, RecursionError):
        last = done.stderr.decode("utf-8", "replace").strip().splitlines()[-1:] or ["no output"]
        submission.notes.append(f"the notebooks could not be read ({last[0][:120]})")
        return
    for (name, _), answer in zip(files, answers):
        if answer.get("error"):
            submission.notes.append(answer["error"])
            continue
        notebook = Notebook(
            folder / name,
            answer["lesson"],
            [(int(i), str(s)) for i, s in answer["cells"]],
            answer.get("note") or "",
        )
        if notebook.note:
            submission.notes.append(notebook.note)
        if notebook.lesson is None:
            submission.notes.append(f"{Path(name).name} holds no exercise of any lesson")
        else:
            submission.notebooks[notebook.lesson] = notebook
