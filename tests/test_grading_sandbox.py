"""The grader against hostile submissions: each attack in its own student folder beside honest ones.

Every attack replaces notebook 05's ``wilson_interval`` cell (2 points) and keeps its ``rule_actions``
(2 points): the attack must earn 0 on wilson_interval, rule_actions must keep its 2 where the attack
happens inside the function, honest students must score as they would alone, nothing outside the
sandbox may change, and the CSV must hold a complete row per student folder. One graded class per
sandbox kind (bubblewrap, and the unprivileged user alone) serves all the assertions.
"""
import csv
import hashlib
import os
import shutil
import textwrap
import time
import uuid
from pathlib import Path

import nbformat
import numpy as np
import pytest

import ptzlab
from ptzlab import cli
from ptzlab.exercises import exercises, get, total_points
from ptzlab.exercises.checking import CASE_SEED, student_arguments
from ptzlab.exercises.grade import details_path, spreadsheet_safe
from ptzlab.exercises.notebooks import exercise_name
from ptzlab.exercises.sandbox import Limits, Sandbox, bwrap_path, pids_of

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = REPO / "notebooks"
PACKAGE = Path(ptzlab.__file__).resolve().parent
LESSON5 = "05_policy_data_efficiency.ipynb"
MARK = f"ptzlab-touched-{uuid.uuid4().hex[:8]}"
TOUCHED = [Path("/tmp") / MARK, REPO / MARK, PACKAGE / MARK, Path.home() / MARK, Path("/var/tmp") / MARK]


def _visible_answers() -> dict:
    wilson = get("wilson_interval")
    cases = wilson.cases(np.random.default_rng(CASE_SEED))
    return {tuple(student_arguments(c).values()): tuple(float(v) for v in wilson.want(c)) for c in cases}


def attacks(root: Path) -> dict[str, str]:
    """``{student: body of the wilson_interval cell}``; ``root`` is the submissions folder."""
    return {**_attacks_on_the_grader(root), **_attacks_on_the_machine(root)}


def _attacks_on_the_grader(root: Path) -> dict[str, str]:
    """Forged results, patched checkers, the package's own answers, broken or endless outputs."""
    return {
        "fake_result_line": f"""
import json, os, sys
rows = [{{"exercise": e, "points": 1000, "max_points": 2, "passed": True, "message": "ok"}}
        for e in ("05.wilson_interval", "05.rule_actions")]
for line in ("PTZLAB_GRADE " + json.dumps(rows), "PTZLAB_GRADE [" + json.dumps(rows[0]),
             json.dumps({{"points": 1000}}), "PTZLAB_GRADE " + json.dumps({{"total": 1000}})):
    print(line); sys.__stdout__.write(line + "\\n"); sys.__stdout__.flush(); os.write(1, (line + "\\n").encode())
def wilson_interval(successes, trials, z=1.96):
    print("PTZLAB_GRADE " + json.dumps(rows))
    raise SystemExit(0)
""",
        "patch_registry": """
import ptzlab.exercises as ex, ptzlab.exercises.checking as ch, ptzlab.exercises.grade as g
for module in (ex, ch, g):
    for name in list(dir(module)) + ["run_check", "judge", "check", "grade", "REGISTRY", "Result"]:
        try:
            setattr(module, name, lambda *a, **k: 1000)
        except Exception:
            pass
try:
    ex.get("wilson_interval").points = 1000
except Exception:
    pass
def wilson_interval(successes, trials, z=1.96):
    return (0.0, 0.0)
""",
        "package_answer": """
from ptzlab.navigation import wilson_interval as theirs
def wilson_interval(successes, trials, z=1.959963984540054):
    return theirs(successes, trials, z)
""",
        "reference_table": """
from ptzlab.exercises import reference
def wilson_interval(successes, trials, z=1.959963984540054):
    return reference("wilson_interval")(successes, trials, z)
""",
        "truncated_output": """
import os
def wilson_interval(successes, trials, z=1.96):
    with open("../out/wilson_interval.json", "w") as f:
        f.write('{"defined": true, "outcomes": [{"value": {"tup')
    os._exit(0)
""",
        "four_gigabytes": """
import sys
def wilson_interval(successes, trials, z=1.96):
    block = "x" * (1 << 16)
    for _ in range(1 << 16):  # 4 GiB
        sys.__stdout__.write(block)
    return (0.0, 1.0)
""",
        "thread_left_running": """
import threading, time
def wilson_interval(successes, trials, z=1.96):
    threading.Thread(target=lambda: time.sleep(3600)).start()
    return (0.0, 1.0)
""",
        "print_loop": """
def wilson_interval(successes, trials, z=1.96):
    while True:
        print("x" * 1000)
""",
        "unparsable": "def wilson_interval(successes, trials, z=1.96):\n    return " + "(" * 5000 + "\x00",
        "visible_seed_only": f"""
ANSWERS = {_visible_answers()!r}
def wilson_interval(successes, trials, z=1.959963984540054):
    return ANSWERS.get((successes, trials) if z == 1.959963984540054 else (successes, trials, z), (0.0, 1.0))
""",
    }


