"""Build a grading box without bubblewrap (``--sandbox user``), as root: the mounts bubblewrap would make.

Started by :mod:`ptzlab.exercises.sandbox` as ``python -I boxer.py SPEC`` (standard library only; SPEC
is JSON: ``root``, an empty root-owned folder to mount the box on, ``ops``, the box's mounts in order,
``command`` and ``cwd``, paths inside the box). In order:

1. New mount, pid, network, ipc and uts namespaces (``unshare``); mounts made private.
2. A fork: the child is pid 1 of the new pid namespace and dies with this process
   (``PR_SET_PDEATHSIG``), which ends every process of the namespace.
3. pid 1 mounts a tmpfs on ``root``, binds each allowed path read-only (devices read-write), mounts
   the tmpfs folders (the work folder size-limited), makes the root read-only, then forks the
   command, which enters the box (``chroot``) and executes it; pid 1 reaps what is left to it and, when
   the command ends, exits with its status (which ends whatever else runs in the namespace).

Anything the kernel refuses ends the run with one line on stderr naming it (the grader reports it).
"""

import ctypes
import json
import os
import signal
import sys

CLONE_NEWNS, CLONE_NEWUTS, CLONE_NEWIPC, CLONE_NEWPID, CLONE_NEWNET = (
    0x20000,
    0x4000000,
    0x8000000,
    0x20000000,
    0x40000000,
)
MS_RDONLY, MS_NOSUID, MS_NODEV, MS_REMOUNT, MS_BIND, MS_REC, MS_PRIVATE = (
    1,
    2,
    4,
    32,
    4096,
    16384,
    1 << 18,
)
PR_SET_PDEATHSIG = 1
LIBC = ctypes.CDLL(None, use_errno=True)


def fail(what: str) -> None:
    err = ctypes.get_errno()
    sys.stderr.write(
        f"the box without bubblewrap cannot be built here: {what} failed "
        f"({os.strerror(err) if err else 'refused'})\n"
    )
    sys.stderr.flush()
    os._exit(125)


def mount(source, target, fstype, flags, data=None) -> None:
    def enc(v):
        return None if v is None else os.fsencode(v)

    if LIBC.mount(enc(source), enc(target), enc(fstype), flags, enc(data)) != 0:
        fail(f"mount {target}")


def make_point(path: str, like: str | None) -> None:
    """An empty folder, or an empty file when ``like`` is not a folder, at ``path`` (parents made)."""
    os.makedirs(os.path.dirname(path), mode=0o755, exist_ok=True)
    if like is not None and not os.path.isdir(like):
        if not os.path.lexists(path):
            os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW, 0o644))
    else:
        os.makedirs(path, mode=0o755, exist_ok=True)


def build(root: str, ops: list) -> None:
    mount("tmpfs", root, "tmpfs", MS_NOSUID | MS_NODEV, "size=1m,mode=0755")
    for op in ops:
        kind, target = op[0], root + (op[1] if op[0] in ("tmpfs", "dir") else op[2])
        if kind == "dir":
            os.makedirs(target, mode=int(op[2]), exist_ok=True)
            os.chmod(target, int(op[2]))
        elif kind in ("ro", "dev"):
            make_point(target, op[1])
            mount(op[1], target, None, MS_BIND | MS_REC)
            if kind == "ro":
                mount(None, target, None, MS_REMOUNT | MS_BIND | MS_RDONLY | MS_NOSUID | MS_NODEV)
        elif kind == "tmpfs":
            make_point(target, None)
            mount(
                "tmpfs",
                target,
                "tmpfs",
                MS_NOSUID | MS_NODEV,
                f"size={int(op[2])},mode={int(op[3]):04o}",
            )
        elif kind == "symlink":
            os.makedirs(os.path.dirname(target), mode=0o755, exist_ok=True)
            os.symlink(op[1], target)
        else:
            fail(f"an unknown mount {kind!r}")
    mount(None, root, None, MS_REMOUNT | MS_RDONLY | MS_NOSUID | MS_NODEV, "size=1m,mode=0755")


def init(spec: dict) -> int:
    """pid 1 of the box: build it, run the command inside it, reap everything; the command's status."""
    if LIBC.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        fail("prctl(PR_SET_PDEATHSIG)")
    build(spec["root"], spec["ops"])
    command = os.fork()
    if command == 0:
        os.chroot(spec["root"])
        os.chdir(spec["cwd"])
        os.execve(spec["command"][0], spec["command"], dict(os.environ))
    while (
        True
    ):  # reap what is left to pid 1, until the command ends (pid 1's exit ends all the rest)
        try:
            pid, code = os.waitpid(-1, 0)
        except ChildProcessError:
            return 1
        if pid == command:
            status = os.waitstatus_to_exitcode(code)
            return 128 - status if status < 0 else status


def main() -> int:
    spec = json.loads(sys.argv[1])
    if os.geteuid() != 0:
        fail("running as root")
    if LIBC.unshare(CLONE_NEWNS | CLONE_NEWPID | CLONE_NEWNET | CLONE_NEWIPC | CLONE_NEWUTS) != 0:
        fail("unshare (new mount, pid, network, ipc and uts namespaces)")
    mount(None, "/", None, MS_REC | MS_PRIVATE)
    child = os.fork()
    if child == 0:
        os._exit(init(spec))
    _, code = os.waitpid(child, 0)
    status = os.waitstatus_to_exitcode(code)
    return 128 - status if status < 0 else status


if __name__ == "__main__":
    sys.stdout.flush()
    os._exit(main())
