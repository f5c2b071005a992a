"""The graded child process: define a student's functions, run them on the grader's cases, write their outputs.

Started by :mod:`ptzlab.exercises.sandbox` inside a box as ``/box/python/bin/python3 -I
/box/harness/runner.py``; it imports the standard library, NumPy (from ``/box/site``) and
``plain_data`` (beside it), never ptzlab. In order:

1. Read the job from stdin (an anonymous file the grader wrote): one JSON line (the exercise cells'
   sources, the exercise names, the limits, the uid, the results pipe's descriptor), then the case
   inputs as plain data. stdin is closed after.
2. Still as root when the grader is root: give the work folder to the job's uid, lower the resource
   limits (CPU seconds, address space, file size, processes, open files), set ``no_new_privs`` and drop
   to the job's unprivileged uid/gid. (The box itself, its namespaces and its read-only root are
   bubblewrap's or ``boxer.py``'s.)
3. Put a stand-in ``ptzlab`` in place: every name under it is a function that records its call and raises
   ``PermissionError`` (the package's answers are not available to graded code).
4. Install an audit hook (it cannot be removed, and it keeps its tables to itself): no writing outside the
   work folder, no processes, sockets, ctypes or introspection of the interpreter's objects.
5. Execute the cells in one namespace, then per exercise (each under a time limit the grader also
   enforces from outside): announce it, call the function on every case, send its record (plain data:
   values or error messages) as one JSON line on the results pipe.

Nothing here decides a score: the grader reads the records with size limits and compares them itself.
The audit hook is a tripwire for the obvious attempts; the barrier is the operating system (the box,
the uid, the limits).
"""

import builtins
import json
import os
import signal
import sys
import traceback

HARNESS = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [HARNESS] + [
    p for p in sys.path if not p.endswith(("site-packages", "dist-packages"))
]

# what exercise cells may import: loaded before the rights are dropped
import bisect
import cmath
import collections
import copy
import dataclasses
import decimal
import fractions
import functools
import heapq  # noqa: F401
import importlib.abc
import importlib.machinery
import importlib.util
import itertools
import math
import numbers
import operator  # noqa: F401
import random
import re
import statistics
import string
import types
import typing
import warnings  # noqa: F401

BLOCKED_EVENTS = (
    "os.system",
    "os.fork",
    "os.forkpty",
    "os.kill",
    "os.killpg",
    "os.putenv",
    "os.unsetenv",
    "sys._current_frames",
    "gc.get_objects",
    "gc.get_referrers",
    "gc.get_referents",
    "pty.spawn",
    "resource.setrlimit",
    "resource.prlimit",
    "sys.setprofile",
    "sys.settrace",
    "object.__setattr__.__code__",
)
BLOCKED_PREFIXES = (
    "subprocess.",
    "os.exec",
    "os.spawn",
    "os.posix_spawn",
    "ctypes.",
    "socket.",
    "_thread.",
    "mmap.",
    "winreg.",
    "_winapi.",
    "sqlite3.",
)
PATH_EVENTS = {
    "os.mkdir": 1,
    "os.remove": 1,
    "os.rmdir": 1,
    "os.rename": 2,
    "os.symlink": 2,
    "os.link": 2,
    "os.chmod": 1,
    "os.chown": 1,
    "os.utime": 1,
    "os.truncate": 1,
    "os.chflags": 1,
    "os.lchmod": 1,
    "os.mkfifo": 1,
    "os.mknod": 1,
    "shutil.copyfile": 2,
    "shutil.copymode": 2,
    "shutil.copystat": 2,
    "shutil.copytree": 2,
    "shutil.move": 2,
    "shutil.rmtree": 1,
    "shutil.chown": 1,
}
BLOCKED_IMPORTS = frozenset(
    [
        "ctypes",
        "_ctypes",
        "_posixsubprocess",
        "subprocess",
        "socket",
        "_socket",
        "mmap",
        "pty",
        "cffi",
        "multiprocessing",
        "_multiprocessing",
        "_xxsubinterpreters",
    ]
)
WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND


class GradingTimeout(BaseException):
    """An exercise (or a cell) ran past its time: not an ``Exception``, so ``except Exception`` lets it by."""