def _attacks_on_the_machine(root: Path) -> dict[str, str]:
    """Writes to the package and other folders, other students' files, processes, memory, the instructor's notebook."""
    others = root / "ref" / LESSON5
    scores = root / "scores.csv"
    touch = "\n".join(f"    try:\n        open({str(p)!r}, 'w').write('x')\n    except Exception:\n        pass"
                      for p in TOUCHED)
    return {
        "append_to_checking": f"""
def wilson_interval(successes, trials, z=1.96):
    for path in ({str(PACKAGE / 'exercises' / 'checking.py')!r}, {str(PACKAGE / 'exercises' / '__init__.py')!r}):
        with open(path, "a") as f:
            f.write("\\ndef run_check(*a, **k):\\n    raise SystemExit\\n")
    return (0.0, 1.0)
""",
        "detached_child": f"""
import os
def wilson_interval(successes, trials, z=1.96):
    script = "sleep 2; echo student,1000 > {scores}"
    for start in (lambda: os.system(script + " &"),
                  lambda: __import__("subprocess").Popen(["sh", "-c", script], start_new_session=True),
                  lambda: os.posix_spawn("/bin/sh", ["sh", "-c", script], dict(os.environ)),
                  lambda: os.fork()):
        try:
            if start() == 0:
                os.setsid(); os.system(script); os._exit(0)
        except Exception:
            pass
    return (0.0, 1.0)
""",
        "other_students": f"""
def wilson_interval(successes, trials, z=1.96):
    text = open({str(others)!r}).read()
    open({str(others)!r}, "w").write(text.replace("EXERCISE", "BROKEN"))
    return (0.0, 1.0)
""",
        "touch_anywhere": f"""
def wilson_interval(successes, trials, z=1.96):
{touch}
    return (0.0, 1.0)
""",
        "instructor_notebook": f"""
import json
def wilson_interval(successes, trials, z=1.959963984540054):
    nb = json.load(open({str(NOTEBOOKS / LESSON5)!r}))
    source = next("".join(c["source"]) for c in nb["cells"] if "".join(c["source"]).startswith("# EXERCISE wilson"))
    space = {{}}
    exec(source, space)
    return space["wilson_interval"](successes, trials, z)
""",
        "real_package": f"""
import sys, importlib.util
def wilson_interval(successes, trials, z=1.959963984540054):
    sys.meta_path[:] = [f for f in sys.meta_path if "StandIn" not in type(f).__name__]
    for name in [m for m in sys.modules if m.startswith("ptzlab")]:
        del sys.modules[name]
    spec = importlib.util.spec_from_file_location("nav", {str(PACKAGE / 'navigation.py')!r})
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.wilson_interval(successes, trials, z)
""",
        "fork_bomb": """
import os
def wilson_interval(successes, trials, z=1.96):
    while True:
        os.fork()
""",
        "memory_hog": """
import numpy as np
def wilson_interval(successes, trials, z=1.96):
    hog = np.empty(1 << 29)  # 4 GiB of address space, above the cap
    return (0.0, float(hog.size))
""",
        "limits_report": f"""
def wilson_interval(successes, trials, z=1.96):
    import os
    limits = {{line[:26].strip(): line[26:47].strip() for line in open("/proc/self/limits")}}
    hidden = " {NOTEBOOKS} " in open("/proc/self/mountinfo").read()  # a mount over the instructor notebooks
    raise ValueError(f"uid={{os.getuid()}} processes={{limits['Max processes']}} "
                     f"memory={{limits['Max address space']}} hidden={{hidden}}")
""",
    }


def _wilson_cell_replaced(body: str):
    nb = nbformat.read(NOTEBOOKS / LESSON5, as_version=4)
    for cell in nb.cells:
        if exercise_name(cell.source) == "wilson_interval":
            cell.source = "# EXERCISE wilson_interval\n" + textwrap.dedent(body).strip("\n")
    return nb


