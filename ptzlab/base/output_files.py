"""Where commands write: the one output layer every ptzlab writer goes through.

Every file the package writes (checkpoints, data caches, results JSON, plots, HTML, PNG exports) is a
*regular file*: an existing device, fifo or socket at an output path is refused in one line
(:func:`check_regular_output`) and never renamed over. Each is written to a temporary name beside it and
renamed whole (:func:`atomic_output`, :func:`write_atomic`), after its free space was checked; a full disk
is one line naming the folder and the space, the partial file removed and the old file intact. A results
file that several runs update is read, merged and rewritten under :func:`locked` (a lock beside it).

Checkpoints and data sets are written to a partial file named with the writer's process id and renamed into
place; :func:`remove_stale_partials` deletes those whose writer is gone. A write that finds the disk full
(``ENOSPC``, ``EDQUOT``) becomes an :class:`OutOfSpace` naming the folder and the space needed
(:func:`out_of_space`, :func:`check_free_space`). :func:`output_lock` holds an advisory lock
(``fcntl.flock`` on ``<file>.lock`` beside the output) so that a second run writing the same file
refuses to start.
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import hashlib
import json
import os
import shutil
import stat
import tempfile
from pathlib import Path

from ptzlab.base.inputs import InputError

# errno values that mean "the file system has no room for this write"
NO_SPACE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})


def _probe_writable(folder: Path, what: str, path: Path) -> None:
    """Create and remove a temporary file in ``folder``; InputError naming ``what`` when that fails."""
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(
            prefix=f".ptzlab-probe.{os.getpid()}.", suffix=".tmp", dir=folder
        )
    except OSError as exc:
        reason = "the disk is full" if exc.errno in NO_SPACE_ERRNOS else (exc.strerror or str(exc))
        raise InputError(
            f"{what} {str(path)!r}: folder {str(folder)!r} is not writable "
            f"(creating a file there fails: {reason})"
        ) from None
    os.close(fd)
    os.unlink(probe)


def check_not_empty(path, what: str) -> None:
    """InputError for an empty path (``--out ''``), which ``Path`` would silently read as the current folder."""
    if isinstance(path, str) and not path.strip():
        raise InputError(f"{what} is empty; give a path")


def _existing_ancestor(path: Path, what: str, original: Path) -> Path:
    """The nearest ancestor of ``path`` that exists; InputError when it is not a folder."""
    for parent in (path, *path.parents):
        if parent.exists():
            if not parent.is_dir():
                raise InputError(
                    f"{what} {str(original)!r}: {str(parent)!r} is a file, not a folder"
                )
            return parent
    return Path(".")  # pragma: no cover - the root always exists


def _ready_folder(folder: Path, what: str, original: Path, make_dirs: bool, flag: str) -> None:
    """Make sure ``folder`` exists (creating it only when ``make_dirs``) and is writable."""
    if folder.is_dir():
        _probe_writable(folder, what, original)
        return
    ancestor = _existing_ancestor(folder, what, original)
    if not make_dirs:
        raise InputError(
            f"{what} {str(original)!r}: folder {str(folder)!r} does not exist "
            f"(create it, or pass {flag} to create it)"
        )
    _probe_writable(ancestor, what, original)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(
            f"{what} {str(original)!r}: cannot create folder {str(folder)!r} "
            f"({exc.strerror or exc})"
        ) from None


_NOT_REGULAR = (
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a fifo (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
)


def check_regular_output(path, what: str = "--out") -> None:
    """InputError when ``path`` exists and is not a regular file or folder (a device such as ``/dev/full``,
    a fifo, a socket; a symbolic link is followed): ptzlab writes regular files only, and renaming over such
    a file would replace the device itself."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return  # missing (or unreadable: the write reports it)
    for test, kind in _NOT_REGULAR:
        if test(mode):
            raise InputError(
                f"{what} {str(path)!r} is {kind}, not a regular file; ptzlab writes regular files "
                "only: give the path of a file"
            )


