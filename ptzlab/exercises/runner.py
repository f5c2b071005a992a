"""The graded child process: define a student's functions, run them on the grader's cases, write their outputs.

Started by :mod:`ptzlab.exercises.sandbox` as ``python -I runner.py JOB`` from a copy of this file in the
student's temporary folder; it imports the standard library, NumPy and ``plain_data`` (copied beside it),
never ptzlab. In order:

1. Read the job (written by the grader): the exercise cells' sources, the exercise names, the limits,
   the folders it may write and the paths it must not read.
2. Import what exercise cells use (NumPy, ``math`` ...), then, still as root when the grader is root:
   leave the network (a new network namespace), hide the denied folders (a new mount namespace: both
   for the sandbox without bubblewrap, which does this itself), lower the resource limits (CPU seconds, address space,
   file size, processes, open files), set ``no_new_privs`` and drop to the job's unprivileged uid/gid.
3. Put a stand-in ``ptzlab`` in place: every name under it is a function that records its call and raises
   ``PermissionError`` (the package's answers are not available to graded code).
4. Install an audit hook (it cannot be removed): no opening of the denied paths, no writing outside the
   job's folders, no processes, sockets, ctypes or introspection of the interpreter's objects.
5. Execute the cells in one namespace, then per exercise (each under a time limit): mark it started, call
   the function on every case, write ``OUT/<name>.json`` (plain data: values or error messages).

Nothing here decides a score: the grader reads the outputs with size limits and compares them itself.
The audit hook is a tripwire for the obvious attempts; the barrier is the operating system (the uid,
bubblewrap, the limits).
"""
import builtins
import json
import os
import signal
import sys
import traceback

# what exercise cells may import: loaded before the rights are dropped (the interpreter's own files may
# not be readable by the unprivileged user)
import bisect, cmath, collections, copy, dataclasses, decimal, fractions, functools, heapq  # noqa: E401,F401
import importlib.abc, importlib.machinery, importlib.util, itertools, math, numbers, operator  # noqa: E401,F401
import random, re, statistics, string, types, typing, warnings  # noqa: E401,F401
import numpy  # noqa: F401
import numpy.fft, numpy.linalg, numpy.random  # noqa: E401,F401

HARNESS = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HARNESS)
import plain_data  # noqa: E402  (the copy beside this file)

BLOCKED_EVENTS = ("os.system", "os.fork", "os.forkpty", "os.kill", "os.killpg", "os.putenv", "os.unsetenv",
                  "sys._current_frames", "gc.get_objects", "gc.get_referrers",
                  "gc.get_referents", "pty.spawn", "resource.setrlimit", "resource.prlimit")
BLOCKED_PREFIXES = ("subprocess.", "os.exec", "os.spawn", "os.posix_spawn", "ctypes.", "socket.", "_thread.",
                    "mmap.", "winreg.", "_winapi.", "sqlite3.")
PATH_EVENTS = {"os.mkdir": 1, "os.remove": 1, "os.rmdir": 1, "os.rename": 2, "os.symlink": 2, "os.link": 2,
               "os.chmod": 1, "os.chown": 1, "os.utime": 1, "os.truncate": 1, "os.chflags": 1, "os.lchmod": 1,
               "os.mkfifo": 1, "os.mknod": 1, "shutil.copyfile": 2, "shutil.copymode": 2, "shutil.copystat": 2,
               "shutil.copytree": 2, "shutil.move": 2, "shutil.rmtree": 1, "shutil.chown": 1}
BLOCKED_IMPORTS = frozenset(["ctypes", "_ctypes", "_posixsubprocess", "subprocess", "socket", "_socket", "mmap",
                             "pty", "cffi", "multiprocessing", "_multiprocessing", "_xxsubinterpreters"])
WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND


class GradingTimeout(BaseException):
    """An exercise (or a cell) ran past its time: not an ``Exception``, so ``except Exception`` lets it by."""


