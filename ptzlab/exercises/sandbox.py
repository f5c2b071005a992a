"""Run one student's exercise code confined: a private folder, an unprivileged user, bubblewrap, limits.

:class:`Sandbox` makes, per run, a private temporary folder (a *box*)::

    BOX/            root-owned, 0711
      harness/      root-owned, read-only to the child: runner.py, plain_data.py, job.json, cases.json
      work/         the child's own (its uid, 0700): its working folder, HOME and TMPDIR, the notebook copy
      out/          the child's own: where ``runner.py`` writes the outputs the grader reads

and starts ``python -I harness/runner.py harness/job.json`` in a process group of its own (setsid), with an
environment that names no path of the grader's, stdin closed and stdout/stderr on one pipe read in
chunks up to :attr:`Limits.output_bytes` (more, and the child is stopped). Inside, ``runner.py`` drops to
the unprivileged uid and lowers the resource limits before any student code runs (when the grader is
root). ``kind``:

``'bwrap'``
    bubblewrap around it: the whole file system read-only, tmpfs over ``/tmp``, ``/var/tmp``, the other
    boxes and every path in ``hide`` (the package, the instructor notebooks, the submissions, the
    grader's outputs), the box bound back writable; new pid, network, ipc and uts namespaces; killed
    with the grader (``--die-with-parent``).
``'user'``
    the unprivileged user, for machines without bubblewrap; as root, ``runner.py`` also enters new network
    and mount namespaces with tmpfs over the paths in ``hide`` (where the kernel allows it). World-writable
    folders (``/tmp``) stay writable at the OS level; the audit hook refuses writing outside the box.
``'auto'``
    bwrap when ``/usr/bin/bwrap`` (or one on ``PATH``) runs here, else user.

After the child ends, times out or is stopped, its process group is killed, and every process left
under its uid (a detached child) is killed too; then the box is deleted.
"""
from __future__ import annotations

import json
import os
import select
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

KINDS = ("auto", "bwrap", "user")
#: First uid/gid of the graded processes when the grader is root (one per parallel job: UID_BASE + slot).
#: Nothing else on the machine may run under these ids: what runs under them is killed after each run.
UID_BASE = 64000
TAIL_BYTES = 2000


@dataclass
class Limits:
    """Caps on one graded process (all of them counted per process, the processes per uid).

    Attributes
    ----------
    wall_seconds : float
        Wall-clock time before the child is stopped.
    cpu_seconds : int
        CPU time (RLIMIT_CPU).
    memory_bytes : int
        Address space (RLIMIT_AS).
    file_bytes : int
        Largest file it may write (RLIMIT_FSIZE).
    processes : int
        Processes and threads of its uid (RLIMIT_NPROC; not enforced when the grader is not root).
    open_files : int
        Open file descriptors (RLIMIT_NOFILE).
    output_bytes : int
        Bytes read from its stdout and stderr before it is stopped.
    result_bytes : int
        Largest output file the grader reads back.
    """

    wall_seconds: float = 120.0
    cpu_seconds: int = 120
    memory_bytes: int = 3 << 30
    file_bytes: int = 64 << 20
    processes: int = 64
    open_files: int = 64
    output_bytes: int = 1 << 20
    result_bytes: int = 8 << 20


@dataclass
class ChildRun:
    """How a child ended: ``stopped`` says why the grader stopped it ('' when it exited by itself)."""

    returncode: int
    stopped: str
    tail: str
    seconds: float


@dataclass
class Box:
    root: Path
    harness: Path
    work: Path
    out: Path
    uid: int | None
    gid: int | None


def bwrap_path() -> str | None:
    """The bubblewrap executable when it can start a sandbox here, else None."""
    found = shutil.which("bwrap") or ("/usr/bin/bwrap" if os.access("/usr/bin/bwrap", os.X_OK) else None)
    if found is None:
        return None
    probe = subprocess.run([found, "--ro-bind", "/", "/", "--unshare-pid", "--unshare-net", "true"],
                           stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           timeout=30)
    return found if probe.returncode == 0 else None


