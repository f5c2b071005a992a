"""Each notebook's introduction states how long it runs, and the measured time backs it.

The introduction (the notebook's first markdown cell) must say "runs in under N seconds|minutes"; the
latest full-budget records of ``python -m ptzlab bench notebooks`` in ``assets/results/benchmarks.jsonl``
(``notebooks/<name>/alone`` and ``notebooks/<name>/beside_itself``) must both lie under that bound, and the
lesson must meet the course's limits (5 minutes alone, at most twice that beside a second copy). A test
at the bottom feeds the checker a wrong statement and requires a failure.
"""

import json
import re
from datetime import UTC, datetime, timedelta
from pathlib import Path

import nbformat
import pytest

from ptzlab.base.runtime import assets_dir

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
WORDS = {"a": 1, "one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "ten": 10}
STATED = re.compile(
    r"runs in under (\d+|a|one|two|three|four|five|ten)\s+(seconds?|minutes?)", re.I
)
LIMIT_ALONE_S = 300.0
LIMIT_SHARED_RATIO = 2.0


def stated_bound_seconds(text: str) -> float | None:
    """The bound of the first "runs in under N seconds|minutes" in ``text``, in seconds (None: none stated)."""
    m = STATED.search(" ".join(text.split()))
    if m is None:
        return None
    n = int(m.group(1)) if m.group(1).isdigit() else WORDS[m.group(1).lower()]
    return n * (60.0 if m.group(2).lower().startswith("minute") else 1.0)


def latest_full_budget_times(records, name: str) -> dict:
    """{'alone': s, 'beside_itself': s} from the last full-budget records of notebook ``name``."""
    out = {}
    for rec in records:
        for kind in ("alone", "beside_itself"):
            if rec.get("name") == f"notebooks/{name}/{kind}" and rec.get("budget") == "full":
                out[kind] = float(rec["value"])
    return out


def timing_errors(intro: str, times: dict) -> list[str]:
    """What is wrong between a notebook's stated time and its measured ``times`` (empty: nothing)."""
    bound = stated_bound_seconds(intro)
    if bound is None:
        return ["the introduction states no time ('runs in under N seconds|minutes')"]
    errors = [
        f"no full-budget '{k}' record in benchmarks.jsonl"
        for k in ("alone", "beside_itself")
        if k not in times
    ]
    errors += [
        f"{kind} took {s:.0f} s, over the stated {bound:.0f} s"
        for kind, s in times.items()
        if s > bound
    ]
    if times.get("alone", 0.0) > LIMIT_ALONE_S:
        errors.append(f"alone took {times['alone']:.0f} s, over the course's {LIMIT_ALONE_S:.0f} s")
    if "alone" in times and times.get("beside_itself", 0.0) > LIMIT_SHARED_RATIO * times["alone"]:
        errors.append(
            f"beside a second copy it took {times['beside_itself'] / times['alone']:.1f}x its time alone"
        )
    return errors


@pytest.fixture(scope="module")
def bench_records():
    lines = (assets_dir() / "results" / "benchmarks.jsonl").read_text().splitlines()
    return [json.loads(line) for line in lines if line.strip()]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_stated_time_is_backed_by_the_bench(path, bench_records):
    intro = next(
        c.source for c in nbformat.read(path, as_version=4).cells if c.cell_type == "markdown"
    )
    errors = timing_errors(intro, latest_full_budget_times(bench_records, path.stem))
    assert not errors, f"{path.name}: " + "; ".join(errors)


def test_a_wrong_stated_time_fails():
    times = {"alone": 81.0, "beside_itself": 106.0}
    assert timing_errors("The whole notebook runs in under 2 minutes on 2 cores.", times) == []
    assert timing_errors("It runs in under 90 seconds.", times) == [
        "beside_itself took 106 s, over the stated 90 s"
    ]
    assert timing_errors("It takes a while.", times)
    assert timing_errors("It runs in under ten minutes.", {"alone": 400.0, "beside_itself": 500.0})
    assert timing_errors("It runs in under ten minutes.", {"alone": 100.0, "beside_itself": 300.0})
    assert timing_errors("It runs in under ten minutes.", {"alone": 100.0})


def test_the_bench_times_a_notebook_alone_and_beside_a_copy(monkeypatch, tmp_path):
    """The bench's records and plumbing (fresh processes, one empty cache each, alone then two together),
    with a stand-in worker that reports fixed seconds: behaviour, not timing (no kernel, no load)."""
    import types

    from ptzlab.bench import notebooks as bench_notebooks

    seen = tmp_path / "seen"
    seen.mkdir()
    worker = (
        "import json, os, sys, uuid\n"
        f"open(os.path.join({str(seen)!r}, uuid.uuid4().hex), 'w').write(os.environ['PTZLAB_CACHE'] + '|' + sys.argv[2])\n"
        "print(json.dumps({'seconds': 2.0 if sys.argv[2] == 'test' else 9.0, 'cells': []}))\n"
    )
    monkeypatch.setattr(bench_notebooks, "WORKER", worker)
    args = types.SimpleNamespace(seconds=None, extra=["--only", "04", "--test-budget"])
    records = list(bench_notebooks.run(args))
    runs = [r for r in records if r["name"].endswith(("/alone", "/beside_itself"))]
    assert [r["name"] for r in runs] == [
        "notebooks/04_room_navigator/alone",
        "notebooks/04_room_navigator/beside_itself",
    ]
    (summary,) = [r for r in records if r["name"].endswith("/slow_cells_without_progress")]
    assert summary["value"] == len(summary["cells"]) == 0
    alone, shared = runs
    assert (
        alone["budget"] == shared["budget"] == "test"
        and alone["value"] == 2.0
        and shared["copies"] == 2
    )
    assert shared["baseline"] == alone["value"] and shared["ratio"] == pytest.approx(
        shared["value"] / alone["value"]
    )
    runs = [p.read_text().split("|") for p in seen.iterdir()]
    assert len(runs) == 3 and {budget for _, budget in runs} == {"test"}
    assert (
        len({cache for cache, _ in runs}) >= 2
    )  # the two copies started together have their own caches
    assert (
        latest_full_budget_times(records, "04_room_navigator") == {}
    )  # test-budget records never back a statement


START = datetime(2026, 1, 5, 10, 0, 0, 250_000, tzinfo=UTC)


def _executed(cells) -> nbformat.NotebookNode:
    """A notebook as nbclient leaves it: code cells with the kernel's timestamps and their stream outputs."""
    nb = nbformat.v4.new_notebook()
    for seconds, streams in cells:
        cell = nbformat.v4.new_code_cell("run_something()\n")
        end = START + timedelta(seconds=seconds)
        cell.metadata["execution"] = {
            "iopub.execute_input": START.isoformat().replace("+00:00", "Z"),
            "shell.execute_reply": end.isoformat().replace("+00:00", "Z"),
        }
        cell.outputs = [
            nbformat.v4.new_output("stream", name=name, text=text) for name, text in streams
        ]
        nb.cells.append(cell)
    nb.cells.insert(1, nbformat.v4.new_markdown_cell("prose"))
    return nb


def test_bench_names_slow_cells_without_a_progress_bar():
    from ptzlab.bench.notebooks import cell_records, cell_report, slow_without_progress

    erased = (
        "\rnavigate 60 episodes:  10%|#         | 5/50 [00:01<00:09, 5.0step/s]\r" + " " * 90 + "\r"
    )
    nb = _executed(
        [
            (12.0, [("stdout", erased), ("stdout", "success 0.42\n")]),  # a bar, erased at the end
            (
                15.5,
                [("stdout", "Overlap-IoU 81.0   non-overlap success 92.4\n")],
            ),  # long and silent
            (3.0, [("stdout", "done\n")]),  # short: no bar needed
            (
                70.0,
                [("stderr", "policy L=1: 100%|##########| 1.2k/1.2k [01:02<00:00, 19.3it/s]\n")],
            ),
            (
                11.0,
                [("stdout", "training at 40% of the budget | loss 0.3 / 0.5\n")],
            ),  # percent signs, no bar
        ]
    )
    nb.cells[-1].source = "# a long silent cell\nfit(model)\n"
    report = cell_report(nb)
    assert [e["cell"] for e in report] == [0, 2, 3, 4, 5]
    assert [round(e["seconds"], 3) for e in report] == [12.0, 15.5, 3.0, 70.0, 11.0]
    assert [e["progress_bar"] for e in report] == [True, False, False, True, False]
    assert [e["cell"] for e in slow_without_progress(report)] == [2, 5]
    assert [e["cell"] for e in slow_without_progress(report, limit=20)] == []
    records = cell_records("07_demo", report)
    summary = records[-1]
    assert (
        summary["name"] == "notebooks/07_demo/slow_cells_without_progress" and summary["value"] == 2
    )
    assert summary["cells"] == [2, 5] and "cell 5 (11 s: # a long silent cell)" in summary["note"]
    by_name = {r["name"]: r for r in records}
    assert by_name["notebooks/07_demo/cell 2"]["note"].startswith(
        "over 10 s without a progress bar"
    )
    assert by_name["notebooks/07_demo/cell 0"]["note"].startswith("progress bar")
    unrun = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("x")])
    assert (
        cell_report(unrun)[0]["seconds"] is None and slow_without_progress(cell_report(unrun)) == []
    )