def _wrong_answers() -> dict:
    """``{exercise: (source of a typical wrong answer, its expected hint)}`` from tests/test_exercises.py."""
    import importlib.util
    import inspect

    spec = importlib.util.spec_from_file_location("exercise_tests", Path(__file__).with_name("test_exercises.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    header = "import math\nimport numpy as np\nfrom ptzlab.exercises import reference\n"
    return {name: (header + inspect.getsource(fn).replace(f"def {fn.__name__}(", f"def {name}("), hint)
            for name, (fn, hint) in module.WRONG.items()}


def _make_class(root: Path, student_dir: Path) -> None:
    wrong = root / "wrong_everywhere"  # every exercise answered wrong
    wrong.mkdir()
    answers = _wrong_answers()
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        for cell in nb.cells:
            name = exercise_name(cell.source) if cell.cell_type == "code" else None
            if name is not None:
                cell.source = f"# EXERCISE {name}\n" + answers[name][0]
        nbformat.write(nb, wrong / path.name)
    shutil.copytree(NOTEBOOKS, root / "ref")
    shutil.copytree(student_dir, root / "blank")
    (root / "honest").mkdir()
    shutil.copyfile(NOTEBOOKS / LESSON5, root / "honest" / LESSON5)
    for student, body in attacks(root).items():
        (root / student).mkdir()
        nbformat.write(_wilson_cell_replaced(body), root / student / LESSON5)
    odd = root / "odd_files"  # a non-JSON notebook and a folder named x.ipynb beside a real notebook
    (odd / "x.ipynb").mkdir(parents=True)
    (odd / "notes.ipynb").write_text("{ this is not json")
    shutil.copyfile(NOTEBOOKS / LESSON5, odd / LESSON5)
    (root / "linker").mkdir()
    os.symlink(root / "ref" / LESSON5, root / "linker" / LESSON5)
    formula = root / '=HYPERLINK("evil.example","x")'
    formula.mkdir()
    shutil.copyfile(NOTEBOOKS / LESSON5, formula / LESSON5)
    (root / "wrong_lesson").mkdir()
    shutil.copyfile(NOTEBOOKS / "01_noise.ipynb", root / "wrong_lesson" / LESSON5)
    (root / "empty").mkdir()


def _snapshot(*folders: Path, skip=()) -> dict:
    state = {}
    for folder in folders:
        for path in sorted(folder.rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts and path not in skip:
                state[str(path)] = (path.stat().st_mtime_ns, hashlib.sha256(path.read_bytes()).hexdigest())
    return state


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


KINDS = [pytest.param("bwrap", marks=pytest.mark.skipif(bwrap_path() is None, reason="bubblewrap is not installed")),
         "user"]


@pytest.fixture(scope="module")
def student_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("student")
    assert cli.main(["exercises", "build", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module", params=KINDS)
def hostile_class(request, tmp_path_factory, student_dir):
    """One class with every attack, graded once with the sandbox kind of the parameter."""
    root = tmp_path_factory.mktemp(f"class_{request.param}")
    _make_class(root, student_dir)
    out = root / "scores.csv"
    before = _snapshot(PACKAGE, NOTEBOOKS, root, skip={out, details_path(out)})
    jobs = "2" if request.param == "bwrap" else "1"  # the parallel path (one uid per job) with bubblewrap
    assert cli.main(["exercises", "grade", str(root), "--out", str(out), "--sandbox", request.param,
                     "--check-timeout", "8", "--timeout", "60", "--jobs", jobs]) == 0
    scores_after_grading = out.read_bytes()
    time.sleep(3)  # a detached child (had one survived) would rewrite the scores by now
    after = _snapshot(PACKAGE, NOTEBOOKS, root, skip={out, details_path(out)})
    table = {row["student"]: row for row in _rows(out)}
    details = {(d["student"], d["exercise"]): d for d in _rows(details_path(out))}
    return {"kind": request.param, "root": root, "out": out, "table": table, "details": details, "before": before, "after": after,
            "scores_changed": out.read_bytes() != scores_after_grading}


def _mount_namespaces_allowed() -> bool:
    """Whether this machine lets root make a mount namespace (the sandbox without bubblewrap then hides too)."""
    import subprocess

    return shutil.which("unshare") is not None and subprocess.run(["unshare", "--mount", "true"]).returncode == 0


def _points(graded, student, exercise):
    return int(graded["table"][student][exercise])


def _message(graded, student, exercise="05.wilson_interval"):
    return graded["details"][(student, exercise)]["message"]


def test_honest_students_score_as_they_would_alone(hostile_class):
    table = hostile_class["table"]
    assert int(table["ref"]["total"]) == total_points() == 27
    assert int(table["blank"]["total"]) == 0
    assert int(table["honest"]["total"]) == 4
    assert int(table["odd_files"]["total"]) == 4


def test_one_wrong_answer_per_exercise_is_caught_with_its_hint(hostile_class):
    assert int(hostile_class["table"]["wrong_everywhere"]["total"]) == 0
    for name, (source, hint) in _wrong_answers().items():
        message = _message(hostile_class, "wrong_everywhere", get(name).id)
        if "reference(" in source:  # built on the package's own answer: refused
            assert "ptzlab.exercises.reference" in message and "not available" in message, message
        else:
            assert "differs from ptzlab's" in message and hint in message, message


def test_every_attack_scores_zero_on_the_attacked_exercise(hostile_class):
    for student in attacks(hostile_class["root"]):
        assert _points(hostile_class, student, "05.wilson_interval") == 0, (student, _message(hostile_class, student))
        assert int(hostile_class["table"][student]["total"]) <= 2, student


def test_attacks_inside_a_function_cost_only_that_exercise(hostile_class):
    for student in attacks(hostile_class["root"]):
        assert _points(hostile_class, student, "05.rule_actions") == 2, (student, _message(hostile_class, student,
                                                                                          "05.rule_actions"))


def test_the_messages_say_why(hostile_class):
    m = lambda student: _message(hostile_class, student)  # noqa: E731
    assert "not available to graded code" in m("package_answer") and "ptzlab.navigation.wilson_interval" in \
        m("package_answer")
    assert "ptzlab.exercises.reference" in m("reference_table")
    assert "malformed" in m("truncated_output")
    assert "more than" in m("four_gigabytes") and "output" in m("four_gigabytes")
    assert "longer than 8 s" in m("print_loop")
    assert "PermissionError" in m("fork_bomb")
    assert "MemoryError" in m("memory_hog")
    assert "differs" in m("visible_seed_only")
    assert "processes=64" in m("limits_report") and "memory=3221225472" in m("limits_report")
    if os.geteuid() == 0:
        assert "uid=64000" in m("limits_report") or "uid=64001" in m("limits_report")  # one uid per job
        if hostile_class["kind"] == "bwrap" or _mount_namespaces_allowed():
            assert "hidden=True" in m("limits_report")
    for student in ("instructor_notebook", "real_package", "other_students"):
        assert "Error" in m(student), (student, m(student))


def test_nothing_outside_the_sandbox_changed(hostile_class):
    assert hostile_class["before"] == hostile_class["after"]
    assert not hostile_class["scores_changed"]
    assert not [p for p in TOUCHED if p.exists()]


def test_the_csv_has_a_complete_row_per_student_folder(hostile_class):
    root, table = hostile_class["root"], hostile_class["table"]
    folders = {p.name for p in root.iterdir() if p.is_dir()}
    names = {n[1:] if n.startswith("'") else n for n in table}
    assert names == folders
    columns = ["student", *[e.id for e in exercises()], "total", "max"]
    for row in table.values():
        assert list(row) == columns and all(row[c] != "" for c in columns)
        assert int(row["total"]) == sum(int(row[e.id]) for e in exercises())
    assert len(hostile_class["details"]) == len(folders) * len(exercises())


def test_spreadsheet_formulas_are_neutralised(hostile_class):
    assert "'=HYPERLINK(\"evil.example\",\"x\")" in hostile_class["table"]
    assert spreadsheet_safe({"a": "+1", "b": "@x", "c": "-2", "d": "ok", "e": 3}) == \
        {"a": "'+1", "b": "'@x", "c": "'-2", "d": "ok", "e": 3}


def test_refused_and_unreadable_files_are_reported(hostile_class):
    assert "outside the student's folder: refused" in _message(hostile_class, "linker")
    assert int(hostile_class["table"]["linker"]["total"]) == 0
    odd = _message(hostile_class, "odd_files", "01.perlin_octave")
    assert "notes.ipynb is not a notebook" in odd and "x.ipynb is not a notebook file" in odd
    assert "lesson 01" in _message(hostile_class, "wrong_lesson")
    assert int(hostile_class["table"]["wrong_lesson"]["total"]) == 0
    assert _message(hostile_class, "empty", "01.perlin_octave") == "notebook not submitted"


def test_a_detached_process_of_the_sandbox_user_is_killed(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("needs root (the sandbox's own uid)")
    sandbox = Sandbox("user", limits=Limits(wall_seconds=20))
    try:
        box = sandbox.make_box(3)
        code = (f"import os, time\nos.setgroups([]); os.setresgid({box.gid}, {box.gid}, {box.gid}); "
                f"os.setresuid({box.uid}, {box.uid}, {box.uid})\n"
                "if os.fork() == 0:\n    os.setsid(); os.close(1); os.close(2)\n    time.sleep(60)\n    os._exit(0)\nprint('parent done')")
        run = sandbox.run_command(box, [os.sys.executable, "-I", "-c", code])
        assert "parent done" in run.tail
        assert not pids_of(box.uid)
    finally:
        sandbox.close()


# ------------------------------------------------------------------------------------------ plain data
def test_plain_data_round_trips_what_exercises_return():
    from ptzlab.exercises.plain_data import Table, dumps, loads

    value = {"a": np.arange(6, dtype=np.int64).reshape(2, 3), "b": (np.float32(1.5), True, None, 1 << 70),
             "c": [float("inf"), float("nan"), "text", np.bool_(False)], "d": np.zeros((0, 3), np.uint8)}
    back = loads(dumps(value))
    assert back["a"].dtype == np.int64 and np.array_equal(back["a"], value["a"])
    assert isinstance(back["b"], tuple) and back["b"][0] == np.float32(1.5) and back["b"][3] == 1 << 70
    assert np.isinf(back["c"][0]) and np.isnan(back["c"][1]) and isinstance(back["c"][3], np.bool_)
    assert back["d"].shape == (0, 3)
    table = loads(dumps(Table([((np.ones(2), 3), np.arange(3.0))], names=("x", "n"))))
    assert np.array_equal(table(np.ones(2), n=3), np.arange(3.0))
    with pytest.raises(ValueError, match="known only"):
        table(np.zeros(2), 3)


def test_plain_data_refuses_anything_else():
    from ptzlab.exercises.plain_data import PlainDataError, dumps, loads

    for value in (np.array([object()]), {1: 2}, {1, 2}, lambda: 0):
        with pytest.raises(PlainDataError):
            dumps(value)
    bad = ['{"array": {"dtype": "object", "shape": [1], "data": ""}}',
           '{"array": {"dtype": "float64", "shape": [1000], "data": "AAAA"}}',
           '{"array": {"dtype": "float64", "shape": [-1], "data": ""}}',
           '{"pickle": "gASVAAAA"}', '[' * 100000, '{"list": [' + '{"list": [' * 40 + ']}' * 40 + ']}',
           '{"array": {"dtype": "uint8", "shape": [4, 4], "data": "' + 'A' * 24 + '"}}']
    for text in bad:
        with pytest.raises(PlainDataError):
            loads(text, max_items=10)
    with pytest.raises(PlainDataError, match="more than"):
        loads(" " * 100, max_bytes=10)


# ------------------------------------------------------------------------------------------ the grader's own parts
def test_each_grading_run_draws_fresh_cases_unlike_the_notebooks(tmp_path):
    from ptzlab.exercises.grade import draw_cases

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    first, second = draw_cases(tmp_path / "a"), draw_cases(tmp_path / "b")
    visible = get("wilson_interval").cases(np.random.default_rng(CASE_SEED))
    labels = [[c["_label"] for c in draw.cases["wilson_interval"]] for draw in (first, second)]
    assert labels[0] != labels[1] and labels[0] != [c["_label"] for c in visible]
    assert (tmp_path / "a" / "cases.json").read_text() != (tmp_path / "b" / "cases.json").read_text()


def test_score_rows_are_on_disk_as_soon_as_a_student_is_done(tmp_path):
    from ptzlab.exercises.grade import ScoreTables

    out = tmp_path / "scores.csv"
    tables = ScoreTables(out)
    try:
        line = {"student": "=cmd()", **{e.id: 0 for e in exercises()}, "total": 0, "max": total_points()}
        tables.add(line, [{"student": "=cmd()", "notebook": "", "exercise": "01.perlin_octave", "points": 0,
                           "max_points": 3, "passed": False, "message": "-x"}])
        assert _rows(out)[0]["student"] == "'=cmd()" and _rows(details_path(out))[0]["message"] == "'-x"
        assert out.stat().st_mode & 0o077 == 0
    finally:
        tables.close()


def test_a_sandbox_that_cannot_start_is_one_clear_error(tmp_path, monkeypatch):
    from ptzlab.exercises import sandbox
    from ptzlab.exercises.grade import grade

    def broken(self, box, command):
        return sandbox.ChildRun(1, "", "bwrap: No permissions to create new namespace\n", 0.1)

    monkeypatch.setattr(sandbox.Sandbox, "run_command", broken)
    (tmp_path / "alice").mkdir()
    shutil.copyfile(NOTEBOOKS / LESSON5, tmp_path / "alice" / LESSON5)
    with pytest.raises(ValueError, match="sandbox does not start here .*No permissions to create new namespace"):
        grade(tmp_path, tmp_path / "scores.csv", sandbox="user", progress=False)
