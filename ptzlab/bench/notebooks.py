"""``python -m ptzlab bench notebooks``: each lesson's wall time at full budget, alone and beside a second copy.

A classroom runs the same notebook on many kernels at once, so the shared measurement runs two copies of a
notebook side by side. Every run is a fresh kernel of this Python
(:func:`ptzlab.course.notebook_html.execute_notebook`, the code path of ``python -m ptzlab notebooks --html``) in its
own process, with its own empty data cache (``PTZLAB_CACHE``), as on a student's first run; nothing in
``notebooks/`` is changed.

Records
-------
``notebooks/<name>/alone``
    Seconds of one run, the machine otherwise idle; no baseline.
``notebooks/<name>/cell <k>``
    Seconds of code cell ``k`` (its index in the notebook) in the alone run, for every cell of at least
    ``--cell-floor`` seconds (default 1), from the kernel's own timestamps; ``progress_bar`` says whether the
    cell showed a text progress bar (:func:`has_progress_bar` of its stdout / stderr, erased bars included),
    ``source`` is its first line, and ``note`` names a cell over :data:`SLOW_CELL_SECONDS` without a bar.
``notebooks/<name>/slow_cells_without_progress``
    How many cells ran over :data:`SLOW_CELL_SECONDS` (``--cell-limit``) without a progress bar; ``cells``
    lists them, ``note`` names them (the lessons aim for none: a student should see that a long cell works).
``notebooks/<name>/beside_itself``
    Seconds of the slower of two runs started together; baseline: the alone seconds; ``ratio`` = shared /
    alone (the lessons aim for at most 2).

Each run record also carries the one-minute load average before and after the run.

Extra options after the name: ``--only 02 03`` (name prefixes; default every notebook), ``--test-budget``
(``PTZLAB_TEST=1`` in the kernels: a quick check of the bench itself), ``--alone-only``, ``--cell-limit S``,
``--cell-floor S``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import textwrap

from ptzlab.base.runtime import machine_description
from ptzlab.base.threads import available_cpus
from ptzlab.course.notebook_html import notebook_paths

WORKER = textwrap.dedent("""
    import json, sys, time
    from ptzlab.bench.notebooks import cell_report
    from ptzlab.course.notebook_html import execute_notebook
    start = time.perf_counter()
    nb = execute_notebook(sys.argv[1], test_budget=sys.argv[2] == "test")
    print(json.dumps({"seconds": time.perf_counter() - start, "cells": cell_report(nb)}))
""")

#: A cell that runs longer than this (seconds) should show a progress bar.
SLOW_CELL_SECONDS = 10.0
#: What a text progress bar (tqdm's format, :mod:`ptzlab.base.progress`) leaves in a stream: ``40%|####  | 20/50``
#: with a known total, ``20step [00:03, 6.1step/s]`` without one.
PROGRESS_BAR = re.compile(
    r"\d+%\|[^|\n]*\|\s*[\d.]+[kMG]?/[\d.]+[kMG]?"
    r"|[\d.]+[kMG]?[^\W\d]* \[\d+:\d\d(?::\d\d)?, "
)


def _timestamp(text: str) -> float:
    from datetime import datetime

    return datetime.fromisoformat(str(text).replace("Z", "+00:00")).timestamp()


def cell_seconds(cell) -> float | None:
    """Seconds a code cell of an executed notebook ran, from the kernel's timestamps in its metadata
    (``execution``: ``iopub.execute_input`` to ``shell.execute_reply``, as nbclient records them); None when
    the cell was not run or carries no timing."""
    timing = cell.get("metadata", {}).get("execution", {})
    start, end = timing.get("iopub.execute_input"), timing.get("shell.execute_reply")
    if not start or not end:
        return None
    return max(0.0, _timestamp(end) - _timestamp(start))


def has_progress_bar(cell) -> bool:
    """Whether a code cell's stream outputs (stdout or stderr, as written: a bar erased at its end counts)
    hold a text progress bar (:data:`PROGRESS_BAR`)."""
    return any(
        output.get("output_type") == "stream" and PROGRESS_BAR.search(str(output.get("text", "")))
        for output in cell.get("outputs", [])
    )


def cell_report(nb) -> list[dict]:
    """One entry per code cell of an executed notebook: ``cell`` (its index), ``seconds`` (None: not run),
    ``progress_bar`` (bool) and ``source`` (its first non-blank line, at most 80 characters)."""
    report = []
    for index, cell in enumerate(nb.get("cells", [])):
        if cell.get("cell_type") != "code":
            continue
        source = cell.get("source", "")
        source = "".join(source) if isinstance(source, list) else str(source)
        first = next((line.strip() for line in source.splitlines() if line.strip()), "")
        report.append(
            {
                "cell": index,
                "seconds": cell_seconds(cell),
                "progress_bar": has_progress_bar(cell),
                "source": first[:80],
            }
        )
    return report


def slow_without_progress(report, limit: float = SLOW_CELL_SECONDS) -> list[dict]:
    """The entries of :func:`cell_report` that ran over ``limit`` seconds without a progress bar."""
    return [
        entry
        for entry in report
        if entry["seconds"] is not None and entry["seconds"] > limit and not entry["progress_bar"]
    ]


def cell_records(
    name: str, report, limit: float = SLOW_CELL_SECONDS, floor: float = 1.0
) -> list[dict]:
    """The per-cell records of one notebook's run (see the module docstring)."""
    records = []
    for entry in report:
        if entry["seconds"] is None or entry["seconds"] < floor:
            continue
        slow = entry["seconds"] > limit and not entry["progress_bar"]
        records.append(
            {
                "name": f"notebooks/{name}/cell {entry['cell']}",
                "value": entry["seconds"],
                "unit": "s",
                "baseline": None,
                "ratio": None,
                "progress_bar": entry["progress_bar"],
                "source": entry["source"],
                "note": (
                    f"over {limit:g} s without a progress bar: "
                    if slow
                    else "progress bar: "
                    if entry["progress_bar"]
                    else ""
                )
                + entry["source"],
            }
        )
    missing = slow_without_progress(report, limit)
    records.append(
        {
            "name": f"notebooks/{name}/slow_cells_without_progress",
            "value": len(missing),
            "unit": "cells",
            "baseline": None,
            "ratio": None,
            "limit": limit,
            "cells": [entry["cell"] for entry in missing],
            "note": ", ".join(
                f"cell {entry['cell']} ({entry['seconds']:.0f} s: {entry['source']})"
                for entry in missing
            )
            or f"every cell over {limit:g} s shows a progress bar",
        }
    )
    return records


