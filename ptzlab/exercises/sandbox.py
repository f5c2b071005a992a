"""Run one student's exercise code in an allowlist box: only what the function needs, nothing of the host.

A *box* is a new root file system built for one run. The graded process sees, read-only::

    /box/python/bin/python3   the interpreter (bound from wherever it is installed)
    /box/python/lib/          its standard library (its own site-packages hidden by an empty folder)
    /box/site/numpy           NumPy, the only third-party package exercise cells may import
    /box/harness/             runner.py and plain_data.py (the stand-in ``ptzlab`` lives inside runner.py)
    /usr/lib/<multiarch> ...  the system's shared libraries the interpreter loads, the ELF loader
    /dev/null, zero, random, urandom, full

and writes only ``/box/work`` (its working folder, HOME and TMPDIR): a size-limited tmpfs
(:attr:`Limits.disk_bytes`) owned by its uid, gone with the box. There is no repository, no other
checkout, no other student, no ``/proc`` and no ``/tmp`` of the host, no network; the job (the exercise
cells and the case inputs) arrives on stdin from an anonymous in-memory file, never from a path.
Outputs go back as JSON lines on a pipe of their own (:mod:`ptzlab.exercises.runner`), text printed on
one pipe (stdout and stderr) read up to :attr:`Limits.output_bytes`.

``kind``:

``'bwrap'``
    bubblewrap builds the box: new mount, pid, network, ipc, uts and cgroup namespaces
    (``--unshare-all``), killed with the grader (``--die-with-parent``).
``'user'``
    for machines without bubblewrap, as root: ``boxer.py`` builds the same box itself (the same
    namespaces, mounts and ``chroot``). Without root, or where the kernel refuses mount namespaces,
    it refuses with a message naming what is missing.
``'auto'``
    bwrap when it runs here, else user.

When the grader is root, each box's process drops to a uid of its own (:class:`UidLease`: ids from
:data:`UID_BASE`, each held by an ``flock`` in a root-only folder, so that two grading runs at once never
share one; a lease dies with its process). Limits are enforced from the grader's side: the wall clock
of the whole run and of each phase (a cell, an exercise) announced on that pipe; at its end, or when it
runs over, the process group is killed (which ends the box's pid namespace) and every process of its
uid; the grader waits on the child's exit, not on pipes a detached process may hold.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import pwd
import select
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

KINDS = ("auto", "bwrap", "user")
#: First uid/gid of the graded processes when the grader is root; :class:`UidLease` hands out one per box
#: from ``UID_BASE`` to ``UID_BASE + UID_COUNT - 1``. Nothing else on the machine may run under these ids
#: (what runs under a leased id is killed after each run).
UID_BASE = 64100
UID_COUNT = 1000
TAIL_BYTES = 2000
BOX = "/box"
PYTHON = f"{BOX}/python/bin/python3"
SITE = f"{BOX}/site"
HARNESS = f"{BOX}/harness"
WORK = f"{BOX}/work"
DEVICES = ("null", "zero", "full", "random", "urandom")
HERE = Path(__file__).resolve().parent


@dataclass
class Limits:
    """Caps on one graded run (CPU and memory per process, processes per uid).

    Attributes
    ----------
    wall_seconds : float
        Wall-clock time of the whole run before the grader kills it.
    cpu_seconds : int
        CPU time (RLIMIT_CPU).
    memory_bytes : int
        Address space (RLIMIT_AS).
    file_bytes : int
        Largest file it may write (RLIMIT_FSIZE).
    disk_bytes : int
        Size of the box's writable folder (a tmpfs).
    processes : int
        Processes and threads of its uid (RLIMIT_NPROC; only when the grader is root).
    open_files : int
        Open file descriptors (RLIMIT_NOFILE).
    output_bytes : int
        Bytes read from its stdout and stderr before it is stopped.
    result_bytes : int
        Largest output record (one exercise's outputs) the grader reads back.
    """

    wall_seconds: float = 120.0
    cpu_seconds: int = 120
    memory_bytes: int = 3 << 30
    file_bytes: int = 64 << 20
    disk_bytes: int = 64 << 20
    processes: int = 64
    open_files: int = 64
    output_bytes: int = 1 << 20
    result_bytes: int = 8 << 20


@dataclass
class ChildRun:
    """How a child ended: ``stopped`` says why the grader stopped it ('' when it exited by itself).

    ``records`` are the JSON objects it wrote on its results pipe (``{"start": phase}``, ``{"cells": [...]}``,
    ``{"exercise": name, "record": {...}}``), in order; ``phase`` the last phase it announced.
    """

    returncode: int
    stopped: str
    tail: str
    seconds: float
    records: list = field(default_factory=list)
    phase: str = ""


@dataclass
class Box:
    """One run's identity: its slot and the uid/gid it runs under (None when the grader is not root)."""

    slot: int
    uid: int | None
    gid: int | None


# ------------------------------------------------------------------------------------------ which kind
def bwrap_path() -> str | None:
    """The bubblewrap executable when it can build a box here, else None."""
    found = shutil.which("bwrap") or (
        "/usr/bin/bwrap" if os.access("/usr/bin/bwrap", os.X_OK) else None
    )
    if found is None:
        return None
    try:
        probe = subprocess.run(
            [found, "--unshare-all", "--die-with-parent", "--ro-bind", "/", "/", "true"],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            timeout=30,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return found if probe.returncode == 0 else None


def user_kind_missing() -> str | None:
    """Why the box without bubblewrap cannot be built here (None when it can)."""
    if os.geteuid() != 0:
        return "it needs root (to build the box and give its process a uid of its own)"
    probe = (
        subprocess.run(
            ["unshare", "--mount", "--pid", "--net", "--fork", "true"],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        if shutil.which("unshare")
        else None
    )
    if probe is not None and probe.returncode != 0:
        return "the kernel refuses new mount, pid and network namespaces here (a container without CAP_SYS_ADMIN?)"
    return None


def resolve_kind(kind: str) -> tuple[str, str | None]:
    """(``'bwrap'`` or ``'user'``, the bubblewrap executable or None) for ``kind`` (module docstring).

    Raises ValueError, naming what is missing, when no box of the asked kind can be built here.
    """
    if kind not in KINDS:
        raise ValueError(f"sandbox must be one of {', '.join(KINDS)}, got {kind!r}")
    found = None if kind == "user" else bwrap_path()
    if found is not None:
        return "bwrap", found
    if kind == "bwrap":
        raise ValueError(
            "--sandbox bwrap: bubblewrap is not installed or cannot start here "
            "(Debian: apt-get install bubblewrap)"
        )
    missing = user_kind_missing()
    if missing is not None:
        raise ValueError(
            f"--sandbox {kind}: "
            + ("bubblewrap does not run here and " if kind == "auto" else "")
            + f"the box without bubblewrap cannot be built: {missing}; install bubblewrap "
            f"(Debian: apt-get install bubblewrap) or grade as root"
        )
    return "user", None


# ------------------------------------------------------------------------------------------ the layout
def system_layout() -> list[list]:
    """Mounts of the system's shared libraries at their own paths (the ELF loader looks for them there):
    the multiarch library folder and those of every library this process has loaded (outside Python's
    own folders), the loader's folders, ``/etc/ld.so.cache``; ``/lib``-style links kept as links."""
    import sysconfig

    ops, folders = [], []
    for name in ("/lib", "/lib64", "/lib32"):
        if os.path.islink(name):
            ops.append(["symlink", os.readlink(name), name])
    for name in ("/usr/lib64", "/lib64", "/usr/lib32", "/lib32"):
        if os.path.isdir(name) and not os.path.islink(name):
            folders.append(name)
    multiarch = sysconfig.get_config_var("MULTIARCH")
    if multiarch:
        folders += [f"{top}/{multiarch}" for top in ("/usr/lib", "/lib")]
    python_homes = {os.path.realpath(p) for p in (sys.prefix, sys.base_prefix)} - {
        "/usr",
        "/usr/local",
    }
    for library in _loaded_libraries():
        if (
            library.startswith(("/usr/", "/lib"))
            and not any(library.startswith(h + "/") for h in python_homes)
            and "-packages/" not in library
        ):
            folders.append(os.path.dirname(library))
    chosen = []
    for folder in sorted(
        {f for f in folders if os.path.isdir(f) and not os.path.islink(f)}, key=len
    ):
        real = os.path.realpath(folder)
        if not any(real == c or real.startswith(c + "/") for c in chosen):
            chosen.append(real)
    ops += [["ro", folder, folder] for folder in chosen]
    if os.path.isfile("/etc/ld.so.cache"):
        ops.append(["ro", "/etc/ld.so.cache", "/etc/ld.so.cache"])
    return ops


def _loaded_libraries() -> list[str]:
    """The shared libraries mapped into this process (from ``/proc/self/maps``)."""
    try:
        with open("/proc/self/maps") as f:
            paths = {line.split(None, 5)[5].strip() for line in f if len(line.split(None, 5)) == 6}
    except OSError:
        return []
    return sorted(p for p in paths if p.startswith("/") and ".so" in os.path.basename(p))


def python_layout() -> tuple[list[list], dict[str, str]]:
    """Mounts of the interpreter, its standard library and NumPy at the neutral paths, and
    ``{host path: neutral path}`` of what they bind (to keep host paths out of messages)."""
    import numpy

    executable = os.path.realpath(sys.executable)
    base = os.path.realpath(sys.base_prefix)
    lib = os.path.join(base, "lib")
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    numpy_dir = os.path.dirname(os.path.realpath(numpy.__file__))
    ops = [["ro", executable, PYTHON]]
    if base in (
        "/usr",
        "/usr/local",
    ):  # shared with the system: only the standard library and libpython
        ops.append(["ro", os.path.join(lib, version), f"{BOX}/python/lib/{version}"])
        ops += [
            ["ro", os.path.join(lib, name), f"{BOX}/python/lib/{name}"]
            for name in sorted(os.listdir(lib))
            if name.startswith("libpython") and os.path.isfile(os.path.join(lib, name))
        ]
    else:  # a home of its own (pyenv, uv, a build): its lib folder, its shared libraries with it
        ops.append(["ro", lib, f"{BOX}/python/lib"])
    for sub in ("site-packages", "dist-packages"):
        for where in (os.path.join(lib, version, sub), os.path.join(lib, "python3", sub)):
            if os.path.isdir(where):
                ops.append(["tmpfs", f"{BOX}/python/lib" + where[len(lib) :], 4096, 0o555])
    ops.append(["ro", numpy_dir, f"{SITE}/numpy"])
    vendored = numpy_dir + ".libs"  # the wheel's own OpenBLAS, found by RPATH $ORIGIN/../numpy.libs
    if os.path.isdir(vendored):
        ops.append(["ro", vendored, f"{SITE}/numpy.libs"])
    for name in ("runner.py", "plain_data.py"):
        ops.append(["ro", str(HERE / name), f"{HARNESS}/{name}"])
    neutral = {
        executable: PYTHON,
        lib: f"{BOX}/python/lib",
        numpy_dir: f"{SITE}/numpy",
        vendored: f"{SITE}/numpy.libs",
        os.path.realpath(sys.prefix): f"{BOX}/python",
        base: f"{BOX}/python",
        str(HERE): HARNESS,
    }
    return ops, neutral


def box_layout(limits: Limits) -> list[list]:
    """Every mount of a box, in order (the two kinds build the same from it)."""
    folders = [BOX, f"{BOX}/python", f"{BOX}/python/bin", SITE, HARNESS, "/dev", "/etc"]
    ops = [["dir", folder, 0o755] for folder in folders] + system_layout() + python_layout()[0]
    for name in DEVICES:
        if os.path.exists(f"/dev/{name}"):
            ops.append(["dev", f"/dev/{name}", f"/dev/{name}"])
    ops.append(["tmpfs", WORK, int(limits.disk_bytes), 0o700])
    return ops


def _bwrap_args(op: list) -> list[str]:
    kind = op[0]
    if kind == "dir":
        return ["--perms", f"{op[2]:04o}", "--dir", op[1]]
    if kind == "ro":
        return ["--ro-bind", op[1], op[2]]
    if kind == "dev":
        return ["--dev-bind", op[1], op[2]]
    if kind == "symlink":
        return ["--symlink", op[1], op[2]]
    if kind == "tmpfs":
        return ["--size", str(op[2]), "--perms", f"{op[3]:04o}", "--tmpfs", op[1]]
    raise ValueError(f"unknown mount {kind}")


# ------------------------------------------------------------------------------------------ uids
class UidLease:
    """Graded uids held under locks: :meth:`take` returns one no other grading run holds and no process uses.

    Each uid ``U`` is held by an exclusive ``flock`` on ``uid-U.lock`` in a folder only root can write
    (``/run/ptzlab-grading``, else one under the system's temporary folder, checked to be root's own
    and not a link); the kernel drops the lock when the holder dies, so a killed grader frees its ids.
    """

    def __init__(self):
        self.folder = self._folder()
        self.held: dict[int, int] = {}

    @staticmethod
    def _folder() -> Path:
        for folder in (
            Path("/run/ptzlab-grading"),
            Path(tempfile.gettempdir()) / "ptzlab-grading-uids",
        ):
            with contextlib.suppress(FileExistsError, FileNotFoundError, PermissionError):
                os.mkdir(folder, 0o700)
            try:
                info = os.lstat(folder)
            except OSError:
                continue
            if stat.S_ISDIR(info.st_mode) and info.st_uid == 0 and not info.st_mode & 0o022:
                return folder
        raise ValueError("no root-owned folder for the graded uids' locks (/run/ptzlab-grading)")

    def take(self) -> int:
        for uid in range(UID_BASE, UID_BASE + UID_COUNT):
            if uid in self.held or _uid_named(uid):
                continue
            fd = os.open(
                self.folder / f"uid-{uid}.lock",
                os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC,
                0o600,
            )
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                continue
            if pids_of(uid):  # something else runs under it (not a grader): leave it alone
                os.close(fd)
                continue
            self.held[uid] = fd
            return uid
        raise ValueError(f"every graded uid {UID_BASE}-{UID_BASE + UID_COUNT - 1} is in use")

    def give_back(self, uid: int) -> None:
        fd = self.held.pop(uid, None)
        if fd is not None:
            os.close(fd)

    def close(self) -> None:
        for uid in list(self.held):
            self.give_back(uid)


def _uid_named(uid: int) -> bool:
    try:
        pwd.getpwuid(uid)
    except KeyError:
        return False
    return True


# ------------------------------------------------------------------------------------------ the sandbox
class Sandbox:
    """Boxes for one grading run, and the confined runs in them (module docstring).

    Parameters
    ----------
    kind : str
        'auto', 'bwrap' or 'user'.
    hide, hide_files : paths
        Host folders and files whose paths must not appear in what a student is told (they are not in the
        box at all); messages are scrubbed of them with :meth:`scrub`.
    limits : Limits
    """

    def __init__(self, kind: str = "auto", hide=(), hide_files=(), limits: Limits | None = None):
        self.kind, self.bwrap = resolve_kind(kind)
        self.limits = limits or Limits()
        self.as_root = os.geteuid() == 0
        self.uids = UidLease() if self.as_root else None
        self.layout = box_layout(self.limits)
        self.neutral = python_layout()[1]
        secret = [*hide, *hide_files, Path.home(), tempfile.gettempdir()]
        self.hidden = sorted(
            {str(Path(p).resolve()) for p in secret if str(p)} - {"/"}, key=len, reverse=True
        )
        self.base = (
            Path(tempfile.mkdtemp(prefix="ptzlab-grading-")) if self.kind == "user" else None
        )
        if self.base is not None:
            os.chmod(self.base, 0o700)

    def close(self) -> None:
        if self.uids is not None:
            self.uids.close()
        if self.base is not None:
            for entry in os.listdir(self.base):  # empty mount points, nothing else
                with contextlib.suppress(OSError):
                    os.rmdir(self.base / entry)
            with contextlib.suppress(OSError):
                os.rmdir(self.base)

    def scrub(self, text: str) -> str:
        """``text`` with the host's paths replaced: bound ones by their path in the box, others by ``…``."""
        for host, inside in sorted(self.neutral.items(), key=lambda kv: len(kv[0]), reverse=True):
            text = text.replace(host, inside)
        for path in self.hidden:
            text = text.replace(path, "…")
        return text

    # ----------------------------------------------------------------------------------- boxes
    def make_box(self, slot: int, files=()) -> Box:
        """The identity of a fresh box for the job in ``slot`` (its own uid when the grader is root).

        ``files`` is accepted for compatibility and ignored: nothing of the host is copied into a box.
        """
        uid = self.uids.take() if self.uids is not None else None
        return Box(slot, uid, uid)

    def remove_box(self, box: Box) -> None:
        if box.uid is not None:
            kill_uid(box.uid, box.gid)
            self.uids.give_back(box.uid)

    # ----------------------------------------------------------------------------------- runs
    def run(
        self,
        box: Box,
        job: dict,
        cases: str,
        phase_seconds: float | None = None,
        wall_seconds: float | None = None,
    ) -> ChildRun:
        """Run ``runner.py`` on ``job`` (cells, exercises, check_timeout) with ``cases`` (plain-data text).

        ``phase_seconds``: the grader stops the run when one phase (a cell, an exercise) takes longer
        (the child's own alarm comes first); ``wall_seconds``: the whole run (default the limits').
        Never raises for the child.
        """

        def data(results_fd: int) -> bytes:
            full = dict(
                job,
                work=WORK,
                results_fd=results_fd,
                site=SITE,
                package="ptzlab",
                uid=box.uid,
                gid=box.gid,
                limits=dict(vars(self.limits)),
            )
            return json.dumps(full).encode() + b"\n" + cases.encode()

        return self.run_command(
            box,
            [PYTHON, "-I", f"{HARNESS}/runner.py"],
            stdin=data,
            phase_seconds=phase_seconds,
            wall_seconds=wall_seconds,
        )

    def run_command(
        self,
        box: Box,
        command: list[str],
        stdin=b"",
        phase_seconds: float | None = None,
        wall_seconds: float | None = None,
    ) -> ChildRun:
        """Run ``command`` (paths inside the box) in a fresh box, read its pipes bounded, then end it and its kin.

        ``stdin``: bytes, or a function of the results pipe's descriptor number (inherited under that
        number) returning them.
        """
        mountpoint = None
        if self.kind == "bwrap":
            command = self._bwrap_command() + command
        else:
            mountpoint = Path(tempfile.mkdtemp(prefix="box-", dir=self.base))
            spec = {"root": str(mountpoint), "ops": self.layout, "command": command, "cwd": WORK}
            command = [sys.executable, "-I", str(HERE / "boxer.py"), json.dumps(spec)]
        env = {
            "PATH": "/usr/bin:/bin",
            "HOME": WORK,
            "TMPDIR": WORK,
            "LANG": "C.UTF-8",
            "LC_ALL": "C.UTF-8",
            "LD_LIBRARY_PATH": f"{BOX}/python/lib",
            "OMP_NUM_THREADS": "1",
            "OPENBLAS_NUM_THREADS": "1",
            "MKL_NUM_THREADS": "1",
            "PYTHONDONTWRITEBYTECODE": "1",
            "MPLBACKEND": "Agg",
        }
        job = os.memfd_create(
            "ptzlab-job", os.MFD_CLOEXEC
        )  # anonymous: gone when the run ends, killed or not
        results_read, results_write = os.pipe()
        out_read, out_write = os.pipe()
        if callable(stdin):
            stdin = stdin(results_write)
        try:
            os.write(job, stdin)
            os.lseek(job, 0, os.SEEK_SET)
            start = time.perf_counter()
            proc = subprocess.Popen(
                command,
                env=env,
                stdin=job,
                stdout=out_write,
                stderr=out_write,
                start_new_session=True,
                close_fds=True,
                pass_fds=(results_write,),
                cwd="/",
            )
        finally:
            for fd in (job, out_write, results_write):
                os.close(fd)
        try:
            run = self._watch(proc, out_read, results_read, start, phase_seconds, wall_seconds)
        finally:
            self._end(proc, box)
            run_tail = _drain(out_read, TAIL_BYTES)
            more = _drain(results_read, self.limits.result_bytes)
            os.close(out_read)
            os.close(results_read)
            if mountpoint is not None:
                with contextlib.suppress(OSError):
                    os.rmdir(mountpoint)
        run.tail = self.scrub(
            (run.tail.encode("latin-1") + run_tail)[-TAIL_BYTES:].decode("utf-8", "replace")
        )
        records, rest = _lines(run.pending + more)
        run.records += records + (
            [{"malformed": rest[:200].decode("utf-8", "replace")}] if rest.strip() else []
        )
        run.returncode = proc.returncode
        run.seconds = time.perf_counter() - start
        del run.pending
        return run

    def _bwrap_command(self) -> list[str]:
        # as root no user namespace (the box's process drops to its own uid of the host); else one
        unshare = (
            [
                "--unshare-pid",
                "--unshare-net",
                "--unshare-ipc",
                "--unshare-uts",
                "--unshare-cgroup-try",
            ]
            if self.as_root
            else ["--unshare-all"]
        )
        command = [self.bwrap, *unshare, "--die-with-parent", "--new-session", "--hostname", "box"]
        for op in self.layout:
            command += _bwrap_args(op)
        command += ["--remount-ro", "/", "--chdir", WORK]
        if (
            self.as_root
        ):  # the runner gives the work folder to the box's uid and drops to it: only these
            command += [
                "--cap-add",
                "CAP_SETUID",
                "--cap-add",
                "CAP_SETGID",
                "--cap-add",
                "CAP_CHOWN",
            ]
        return command + ["--"]

    def _watch(self, proc, out_fd, results_fd, start, phase_seconds, wall_seconds) -> ChildRun:
        """Read both pipes until the child exits or a limit is hit."""
        wall = self.limits.wall_seconds if wall_seconds is None else wall_seconds
        run = ChildRun(0, "", "", 0.0)
        run.pending = b""
        tail, printed, result_total = b"", 0, 0
        phase_start = start
        open_fds = [out_fd, results_fd]
        result_cap = self.limits.result_bytes * 4 + (1 << 20)
        while True:
            now = time.perf_counter()
            if proc.poll() is not None:
                break
            if now - start > wall:
                run.stopped = f"it ran longer than {wall:.0f} s"
                break
            if phase_seconds is not None and now - phase_start > phase_seconds + _grace(
                phase_seconds
            ):
                run.stopped = f"it ran longer than {phase_seconds:.0f} s"
                break
            ready = (
                select.select(open_fds, [], [], 0.2)[0] if open_fds else (time.sleep(0.05) or [])
            )
            for fd in ready:
                chunk = os.read(fd, 1 << 16)
                if not chunk:
                    open_fds.remove(fd)
                elif fd == out_fd:
                    printed += len(chunk)
                    tail = (tail + chunk)[-TAIL_BYTES:]
                else:
                    result_total += len(chunk)
                    records, run.pending = _lines(run.pending + chunk)
                    for record in records:
                        if isinstance(record, dict) and isinstance(record.get("start"), str):
                            run.phase, phase_start = record["start"][:80], time.perf_counter()
                    run.records += records
                    if len(run.pending) > self.limits.result_bytes:
                        run.stopped = f"it wrote an output record larger than {self.limits.result_bytes} bytes"
            if printed > self.limits.output_bytes:
                run.stopped = f"it wrote more than {self.limits.output_bytes} bytes to its output"
            elif result_total > result_cap:
                run.stopped = f"it wrote more than {result_cap} bytes of outputs"
            if run.stopped:
                break
        run.tail = tail.decode("latin-1")
        return run

    def _end(self, proc: subprocess.Popen, box: Box) -> None:
        """Kill the child's process group (its box's pid namespace dies with it) and every process of its uid."""
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
        if box.uid is not None:
            kill_uid(box.uid, box.gid)
        proc.wait()


def _grace(phase_seconds: float) -> float:
    """How long after its own alarm the grader waits before it stops a phase itself."""
    return 2.0 + 0.1 * phase_seconds


def _lines(data: bytes) -> tuple[list, bytes]:
    """The JSON objects of the complete lines in ``data`` (lines that are not JSON are skipped), and the rest."""
    *complete, rest = data.split(b"\n")
    records = []
    for line in complete:
        try:
            records.append(json.loads(line))
        except (ValueError, RecursionError):
            records.append({"malformed": line[:200].decode("utf-8", "replace")})
    return records, rest


def _drain(fd: int, limit: int) -> bytes:
    """What is left in pipe ``fd`` (every writer is dead by now), at most ``limit`` bytes, without waiting."""
    os.set_blocking(fd, False)
    data = b""
    deadline = time.perf_counter() + 1.0
    while len(data) < limit and time.perf_counter() < deadline:
        try:
            chunk = os.read(fd, 1 << 16)
        except BlockingIOError:
            if not select.select([fd], [], [], 0.05)[0]:
                break
            continue
        if not chunk:
            break
        data += chunk
    return data[:limit]


def kill_uid(uid: int, gid: int) -> None:
    """SIGKILL every process of ``uid``: ``kill -9 -1`` run as that uid, then a sweep of /proc for stragglers."""
    if shutil.which("kill"):
        subprocess.run(
            ["kill", "-9", "-1"],
            user=uid,
            group=gid,
            extra_groups=[],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            cwd="/",
        )
    for _ in range(100):
        alive = pids_of(uid)
        if not alive:
            return
        for pid in alive:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        time.sleep(0.01)


def pids_of(uid: int) -> list[int]:
    """Live (not zombie) processes whose real uid is ``uid``."""
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            status = Path("/proc", entry, "status").read_text()
        except OSError:
            continue
        fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
        if int(fields["Uid"].split()[0]) == uid and not fields.get("State", "").strip().startswith(
            ("Z", "X")
        ):
            pids.append(int(entry))
    return pids


def read_limited(path: Path, limit: int, dir_fd: int | None = None) -> bytes | None:
    """The bytes of ``path`` when it is a regular file (not a link) of at most ``limit`` bytes, else None."""
    try:
        fd = os.open(
            path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, dir_fd=dir_fd
        )
    except OSError:
        return None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode) or info.st_size > limit:
            return None
        data = b""
        while len(data) <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - len(data)))
            if not chunk:
                break
            data += chunk
        return data if len(data) <= limit else None
    except OSError as err:
        if err.errno in (errno.EISDIR, errno.EIO):
            return None
        raise
    finally:
        os.close(fd)
