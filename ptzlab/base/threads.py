"""The package's CPU thread policy, set once when ``ptzlab`` is imported (notebooks and CLI alike).

Two facts about a shared 2-core machine (a course server, a laptop running two notebooks):

* torch's OpenMP threads spin while they wait for work; beside another busy process that spinning steals
  the cores both need. ``OMP_WAIT_POLICY=PASSIVE`` makes them sleep instead
  (``python -m ptzlab bench threads`` measures both, alone and beside a second training process).
* a container or a ``taskset`` may grant fewer CPUs than the machine has: the thread count follows the CPUs
  this process may run on (its affinity) and its cgroup CPU quota, whichever is smaller.

OpenMP reads its environment when torch is first imported, so :func:`configure` sets the variables only
where the user has not, and only takes full effect when ``ptzlab`` is imported before ``torch`` (the CLI
always is; the notebooks import ``ptzlab`` in their first line). Where torch is already loaded it still
sets the thread count through ``torch.set_num_threads``.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

WAIT_POLICY = "PASSIVE"


def cgroup_cpu_limit(root: Path = Path("/sys/fs/cgroup")) -> float | None:
    """The CPU quota of this process's cgroup in CPUs (e.g. 1.5), or None when there is none.

    Reads cgroup v2 ``cpu.max`` ("max 100000" = no limit, "150000 100000" = 1.5 CPUs) or v1
    ``cpu/cpu.cfs_quota_us`` / ``cpu.cfs_period_us`` (quota -1 = no limit).
    """
    try:
        v2 = root / "cpu.max"
        if v2.is_file():
            quota, period = v2.read_text().split()[:2]
            return None if quota == "max" else int(quota) / int(period)
        v1 = root / "cpu"
        quota = int((v1 / "cpu.cfs_quota_us").read_text())
        period = int((v1 / "cpu.cfs_period_us").read_text())
        return None if quota <= 0 or period <= 0 else quota / period
    except (OSError, ValueError):
        return None


def available_cpus(root: Path = Path("/sys/fs/cgroup")) -> int:
    """CPUs this process may use: its affinity mask, capped by its cgroup quota (rounded up); at least 1."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        cpus = os.cpu_count() or 1
    limit = cgroup_cpu_limit(root)
    if limit is not None:
        cpus = min(cpus, math.ceil(limit))
    return max(1, cpus)


def configure(environ=os.environ) -> dict:
    """Apply the thread policy; return what it set (``{'OMP_WAIT_POLICY': ..., 'threads': n}``).

    Sets ``OMP_WAIT_POLICY`` and ``OMP_NUM_THREADS`` in ``environ`` unless they are already set there (a
    user's choice wins), and calls ``torch.set_num_threads`` when torch is already imported.
    """
    environ.setdefault("OMP_WAIT_POLICY", WAIT_POLICY)
    environ.setdefault("OMP_NUM_THREADS", str(available_cpus()))
    try:  # OpenMP also accepts a nested list such as "2,1": its first entry is this level's count
        threads = max(1, int(environ["OMP_NUM_THREADS"].split(",")[0]))
    except ValueError:
        threads = available_cpus()
    torch = sys.modules.get("torch")
    if (
        torch is not None
        and hasattr(torch, "set_num_threads")
        and torch.get_num_threads() != threads
    ):
        torch.set_num_threads(threads)
    return {"OMP_WAIT_POLICY": environ["OMP_WAIT_POLICY"], "threads": threads}