def test_a_real_kernel_run_is_timed_per_cell_and_its_bars_are_seen(tmp_path, monkeypatch):
    """The timestamps nbclient records and the bar ptzlab.base.progress draws inside a kernel are what the bench reads."""
    import os

    from ptzlab.bench.notebooks import cell_report

    root = str(Path(__file__).resolve().parents[1])  # the kernel starts in tmp_path
    monkeypatch.setenv(
        "PYTHONPATH", os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))
    )
    from ptzlab.course.notebook_html import execute_notebook

    nb = nbformat.v4.new_notebook(
        cells=[
            nbformat.v4.new_code_cell("import time\ntime.sleep(1.5)"),
            nbformat.v4.new_code_cell(
                "from ptzlab.base.progress import progress_bar\nimport time\n"
                "for _ in progress_bar(range(3), desc='work', leave=False):\n    time.sleep(0.6)"
            ),
        ]
    )
    path = tmp_path / "timed.ipynb"
    nbformat.write(nb, path)
    sleep, bar = cell_report(execute_notebook(path, test_budget=True))
    assert 1.5 <= sleep["seconds"] < 60 and not sleep["progress_bar"]
    assert 1.8 <= bar["seconds"] < 60 and bar["progress_bar"]


def test_a_failing_notebook_run_names_the_notebook(monkeypatch):
    from ptzlab.bench import notebooks as bench_notebooks

    monkeypatch.setattr(bench_notebooks, "WORKER", "import sys; sys.exit('kernel died')")
    path = next(p for p in NOTEBOOKS if p.stem.startswith("04"))
    with pytest.raises(RuntimeError, match=r"04_room_navigator.ipynb failed \(exit 1\)"):
        bench_notebooks._run_together(path, 1, True)
