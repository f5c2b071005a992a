"""``python -m ptzlab bench notebooks``: each lesson's wall time at full budget, alone and beside a second copy.

A classroom runs the same notebook on many kernels at once, so the shared measurement runs two copies of a
notebook side by side. Every run is a fresh kernel of this Python
(:func:`ptzlab.notebook_html.execute_notebook`, the code path of ``python -m ptzlab notebooks --html``) in its
own process, with its own empty data cache (``PTZLAB_CACHE``), as on a student's first run; nothing in
``notebooks/`` is changed.

Records
-------
``notebooks/<name>/alone``
    Seconds of one run, the machine otherwise idle; no baseline.
``notebooks/<name>/beside_itself``
    Seconds of the slower of two runs started together; baseline: the alone seconds; ``ratio`` = shared /
    alone (the lessons aim for at most 2).

Each record also carries the one-minute load average before and after the run.

Extra options after the name: ``--only 02 03`` (name prefixes; default every notebook), ``--test-budget``
(``PTZLAB_TEST=1`` in the kernels: a quick check of the bench itself), ``--alone-only``.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time

from ptzlab.notebook_html import notebook_paths
from ptzlab.runtime import machine_description
from ptzlab.threads import available_cpus

WORKER = textwrap.dedent("""
    import json, sys, time
    from ptzlab.notebook_html import execute_notebook
    start = time.perf_counter()
    execute_notebook(sys.argv[1], test_budget=sys.argv[2] == "test")
    print(json.dumps({"seconds": time.perf_counter() - start}))
""")


def _load() -> float:
    """The one-minute load average (0.0 where the OS does not report one)."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return 0.0


def _run_together(path, copies: int, test_budget: bool) -> list[float]:
    """Wall seconds of ``copies`` runs of one notebook, started together, each with an empty cache."""
    with tempfile.TemporaryDirectory(prefix="ptzlab-bench-notebooks-") as scratch:
        procs = []
        for i in range(copies):
            env = dict(os.environ, PTZLAB_CACHE=os.path.join(scratch, f"cache{i}"))
            procs.append(subprocess.Popen([sys.executable, "-c", WORKER, str(path), "test" if test_budget else "full"],
                                          env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        seconds = []
        for proc in procs:
            stdout, stderr = proc.communicate()
            if proc.returncode != 0:
                tail = "\n".join(stderr.strip().splitlines()[-15:])
                raise RuntimeError(f"{path.name} failed (exit {proc.returncode}):\n{tail}")
            seconds.append(json.loads(stdout.strip().splitlines()[-1])["seconds"])
    return seconds


def run(args):
    """Yield the records of this benchmark as they are measured (see module docstring)."""
    p = argparse.ArgumentParser(prog="python -m ptzlab bench notebooks")
    p.add_argument("--only", nargs="+", default=None, help="notebook name prefixes, e.g. 02 03")
    p.add_argument("--test-budget", action="store_true", help="PTZLAB_TEST=1 in the kernels")
    p.add_argument("--alone-only", action="store_true", help="skip the two-copies runs")
    extra = p.parse_args(getattr(args, "extra", []) or [])
    machine = machine_description()
    budget = "test" if extra.test_budget else "full"
    for path in notebook_paths(only=extra.only):
        load_before = _load()
        (alone,) = _run_together(path, 1, extra.test_budget)
        yield {"name": f"notebooks/{path.stem}/alone", "value": alone, "unit": "s", "baseline": None,
               "ratio": None, "budget": budget, "load_before": load_before, "load_after": _load(),
               "threads": available_cpus(), "machine": machine}
        if extra.alone_only:
            continue
        load_before = _load()
        shared = max(_run_together(path, 2, extra.test_budget))
        yield {"name": f"notebooks/{path.stem}/beside_itself", "value": shared, "unit": "s",
               "baseline": alone, "ratio": shared / alone, "budget": budget, "copies": 2,
               "load_before": load_before, "load_after": _load(), "threads": available_cpus(),
               "machine": machine}