def resolve_kind(kind: str) -> tuple[str, str | None]:
    """(``'bwrap'`` or ``'user'``, the bubblewrap executable or None) for ``kind`` (see the module docstring);
    ValueError if bwrap is asked for and absent."""
    if kind not in KINDS:
        raise ValueError(f"sandbox must be one of {', '.join(KINDS)}, got {kind!r}")
    if kind == "user":
        return "user", None
    found = bwrap_path()
    if found is not None:
        return "bwrap", found
    if kind == "bwrap":
        raise ValueError("--sandbox bwrap: bubblewrap is not installed or cannot start here "
                         "(Debian: apt-get install bubblewrap)")
    return "user", None


class Sandbox:
    """Boxes under one private base folder, and the confined runs in them (module docstring).

    Parameters
    ----------
    kind : str
        'auto', 'bwrap' or 'user'.
    hide : list of path-like
        Folders graded code must not see (hidden under bwrap, refused by the audit hook).
    limits : Limits
    """

    def __init__(self, kind: str = "auto", hide=(), hide_files=(), limits: Limits | None = None):
        self.kind, self.bwrap = resolve_kind(kind)
        self.limits = limits or Limits()
        self.base = Path(tempfile.mkdtemp(prefix="ptzlab-grading-")).resolve()
        os.chmod(self.base, 0o711)
        needed = [Path(p).resolve() for p in (sys.prefix, sys.base_prefix, Path(np_file()).parent)]
        folders = {Path(p).resolve() for p in hide if Path(p).is_dir()}
        # a folder that holds the interpreter cannot be hidden (the child needs it); its files stay refused
        self.hide = sorted(str(p) for p in folders if not any(n.is_relative_to(p) for n in needed)) + [str(self.base)]
        self.hide_files = sorted(str(Path(p).resolve()) for p in hide_files)
        self.denied = sorted({*self.hide, *map(str, folders), *self.hide_files})
        self.as_root = os.geteuid() == 0

    def close(self) -> None:
        shutil.rmtree(self.base, ignore_errors=True)

    # ----------------------------------------------------------------------------------- boxes
    def make_box(self, slot: int, files=()) -> Box:
        """A fresh box for the job in ``slot``, with copies of ``files`` (regular files only) in ``work/``."""
        root = Path(tempfile.mkdtemp(prefix=f"box{slot}-", dir=self.base))
        os.chmod(root, 0o711)
        uid = gid = UID_BASE + slot if self.as_root else None
        box = Box(root, root / "harness", root / "work", root / "out", uid, gid)
        box.harness.mkdir(mode=0o755)
        here = Path(__file__).resolve().parent
        for name in ("runner.py", "plain_data.py"):
            shutil.copyfile(here / name, box.harness / name)
        for folder in (box.work, box.out):
            folder.mkdir(mode=0o700)
        for path in files:
            shutil.copyfile(path, box.work / Path(path).name, follow_symlinks=False)
        if uid is not None:
            for path in [box.work, box.out, *box.work.iterdir()]:
                os.chown(path, uid, gid, follow_symlinks=False)
        return box

    def remove_box(self, box: Box) -> None:
        shutil.rmtree(box.root, ignore_errors=True)

    # ----------------------------------------------------------------------------------- runs
    def run(self, box: Box, job: dict, cases_file: Path) -> ChildRun:
        """Run ``runner.py`` on ``job`` (cells, exercises, check_timeout) in ``box``; never raises for the child."""
        shutil.copyfile(cases_file, box.harness / "cases.json")
        full = dict(job, cases=str(box.harness / "cases.json"), out=str(box.out), work=str(box.work),
                    writable=[str(box.work), str(box.out)], denied=self.denied, package="ptzlab",
                    uid=box.uid, gid=box.gid, limits=asdict(self.limits), unshare_net=self.kind == "user",
                    mount_hide=[p for p in self.hide if self.kind == "user" and not box.root.is_relative_to(p)],
                    mount_hide_files=[p for p in self.hide_files if self.kind == "user" and os.path.isfile(p)])
        (box.harness / "job.json").write_text(json.dumps(full))
        return self.run_command(box, [sys.executable, "-I", str(box.harness / "runner.py"),
                                      str(box.harness / "job.json")])

    def run_command(self, box: Box, command: list[str]) -> ChildRun:
        """Run ``command`` in ``box`` (under bwrap for that kind), read its output bounded, then end it and its kin."""
        if self.kind == "bwrap":
            command = self._bwrap_command(box) + command
        env = {"PATH": "/usr/bin:/bin", "HOME": str(box.work), "TMPDIR": str(box.work), "LANG": "C.UTF-8",
               "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
               "PYTHONDONTWRITEBYTECODE": "1", "MPLBACKEND": "Agg"}
        start = time.perf_counter()
        proc = subprocess.Popen(command, cwd=box.work, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, start_new_session=True, close_fds=True)
        try:
            stopped, tail = self._read_bounded(proc, start)
        finally:
            self._end(proc, box)
        return ChildRun(proc.returncode, stopped, tail.decode("utf-8", "replace"), time.perf_counter() - start)

    def _bwrap_command(self, box: Box) -> list[str]:
        command = [self.bwrap, "--ro-bind", "/", "/", "--dev", "/dev", "--proc", "/proc",
                   "--tmpfs", "/tmp", "--tmpfs", "/var/tmp", "--tmpfs", "/dev/shm"]
        for path in self.hide:
            command += ["--tmpfs", path]
        for path in self.hide_files:
            if os.path.isfile(path):
                command += ["--ro-bind", "/dev/null", path]
        command += ["--bind", str(box.root), str(box.root), "--ro-bind", str(box.harness), str(box.harness),
                    "--unshare-ipc", "--unshare-pid", "--unshare-net", "--unshare-uts", "--unshare-cgroup-try",
                    "--die-with-parent", "--new-session", "--chdir", str(box.work)]
        if self.as_root:  # the runner drops to the box's uid itself: it needs these two, and only these
            command += ["--cap-add", "CAP_SETUID", "--cap-add", "CAP_SETGID"]
        else:
            command += ["--unshare-user"]
        return command

    def _read_bounded(self, proc: subprocess.Popen, start: float) -> tuple[str, bytes]:
        """Read the child's output until it closes, keeping the last :data:`TAIL_BYTES`: ``(stopped, tail)``."""
        fd, total, tail = proc.stdout.fileno(), 0, b""
        deadline = start + self.limits.wall_seconds
        while True:
            left = deadline - time.perf_counter()
            if left <= 0:
                return f"it ran longer than {self.limits.wall_seconds:.0f} s", tail
            ready, _, _ = select.select([fd], [], [], min(left, 1.0))
            if not ready:
                continue
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                break
            total += len(chunk)
            tail = (tail + chunk)[-TAIL_BYTES:]
            if total > self.limits.output_bytes:
                return f"it wrote more than {self.limits.output_bytes} bytes to its output", tail
        try:
            proc.wait(timeout=max(0.1, deadline - time.perf_counter()))
        except subprocess.TimeoutExpired:
            return f"it ran longer than {self.limits.wall_seconds:.0f} s", tail
        return "", tail

    def _end(self, proc: subprocess.Popen, box: Box) -> None:
        """Kill whatever runs under the box's uid and the child's process group; reap it; drain the pipe.

        The pipe is read to its end (every process holding it gone) before it is closed, so that no
        straggler sees a broken pipe and goes on running student code.
        """
        if box.uid is not None:  # first the student's processes, detached ones (setsid) too
            kill_uid(box.uid, box.gid)
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        proc.wait()
        fd, deadline = proc.stdout.fileno(), time.perf_counter() + 5.0
        while time.perf_counter() < deadline and select.select([fd], [], [], 0.5)[0] and os.read(fd, 1 << 16):
            pass
        proc.stdout.close()
        if box.uid is not None:
            kill_uid(box.uid, box.gid)


def kill_uid(uid: int, gid: int) -> None:
    """SIGKILL every process of ``uid``: ``kill -9 -1`` run as that uid, then a sweep of /proc for stragglers."""
    if shutil.which("kill"):
        subprocess.run(["kill", "-9", "-1"], user=uid, group=gid, extra_groups=[], stdin=subprocess.DEVNULL,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for _ in range(100):
        alive = pids_of(uid)
        if not alive:
            return
        for pid in alive:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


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
        if int(fields["Uid"].split()[0]) == uid and not fields.get("State", "").strip().startswith(("Z", "X")):
            pids.append(int(entry))
    return pids


def np_file() -> str:
    """Where NumPy lives (the child imports it)."""
    import numpy

    return numpy.__file__


def read_limited(path: Path, limit: int) -> bytes | None:
    """The bytes of ``path`` when it is a regular file (not a link) of at most ``limit`` bytes, else None."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError:
        return None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode) or info.st_size > limit:
            return None
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(limit + 1)
        return data if len(data) <= limit else None
    finally:
        os.close(fd)