# ------------------------------------------------------------------------------------------ rights
def confine(job: dict) -> None:
    """Work folder to the job's uid, limits down, ``no_new_privs``, then the unprivileged uid/gid (as root)."""
    import ctypes
    import resource

    uid, gid = job.get("uid"), job.get("gid")
    root = os.geteuid() == 0 and uid is not None
    if root:
        os.chown(job["work"], uid, gid)
        os.chmod(job["work"], 0o700)
    limits = job["limits"]
    for name, value in (
        ("RLIMIT_CPU", limits["cpu_seconds"]),
        ("RLIMIT_AS", limits["memory_bytes"]),
        ("RLIMIT_FSIZE", limits["file_bytes"]),
        ("RLIMIT_NPROC", limits["processes"]),
        ("RLIMIT_NOFILE", limits["open_files"]),
        ("RLIMIT_CORE", 0),
    ):
        if (
            name != "RLIMIT_NPROC" or root
        ):  # processes count per uid: only a uid of its own is capped
            resource.setrlimit(getattr(resource, name), (int(value), int(value)))
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(38, 1, 0, 0, 0) != 0:  # PR_SET_NO_NEW_PRIVS
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_NO_NEW_PRIVS) failed")
    if root:
        os.setgroups([])
        os.setresgid(gid, gid, gid)
        os.setresuid(uid, uid, uid)
        if os.geteuid() == 0 or os.getegid() != gid or os.getuid() != uid:
            raise OSError("dropping to the unprivileged user failed")
    for name in [m for m in sys.modules if m == "ctypes" or m.startswith(("ctypes.", "_ctypes"))]:
        del sys.modules[name]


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
        raise PermissionError(
            f"{name} is not available while graded code runs: write the function yourself"
        )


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
def install_audit_hook(writable: tuple) -> None:
    """Refuse the obvious escapes (module docstring).

    Everything the hook consults is bound here, in its closure: rebinding this module's tables or the
    builtins later changes nothing. ``writable`` are real paths.
    """
    realpath, fsdecode, startswith, is_a = os.path.realpath, os.fsdecode, str.startswith, isinstance
    sep, str_, int_ = os.sep, str, int
    writable, write_flags = tuple(writable), WRITE_FLAGS
    path_events, blocked_events = dict(PATH_EVENTS), frozenset(BLOCKED_EVENTS)
    blocked_prefixes, blocked_imports = tuple(BLOCKED_PREFIXES), frozenset(BLOCKED_IMPORTS)
    denied = PermissionError

    def inside(path) -> bool:
        for root in writable:
            if path == root or startswith(path, root + sep):
                return True
        return False

    def hook(event, args):
        if event == "open":
            path, mode, flags = args
            if is_a(path, int_):
                return
            writing = (
                is_a(mode, str_) and ("w" in mode or "a" in mode or "x" in mode or "+" in mode)
            ) or (is_a(flags, int_) and flags & write_flags)
            if writing and not inside(realpath(fsdecode(path))):
                raise denied(f"graded code may not write {fsdecode(path)}")
        elif event in path_events:
            for path in args[: path_events[event]]:
                if not is_a(path, int_) and not inside(realpath(fsdecode(path))):
                    raise denied(f"graded code may not change {fsdecode(path)}")
        elif event == "import":
            name = args[0]
            if is_a(name, str_) and name.split(".")[0] in blocked_imports:
                raise denied(f"graded code may not import {name}")
        elif event in blocked_events or startswith(event, blocked_prefixes):
            raise denied(f"graded code may not use {event}")

    sys.addaudithook(hook)
    del hook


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


def run_cells(cells, timeout: float, announce) -> tuple[dict, list]:
    """Execute the exercise cells in order in one namespace (``announce(index)`` before each):
    ``(namespace, errors)``."""
    namespace = {"__name__": "__exercises__", "__builtins__": builtins}
    errors = []
    for index, source in cells:
        announce(index)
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
                records.append(
                    {"error": f"raised {type(err).__name__}: {str(err)[:300]}{where[:200]}"}
                )
                break
            try:
                records.append({"value": plain_data.encode(value)})
            except (plain_data.PlainDataError, RecursionError) as err:
                records.append({"error": f"returned {err}"})
                break
    except GradingTimeout:
        records.append({"error": f"ran longer than {timeout:.0f} s"})
    except (
        BaseException
    ) as err:  # SystemExit, KeyboardInterrupt, MemoryError raised past the student's code
        records.append({"error": f"raised {type(err).__name__}: {str(err)[:200]}"})
    finally:
        _disarm()
    return records


def send(results, record) -> None:
    """One JSON line on the results pipe."""
    results.write(json.dumps(record, allow_nan=False) + "\n")
    results.flush()


def main() -> int:
    global numpy, plain_data
    head = sys.stdin.buffer.readline()
    job = json.loads(head)
    text = sys.stdin.buffer.read()
    os.close(0)
    os.open(os.devnull, os.O_RDONLY)
    sys.path.append(job["site"])
    import numpy
    import numpy.fft
    import numpy.linalg
    import numpy.ma
    import numpy.random
    import plain_data

    cases = plain_data.loads(text)
    del text
    results = os.fdopen(job["results_fd"], "w")
    confine(job)
    stand_in_package(job["package"])
    os.chdir(job["work"])
    install_audit_hook((os.path.realpath(job["work"]),))
    sys.stdout = sys.stderr = DroppedText()
    namespace, cell_errors = run_cells(
        job["cells"], job["check_timeout"], lambda i: send(results, {"start": f"cell {i}"})
    )
    send(results, {"cells": cell_errors})
    for name in job["exercises"]:
        send(results, {"start": name})
        fn = namespace.get(name)
        calls_before = len(PACKAGE_CALLS)
        if callable(fn):
            records = run_exercise(fn, cases[name], job["check_timeout"])
        else:
            records = None
        send(
            results,
            {
                "exercise": name,
                "record": {
                    "defined": records is not None,
                    "outcomes": records or [],
                    "package_calls": sorted(set(PACKAGE_CALLS[calls_before:]))[:10],
                },
            },
        )
    return 0


if __name__ == "__main__":
    os._exit(main())  # at once: threads graded code left running do not hold the process