def _load() -> float:
    """The one-minute load average (0.0 where the OS does not report one)."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return 0.0


def _run_together(path, copies: int, test_budget: bool) -> list[dict]:
    """``{'seconds', 'cells'}`` of ``copies`` runs of one notebook, started together, each with an empty cache
    (``cells``: :func:`cell_report`)."""
    with tempfile.TemporaryDirectory(prefix="ptzlab-bench-notebooks-") as scratch:
        procs = []
        for i in range(copies):
            env = dict(os.environ, PTZLAB_CACHE=os.path.join(scratch, f"cache{i}"))
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-c", WORKER, str(path), "test" if test_budget else "full"],
                    env=env,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                    text=True,
                )
            )
        seconds = []
        for proc in procs:
            stdout, stderr = proc.communicate()
            if proc.returncode != 0:
                tail = "\n".join(stderr.strip().splitlines()[-15:])
                raise RuntimeError(f"{path.name} failed (exit {proc.returncode}):\n{tail}")
            seconds.append(json.loads(stdout.strip().splitlines()[-1]))
    return seconds


def run(args):
    """Yield the records of this benchmark as they are measured (see module docstring)."""
    p = argparse.ArgumentParser(prog="python -m ptzlab bench notebooks")
    p.add_argument("--only", nargs="+", default=None, help="notebook name prefixes, e.g. 02 03")
    p.add_argument("--test-budget", action="store_true", help="PTZLAB_TEST=1 in the kernels")
    p.add_argument("--alone-only", action="store_true", help="skip the two-copies runs")
    p.add_argument(
        "--cell-limit",
        type=float,
        default=SLOW_CELL_SECONDS,
        help="seconds over which a cell should show a progress bar",
    )
    p.add_argument(
        "--cell-floor", type=float, default=1.0, help="report cells of at least these seconds"
    )
    extra = p.parse_args(getattr(args, "extra", []) or [])
    machine = machine_description()
    budget = "test" if extra.test_budget else "full"
    for path in notebook_paths(only=extra.only):
        load_before = _load()
        (run_alone,) = _run_together(path, 1, extra.test_budget)
        alone = run_alone["seconds"]
        yield {
            "name": f"notebooks/{path.stem}/alone",
            "value": alone,
            "unit": "s",
            "baseline": None,
            "ratio": None,
            "budget": budget,
            "load_before": load_before,
            "load_after": _load(),
            "threads": available_cpus(),
            "machine": machine,
        }
        yield from cell_records(path.stem, run_alone["cells"], extra.cell_limit, extra.cell_floor)
        if extra.alone_only:
            continue
        load_before = _load()
        shared = max(run["seconds"] for run in _run_together(path, 2, extra.test_budget))
        yield {
            "name": f"notebooks/{path.stem}/beside_itself",
            "value": shared,
            "unit": "s",
            "baseline": alone,
            "ratio": shared / alone,
            "budget": budget,
            "copies": 2,
            "load_before": load_before,
            "load_after": _load(),
            "threads": available_cpus(),
            "machine": machine,
        }