def check_output_file(
    path, what: str = "--out", make_dirs: bool = False, flag: str = "--make-dirs"
) -> Path:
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
        ``path`` is empty, a folder or an existing file that is not a regular file (a device, fifo or
        socket), a parent is a file, the parent folder is missing (and ``make_dirs`` is false) or cannot
        be written.
    """
    check_not_empty(path, what)
    original = Path(path)
    path = original.expanduser()
    if path.is_dir():
        raise InputError(
            f"{what} {str(original)!r} is a folder; give the path of a file (in it or elsewhere)"
        )
    check_regular_output(path, what)
    _ready_folder(path.parent if str(path.parent) else Path("."), what, original, make_dirs, flag)
    return path


def check_output_dir(
    path, what: str = "--out", make_dirs: bool = False, flag: str = "--make-dirs"
) -> Path:
    """Check, before any work, that files can be written into folder ``path``; return it as a Path.

    The folder itself is created when missing (commands that write a folder own it), but its parent
    must exist unless ``make_dirs``.

    Raises
    ------
    InputError
        ``path`` is empty or a file, a parent is a file, the parent is missing (and ``make_dirs`` is
        false), or the folder cannot be written.
    """
    check_not_empty(path, what)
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
            raise InputError(
                f"{what} {str(original)!r}: cannot create the folder ({exc.strerror or exc})"
            ) from None
    _probe_writable(path, what, original)
    return path


# ------------------------------------------------------------------------------------------------- full disk
class OutOfSpace(InputError):
    """A write found no room on its file system; the message names the folder and the space needed.

    ``python -m ptzlab`` prints it as one line (exit status 2), like other input errors: the output
    location given (or the cache folder) cannot hold the result.
    """


def _megabytes(nbytes: float) -> str:
    return f"{nbytes / 1e6:.1f} MB" if nbytes < 1e9 else f"{nbytes / 1e9:.2f} GB"


def _free_bytes(folder: Path) -> int | None:
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


def out_of_space(folder, needed: int | None, what: str) -> OutOfSpace:
    """The :class:`OutOfSpace` error for writing ``what`` (about ``needed`` bytes) into ``folder``."""
    folder = Path(folder)
    free = _free_bytes(folder)
    need = "" if needed is None else f" needs about {_megabytes(needed)}"
    have = "" if free is None else f", {_megabytes(free)} free"
    return OutOfSpace(
        f"no space left in folder {str(folder)!r}: {what}{need}{have}; free some space "
        "(or choose another folder) and run again"
    )


def check_free_space(folder, needed: int, what: str) -> None:
    """Raise :func:`out_of_space`'s error unless ``folder``'s file system has ``needed`` bytes free.

    Call it before creating a file of known size that is filled later (a ``numpy`` memory map: on a full
    disk, writing its pages kills the process with SIGBUS, no exception and no message).
    """
    free = _free_bytes(Path(folder))
    if free is not None and free < needed:
        raise out_of_space(folder, needed, what)


def reserve_blocks(file) -> None:
    """Allocate every block of ``file`` now (``posix_fallocate``), so that a disk that fills up meanwhile
    fails here (OSError ``ENOSPC``) rather than as a SIGBUS when a memory-map page is written."""
    with open(file, "r+b") as fh:
        try:
            os.posix_fallocate(fh.fileno(), 0, os.fstat(fh.fileno()).st_size)
        except OSError as exc:
            if exc.errno not in (
                errno.EOPNOTSUPP,
                errno.EINVAL,
            ):  # file systems without fallocate: go on
                raise


def is_out_of_space(exc: BaseException | None) -> bool:
    """Whether ``exc``, or an exception it was raised from or while handling, is an OSError meaning the
    disk (or quota) is full (torch's zip writer, say, raises a RuntimeError while handling one)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, OSError) and exc.errno in NO_SPACE_ERRNOS:
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


@contextlib.contextmanager
def space_checked(folder, needed: int | None, what: str, check_first: bool = True):
    """Check that ``folder`` has ``needed`` bytes free (:func:`check_free_space`; not when ``check_first``
    is false, where ``needed`` is an estimate for the message), then run the block; a full disk inside it
    (:func:`is_out_of_space`) becomes :func:`out_of_space`'s one-line error, raised without the chain of
    tracebacks. Other exceptions pass unchanged."""
    if needed is not None and check_first:
        check_free_space(folder, needed, what)
    try:
        yield
    except Exception as exc:
        if is_out_of_space(exc):
            raise out_of_space(folder, needed, what) from None
        raise


# ---------------------------------------------------------------------------------------------- one writer
class OutputBusy(InputError):
    """Another living process holds the lock of an output file (two runs writing the same file)."""


def lock_path(path) -> Path:
    """The lock file of output ``path``: ``<path>.lock`` beside it (never committed: ``*.lock`` in .gitignore)."""
    path = Path(path)
    return path.with_name(path.name + ".lock")


def _lock_holder(fd: int) -> str:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return ""
    return f" (process {text})" if text.isdigit() else ""


def _acquire(
    lock: Path, what: str, path: Path, writer: str = "another running ptzlab process"
) -> int:
    """Open and lock ``lock`` without waiting and without following a link planted at its name; retry when the
    file was replaced meanwhile (a releasing writer deletes it). Returns the open descriptor;
    :class:`OutputBusy` naming ``writer`` when a living process holds it, InputError when the lock cannot be
    opened (a link, a folder, no permission)."""
    import fcntl

    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        except OSError as err:
            reason = "it is a link" if err.errno == errno.ELOOP else (err.strerror or str(err))
            raise InputError(
                f"{what} {str(path)!r}: cannot use its lock file {str(lock)!r} ({reason})"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _lock_holder(fd)
            os.close(fd)
            raise OutputBusy(
                f"{what} {str(path)!r} is being written by {writer}{holder}; "
                f"wait for it to finish or choose another {what}"
            ) from None
        try:
            same = os.fstat(fd).st_ino == os.lstat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            with contextlib.suppress(
                OSError
            ):  # the holder's id is for messages only (a full disk may refuse it)
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            return fd
        os.close(
            fd
        )  # the holder released and deleted it between our open and flock: take the new one


def acquire_lock(
    path, what: str = "--out", writer: str = "another running ptzlab process"
) -> tuple[int, Path]:
    """``(open descriptor, lock file)`` of an exclusive lock on output ``path``'s :func:`lock_path`, for a
    writer that holds it across calls (release: unlink the lock file, then close the descriptor).
    :class:`OutputBusy` naming ``writer`` at once when another living process holds it."""
    path = Path(path)
    lock = lock_path(path)
    return _acquire(lock, what, path, writer), lock


@contextlib.contextmanager
def output_lock(path, what: str = "--out"):
    """Hold an exclusive advisory lock on output ``path`` for the block (``fcntl.flock`` on
    :func:`lock_path`, removed on release), so that a second process writing the same file refuses.

    Raises
    ------
    OutputBusy
        at once (no waiting) when another living process holds the lock; a lock whose process died
        is released by the kernel, so a killed run never blocks the next one.
    """
    path = Path(path)
    lock = lock_path(path)
    claim = [(_acquire(lock, what, path), lock)]
    try:
        yield path
    finally:
        _release(claim)


# locks that commands hold until they end: (open lock descriptor, lock file), and notes for a full disk
_CLAIMED: list[tuple[int, Path]] = []
_FULL_DISK_NOTES: list = []


def claim_outputs(paths_and_names, on_full_disk=None) -> None:
    """Lock each output ``(path, what)`` (as :func:`output_lock` does) until :func:`release_claimed_outputs`,
    which ``python -m ptzlab`` calls when the command ends (or until this process exits). A file this
    process has claimed already stays claimed (no second lock).

    Parameters
    ----------
    paths_and_names : iterable of (path, str)
        The files and how errors name them (``'--out'``, ``'--checkpoint'``).
    on_full_disk : callable () -> str, optional
        What survives a full disk (for example the last training state), added to the one-line
        :class:`OutOfSpace` message by :func:`full_disk_notes` (the latest claim's note only).

    Raises
    ------
    OutputBusy
        another living process holds one of the locks; the locks this call took are released.
    """
    held = {lock for _, lock in _CLAIMED}
    taken = []
    try:
        for path, what in paths_and_names:
            lock = lock_path(Path(path).resolve())
            if (
                lock not in held
            ):  # this process claimed it before (a command called twice in one process)
                taken.append((_acquire(lock, what, Path(path)), lock))
    except OutputBusy:
        _release(taken)
        raise
    _CLAIMED.extend(taken)
    if on_full_disk is not None:
        _FULL_DISK_NOTES[:] = [on_full_disk]


def _release(claims) -> None:
    for fd, lock in reversed(claims):
        with contextlib.suppress(OSError):
            os.unlink(
                lock
            )  # before unlocking: a process waiting on the old file retries on a fresh one
        with contextlib.suppress(OSError):
            os.close(fd)


def release_claimed_outputs() -> None:
    """Release (and delete) every lock :func:`claim_outputs` took, and forget their full-disk notes."""
    _release(_CLAIMED)
    _CLAIMED.clear()
    _FULL_DISK_NOTES.clear()


def full_disk_notes() -> list[str]:
    """What the claimed outputs say survives a full disk (see :func:`claim_outputs`)."""
    return [note() for note in _FULL_DISK_NOTES]


atexit.register(release_claimed_outputs)


# ------------------------------------------------------------------------------------------ stale partial files
def _process_start_time(pid: int) -> float | None:
    """When process ``pid`` started (seconds since the epoch), from /proc; None where unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        ticks = int(stat.rsplit(")", 1)[1].split()[19])  # field 22, after the command name
        btime = next(
            int(line.split()[1])
            for line in Path("/proc/stat").read_text().splitlines()
            if line.startswith("btime ")
        )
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


# ------------------------------------------------------------------------------------------- interrupts
class Interrupted(KeyboardInterrupt):
    """A command stopped by SIGINT (Ctrl-C) or SIGTERM; ``note`` says what was kept (e.g. the training state
    from which the same command resumes). ``python -m ptzlab`` prints one line and exits 128 + ``signum``
    (130 for SIGINT, 143 for SIGTERM). A KeyboardInterrupt, so every ``except KeyboardInterrupt`` cleans up."""

    def __init__(self, signum: int, note: str = ""):
        super().__init__(signum, note)
        self.signum, self.note = signum, note


@contextlib.contextmanager
def note_on_interrupt(note: str):
    """Within the block, Ctrl-C or SIGTERM becomes :class:`Interrupted` with ``note`` (what was kept, and how
    to go on), which ``python -m ptzlab`` prints in one line."""
    import signal

    try:
        yield
    except KeyboardInterrupt as exc:
        raise Interrupted(getattr(exc, "signum", signal.SIGINT), note) from None


# ------------------------------------------------------------------------------------------- atomic writes
def tmp_pattern(name: str) -> str:
    """File names of :func:`atomic_output`'s temporary files for target ``name``: ``<name>.<pid>.<random>.tmp``
    (a regular expression with the group ``pid``)."""
    import re

    return re.escape(name) + r"\.(?P<pid>\d+)\.[A-Za-z0-9_]+\.tmp"


def remove_stale_tmp(path) -> list[Path]:
    """Delete temporary files that killed writers of ``path`` left beside it (``<name>.<pid>.*.tmp``
    whose process is gone); a file that a living process is writing stays. Returns what was deleted."""
    path = Path(path)
    return remove_stale_partials(path.parent, tmp_pattern(path.name))


SPACE_MARGIN = (
    1 << 16
)  # bytes beyond a file's own size asked of its folder (file-system blocks, metadata)


@contextlib.contextmanager
def atomic_output(
    path,
    what: str | None = None,
    needed: int | None = None,
    mode: int = 0o644,
    check_first: bool = True,
):
    """Write one output file whole: yield a temporary path beside ``path``, then fsync and rename it into place.

    Parameters
    ----------
    path : str or Path
        The file to write; its folder is created when missing. An existing ``path`` that is not a regular
        file (a device, fifo or socket) is refused before anything is written (and again before the rename).
    what : str, optional
        How a full disk names the write (default ``'writing <name>'``).
    needed : int, optional
        Bytes the file will take: checked free before the block runs (:func:`check_free_space`).
    mode : int
        Permission bits of the finished file (``0o644``: results are shared files).
    check_first : bool
        False: ``needed`` is not checked up front, only named by a full disk's message (one file of a
        set whose space the caller checked).

    The block writes the file at the yielded path (e.g. ``fig.savefig(tmp, format='png')``). When it
    raises (a full disk, ``KeyboardInterrupt``, a bug), the temporary file is removed and ``path`` keeps
    its old content; a full disk becomes :class:`OutOfSpace` naming the folder and the space. A writer
    killed outright (``kill -9``) leaves ``<name>.<pid>.<random>.tmp``, removed by the next write of ``path``.
    """
    path = Path(path)
    what = what or f"writing {path.name}"
    check_regular_output(path, "output")
    folder = path.parent if str(path.parent) else Path(".")
    folder.mkdir(parents=True, exist_ok=True)
    remove_stale_tmp(path)
    tmp = None
    if needed is not None and check_first:
        needed = int(needed) + SPACE_MARGIN
    with space_checked(folder, needed, what, check_first):
        try:
            fd, tmp = tempfile.mkstemp(
                prefix=f"{path.name}.{os.getpid()}.", suffix=".tmp", dir=folder
            )
            os.close(fd)
            yield Path(tmp)
            with open(tmp, "rb+") as fh:  # the bytes on disk before the name points at them
                os.fsync(fh.fileno())
            os.chmod(tmp, mode)  # mkstemp makes 0600
            check_regular_output(
                path, "output"
            )  # a fifo or device put there meanwhile is not replaced
            os.replace(tmp, path)
            tmp = None
        finally:
            if tmp is not None:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)  # before the full-disk message counts the free space


def write_atomic(path, data: bytes | str, what: str | None = None) -> Path:
    """Write ``data`` (bytes, or text as UTF-8) to ``path`` through :func:`atomic_output`; returns ``path``.

    A reader never sees a half-written file; a full disk is :class:`OutOfSpace` with the old file intact."""
    payload = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    with atomic_output(path, what, needed=len(payload)) as tmp, open(tmp, "wb") as fh:
        fh.write(payload)
    return Path(path)


def write_json_atomic(path, obj, *, indent: int = 1) -> Path:
    """Write ``obj`` as JSON (indented by ``indent`` spaces, a final newline) to ``path`` through
    :func:`write_atomic` (a temporary file, then a rename; a full disk one line); returns ``path``.

    Parameters
    ----------
    path : str or Path
        The file to write; its folder is created when missing. A device, fifo or socket there is refused.
    obj : JSON-serialisable object; NaN and infinity are refused (they are not JSON), before anything is
        written.
    indent : int
        1 for the results files, 2 for the data caches' manifests.

    A reader never sees a half-written file; a full disk is :class:`OutOfSpace` with the old file intact.
    """
    try:
        text = json.dumps(obj, indent=indent, allow_nan=False) + "\n"
    except ValueError as exc:
        raise ValueError(f"cannot write {path}: {exc} (NaN or infinity is not JSON)") from None
    return write_atomic(path, text)


def file_sha256(path) -> str:
    """SHA-256 of a file's bytes: 64 lowercase hexadecimal characters (read in 1 MiB blocks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@contextlib.contextmanager
def locked(path):
    """Hold an exclusive lock on output ``path`` for a read-modify-write (``fcntl.flock`` on
    ``<path>.lock`` beside it, waiting for another holder), so that several processes updating one
    results file (two ``fig4`` runs on disjoint policies, two ``table1`` runs) keep each other's rows.

    The lock lives beside the output, not in a cache: runs with different caches writing one file
    still exclude each other.
    """
    import fcntl

    path = Path(path)
    check_regular_output(path, "output")
    path.parent.mkdir(parents=True, exist_ok=True)
    lock = lock_path(path)
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the holder released and deleted it meanwhile: take the new one
    try:
        yield path
    finally:
        _release(
            [(fd, lock)]
        )  # deleted before unlocking, as output_lock does: nothing is left beside the output