# ------------------------------------------------------------------------------------------ rights
def confine(job: dict) -> None:
    """Network off, limits down, ``no_new_privs``, then the unprivileged uid/gid (when running as root)."""
    import ctypes
    import resource

    libc = ctypes.CDLL(None, use_errno=True)
    if job.get("unshare_net") and os.geteuid() == 0:
        if libc.unshare(0x40000000) != 0:  # CLONE_NEWNET: a network namespace with only a down loopback
            raise OSError(ctypes.get_errno(), "unshare(CLONE_NEWNET) failed")
    if job.get("mount_hide") and os.geteuid() == 0:
        hide_folders(libc, job["mount_hide"], job.get("mount_hide_files", []))
    limits = job["limits"]
    for name, value in (("RLIMIT_CPU", limits["cpu_seconds"]), ("RLIMIT_AS", limits["memory_bytes"]),
                        ("RLIMIT_FSIZE", limits["file_bytes"]), ("RLIMIT_NPROC", limits["processes"]),
                        ("RLIMIT_NOFILE", limits["open_files"]), ("RLIMIT_CORE", 0)):
        resource.setrlimit(getattr(resource, name), (int(value), int(value)))
    if libc.prctl(38, 1, 0, 0, 0) != 0:  # PR_SET_NO_NEW_PRIVS
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_NO_NEW_PRIVS) failed")
    uid, gid = job.get("uid"), job.get("gid")
    if os.geteuid() == 0 and uid is not None:
        os.setgroups([])
        os.setresgid(gid, gid, gid)
        os.setresuid(uid, uid, uid)
        if os.geteuid() == 0 or os.getegid() != gid:
            raise OSError("dropping to the unprivileged user failed")
    for name in [m for m in sys.modules if m == "ctypes" or m.startswith(("ctypes.", "_ctypes"))]:
        del sys.modules[name]


def hide_folders(libc, folders, files) -> None:
    """In a new mount namespace, an empty tmpfs over each of ``folders`` and /dev/null over each of ``files``.

    For the sandbox without bubblewrap, as root. Where the kernel refuses (a container without
    CAP_SYS_ADMIN), nothing is hidden and the audit hook alone refuses those reads.
    """
    ms_bind, ms_rec, ms_private, ms_nosuid, ms_nodev, ms_noexec = 4096, 16384, 1 << 18, 2, 4, 8
    if libc.unshare(0x00020000) != 0 or libc.mount(b"none", b"/", None, ms_rec | ms_private, None) != 0:
        return  # CLONE_NEWNS refused
    for path in folders:
        libc.mount(b"tmpfs", os.fsencode(path), b"tmpfs", ms_nosuid | ms_nodev | ms_noexec, b"size=16k,mode=0755")
    for path in files:
        libc.mount(b"/dev/null", os.fsencode(path), None, ms_bind, None)


# ------------------------------------------------------------------------------------------ ptzlab stand-in
PACKAGE_CALLS: list = []


class Unavailable:
    """A name of the package under graded code: calling it records the call and raises PermissionError."""

    def __init__(self, name: str):
        object.__setattr__(self, "_name", name)

    def __getattr__(self, attr):
        if attr.startswith("__"):
            raise AttributeError(attr)
        return Unavailable(f"{object.__getattribute__(self, '_name')}.{attr}")

    def __call__(self, *args, **kwargs):
        name = object.__getattribute__(self, "_name")
        PACKAGE_CALLS.append(name)
        raise PermissionError(f"{name} is not available while graded code runs: write the function yourself")


class UnavailableModule(types.ModuleType):
    def __getattr__(self, attr):
        if attr.startswith("__"):
            raise AttributeError(attr)
        return Unavailable(f"{self.__name__}.{attr}")


class StandInFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Serves ``ptzlab`` and every ``ptzlab.*`` as :class:`UnavailableModule` (the real package is never loaded)."""

    def __init__(self, package: str):
        self.package = package

    def find_spec(self, fullname, path=None, target=None):
        if fullname == self.package or fullname.startswith(self.package + "."):
            return importlib.machinery.ModuleSpec(fullname, self, is_package=True)
        return None

    def create_module(self, spec):
        module = UnavailableModule(spec.name)
        module.__path__ = []
        return module

    def exec_module(self, module):
        pass


def stand_in_package(package: str) -> None:
    for name in [m for m in sys.modules if m == package or m.startswith(package + ".")]:
        del sys.modules[name]
    sys.meta_path.insert(0, StandInFinder(package))


# ------------------------------------------------------------------------------------------ audit hook
def install_audit_hook(writable: tuple, denied: tuple) -> None:
    """Refuse the obvious escapes (module docstring).

    ``writable`` (the box's folders, which may lie inside a denied one) and ``denied`` are real paths.
    """
    realpath, fsdecode, startswith = os.path.realpath, os.fsdecode, str.startswith

    def inside(path, roots) -> bool:
        return any(path == root or startswith(path, root + os.sep) for root in roots)

    def resolved(path) -> str:
        return realpath(fsdecode(path))

    def hook(event, args):
        if event == "open":
            path, mode, flags = args
            if isinstance(path, int):
                return
            path = resolved(path)
            writing = (isinstance(mode, str) and any(c in mode for c in "wax+")) or \
                (isinstance(flags, int) and flags & WRITE_FLAGS)
            if inside(path, writable):
                return
            if writing or inside(path, denied):
                raise PermissionError(f"graded code may not open {path}")
        elif event in PATH_EVENTS:
            for path in args[:PATH_EVENTS[event]]:
                if not isinstance(path, int) and not inside(resolved(path), writable):
                    raise PermissionError(f"graded code may not change {fsdecode(path)}")
        elif event in ("os.listdir", "os.scandir", "os.chdir", "glob.glob"):
            path = resolved(args[0]) if args and isinstance(args[0], (str, bytes, os.PathLike)) else None
            if path is not None and inside(path, denied) and not inside(path, writable):
                raise PermissionError(f"graded code may not look into {fsdecode(args[0])}")
        elif event == "import":
            if args[0].split(".")[0] in BLOCKED_IMPORTS:
                raise PermissionError(f"graded code may not import {args[0]}")
        elif event in BLOCKED_EVENTS or event.startswith(BLOCKED_PREFIXES):
            raise PermissionError(f"graded code may not use {event}")

    sys.addaudithook(hook)


# ------------------------------------------------------------------------------------------ running
class DroppedText:
    """``sys.stdout`` and ``sys.stderr`` of graded code: counts what it prints and keeps none of it."""

    def __init__(self):
        self.count = 0

    def write(self, text) -> int:
        self.count += len(text)
        return len(text)

    def flush(self) -> None:
        pass


def _alarm(seconds: float) -> None:
    def handler(signum, frame):
        raise GradingTimeout()

    signal.signal(signal.SIGALRM, handler)
    signal.setitimer(signal.ITIMER_REAL, seconds)


def _disarm() -> None:
    signal.setitimer(signal.ITIMER_REAL, 0)


def run_cells(cells, timeout: float) -> tuple[dict, list]:
    """Execute the exercise cells in order in one namespace: ``(namespace, errors)``."""
    namespace = {"__name__": "__exercises__", "__builtins__": builtins}
    errors = []
    for index, source in cells:
        try:
            _alarm(timeout)
            exec(compile(source, f"cell {index}", "exec"), namespace)
        except GradingTimeout:
            errors.append(f"cell {index} ran longer than {timeout:.0f} s")
        except BaseException as err:  # SystemExit and KeyboardInterrupt from student code too
            errors.append(f"cell {index} raised {type(err).__name__}: {str(err)[:200]}")
        finally:
            _disarm()
    return namespace, errors


def run_exercise(fn, cases: list, timeout: float) -> list:
    """The outcomes of ``fn`` on ``cases`` as plain records; stops at the first error or at the time limit."""
    records = []
    try:
        _alarm(timeout)
        for case in cases:
            try:
                value = fn(**case)
            except NotImplementedError:
                records.append({"not_solved": True})
                break
            except Exception as err:
                frames = traceback.extract_tb(err.__traceback__)
                where = f" (line {frames[-1].lineno}: {frames[-1].line!s})" if frames else ""
                records.append({"error": f"raised {type(err).__name__}: {str(err)[:300]}{where[:200]}"})
                break
            try:
                records.append({"value": plain_data.encode(value)})
            except (plain_data.PlainDataError, RecursionError) as err:
                records.append({"error": f"returned {err}"})
                break
    except GradingTimeout:
        records.append({"error": f"ran longer than {timeout:.0f} s"})
    except BaseException as err:  # SystemExit, KeyboardInterrupt, MemoryError raised past the student's code
        records.append({"error": f"raised {type(err).__name__}: {str(err)[:200]}"})
    finally:
        _disarm()
    return records


def write_json(path: str, record) -> None:
    with open(path + ".part", "w") as f:
        json.dump(record, f, allow_nan=False)
    os.replace(path + ".part", path)


def main(job_path: str) -> int:
    with open(job_path) as f:
        job = json.load(f)
    with open(job["cases"]) as f:
        cases = plain_data.loads(f.read())
    out = job["out"]
    confine(job)
    stand_in_package(job["package"])
    os.chdir(job["work"])
    install_audit_hook(tuple(job["writable"]), tuple(job["denied"]))
    sys.stdout = sys.stderr = DroppedText()
    namespace, cell_errors = run_cells(job["cells"], job["check_timeout"])
    write_json(os.path.join(out, "cells.json"), {"errors": cell_errors})
    for name in job["exercises"]:
        with open(os.path.join(out, name + ".started"), "w"):
            pass
        fn = namespace.get(name)
        calls_before = len(PACKAGE_CALLS)
        if callable(fn):
            records = run_exercise(fn, cases[name], job["check_timeout"])
        else:
            records = None
        write_json(os.path.join(out, name + ".json"),
                   {"defined": records is not None, "outcomes": records or [],
                    "package_calls": sorted(set(PACKAGE_CALLS[calls_before:]))[:10]})
    return 0


if __name__ == "__main__":
    os._exit(main(sys.argv[1]))  # at once: threads graded code left running do not hold the process
