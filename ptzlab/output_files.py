"""Where commands write: output paths checked before any work starts, and partial files that killed writers
left behind, removed.

Checkpoints and data sets are written to a partial file named with the writer's process id and renamed into
place; :func:`remove_stale_partials` deletes those whose writer is gone.
"""
from __future__ import annotations

import os
from pathlib import Path

from ptzlab.inputs import InputError

def _probe_writable(folder: Path, what: str, path: Path) -> None:
    """Create and remove a temporary file in ``folder``; InputError naming ``what`` when that fails."""
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(prefix=f".ptzlab-probe.{os.getpid()}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise InputError(f"{what} {str(path)!r}: cannot write into folder {str(folder)!r} "
                         f"({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)


def _existing_ancestor(path: Path, what: str, original: Path) -> Path:
    """The nearest ancestor of ``path`` that exists; InputError when it is not a folder."""
    for parent in (path, *path.parents):
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{what} {str(original)!r}: {str(parent)!r} is a file, not a folder")
            return parent
    return Path(".")  # pragma: no cover - the root always exists


def _ready_folder(folder: Path, what: str, original: Path, make_dirs: bool, flag: str) -> None:
    """Make sure ``folder`` exists (creating it only when ``make_dirs``) and is writable."""
    if folder.is_dir():
        _probe_writable(folder, what, original)
        return
    ancestor = _existing_ancestor(folder, what, original)
    if not make_dirs:
        raise InputError(f"{what} {str(original)!r}: folder {str(folder)!r} does not exist "
                         f"(create it, or pass {flag} to create it)")
    _probe_writable(ancestor, what, original)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{what} {str(original)!r}: cannot create folder {str(folder)!r} "
                         f"({exc.strerror or exc})") from None


def check_output_file(path, what: str = "--out", make_dirs: bool = False, flag: str = "--make-dirs") -> Path:
    """Check, before any work, that a file can be written at ``path``; return it as a Path.

    The file itself need not exist (checkpoints are written beside it and renamed into place, so only
    its folder must be writable). Nothing is written except a probe file that is removed at once, and
    folders only when ``make_dirs`` is true.

    Parameters
    ----------
    path : str or Path
        The file to be written (e.g. a ``--out`` or ``--checkpoint`` path).
    what : str
        How errors name it (the command-line option).
    make_dirs : bool
        Create missing parent folders (``--make-dirs``); otherwise a missing folder is an error.
    flag : str
        The option that sets ``make_dirs``, named in the error.

    Raises
    ------
    InputError
        ``path`` is a folder, a parent is a file, the parent folder is missing (and ``make_dirs`` is
        false) or cannot be written.
    """
    original = Path(path)
    path = original.expanduser()
    if path.is_dir():
        raise InputError(f"{what} {str(original)!r} is a folder; give the path of a file (in it or elsewhere)")
    _ready_folder(path.parent if str(path.parent) else Path("."), what, original, make_dirs, flag)
    return path


def check_output_dir(path, what: str = "--out", make_dirs: bool = False, flag: str = "--make-dirs") -> Path:
    """Check, before any work, that files can be written into folder ``path``; return it as a Path.

    The folder itself is created when missing (commands that write a folder own it), but its parent
    must exist unless ``make_dirs``.

    Raises
    ------
    InputError
        ``path`` is a file, a parent is a file, the parent is missing (and ``make_dirs`` is false), or
        the folder cannot be written.
    """
    original = Path(path)
    path = original.expanduser()
    if path.exists() and not path.is_dir():
        raise InputError(f"{what} {str(original)!r} is a file, not a folder")
    if not path.is_dir():
        parent = path.parent if str(path.parent) else Path(".")
        _ready_folder(parent, what, original, make_dirs, flag)
        try:
            path.mkdir(exist_ok=True)
        except OSError as exc:
            raise InputError(f"{what} {str(original)!r}: cannot create the folder ({exc.strerror or exc})") from None
    _probe_writable(path, what, original)
    return path


# ------------------------------------------------------------------------------------------ stale partial files
def _process_start_time(pid: int) -> float | None:
    """When process ``pid`` started (seconds since the epoch), from /proc; None where unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        ticks = int(stat.rsplit(")", 1)[1].split()[19])  # field 22, after the command name
        btime = next(int(line.split()[1]) for line in Path("/proc/stat").read_text().splitlines()
                     if line.startswith("btime "))
        return btime + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return None


def writer_alive(pid: int, file_mtime: float | None = None) -> bool:
    """Whether the process ``pid`` that names a partial file may still be writing it.

    False when no process has that id; also False when the process with that id started after the
    file was last written (the id was reused by a later process, so the writer is gone). Where that
    cannot be told (no /proc), a living id counts as the writer.
    """
    if pid <= 0:
        return False
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's living process
        pass
    except OSError:
        return False
    if file_mtime is not None:
        started = _process_start_time(pid)
        if started is not None and started > file_mtime + 1.0:
            return False
    return True


def remove_stale_partials(folder, pattern: str) -> list[Path]:
    """Delete the partial files that killed runs left in ``folder``; return what was deleted.

    Parameters
    ----------
    folder : str or Path
        Where to look (a missing folder deletes nothing).
    pattern : str
        A regular expression matched against whole file names, with a group named ``pid``: the id of
        the process that writes the file (ptzlab puts it into every temporary name).

    A file is deleted only when its writer is gone (:func:`writer_alive` is false): a file that a
    running process is still writing, this one included, is left alone.
    """
    import re

    folder = Path(folder)
    regex = re.compile(pattern)
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        match = regex.fullmatch(entry.name)
        if match is None or not entry.is_file(follow_symlinks=False):
            continue
        try:
            mtime = entry.stat(follow_symlinks=False).st_mtime
        except OSError:
            continue
        if writer_alive(int(match.group("pid")), mtime):
            continue
        try:
            os.unlink(entry.path)
        except FileNotFoundError:  # another process cleaned it first
            continue
        except OSError:
            continue
        removed.append(Path(entry.path))
    return removed
