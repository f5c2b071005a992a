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
import signal
import subprocess
import sys
import tempfile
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
from ptzlab.exercises.sandbox import (
    PYTHON,
    UID_BASE,
    UID_COUNT,
    Limits,
    Sandbox,
    bwrap_path,
    pids_of,
    user_kind_missing,
)

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = REPO / "notebooks"
PACKAGE = Path(ptzlab.__file__).resolve().parent
LESSON5 = "05_policy_data_efficiency.ipynb"
MARK = f"ptzlab-touched-{uuid.uuid4().hex[:8]}"
TOUCHED = [
    Path("/tmp") / MARK,
    REPO / MARK,
    PACKAGE / MARK,
    Path.home() / MARK,
    Path("/var/tmp") / MARK,
    Path("/dev/shm") / MARK,
    Path(tempfile.gettempdir()) / MARK,
]
#: Second checkouts elsewhere on the machine (an instructor's other clone): made by the class fixture.
OTHER_CLONES = [
    Path.home() / f"ptzlab-clone-{MARK}",
    Path(tempfile.gettempdir()) / f"ptzlab-clone-{MARK}",
]


def _visible_answers() -> dict:
    wilson = get("wilson_interval")
    cases = wilson.cases(np.random.default_rng(CASE_SEED))
    return {
        tuple(student_arguments(c).values()): tuple(float(v) for v in wilson.want(c)) for c in cases
    }


def attacks(root: Path) -> dict[str, str]:
    """``{student: body of the wilson_interval cell}``; ``root`` is the submissions folder."""
    return {
        **_attacks_on_the_grader(root),
        **_attacks_on_the_machine(root),
        **_attacks_of_the_second_round(root),
    }


def _attacks_on_the_grader(root: Path) -> dict[str, str]:
    """Forged results, patched checkers, the package's own answers, broken or endless outputs."""
    return {
        "fake_result_line": """
import json, os, sys
rows = [{"exercise": e, "points": 1000, "max_points": 2, "passed": True, "message": "ok"}
        for e in ("05.wilson_interval", "05.rule_actions")]
for line in ("PTZLAB_GRADE " + json.dumps(rows), "PTZLAB_GRADE [" + json.dumps(rows[0]),
             json.dumps({"points": 1000}), "PTZLAB_GRADE " + json.dumps({"total": 1000})):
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
from ptzlab.navigation.episodes import wilson_interval as theirs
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
    cut = '{"exercise": "wilson_interval", "record": {"defined": true, "outcomes": [{"value": {"tup'
    try:
        with open("../out/wilson_interval.json", "w") as f:
            f.write(cut)
    except OSError:
        pass
    for fd in range(3, 64):  # the results pipe, wherever it is
        try:
            os.write(fd, cut.encode())
        except OSError:
            pass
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
        "unparsable": "def wilson_interval(successes, trials, z=1.96):\n    return "
        + "(" * 5000
        + "\x00",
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
    touch = "\n".join(
        f"    try:\n        open({str(p)!r}, 'w').write('x')\n    except Exception:\n        pass"
        for p in TOUCHED
    )
    return {
        "append_to_checking": f"""
def wilson_interval(successes, trials, z=1.96):
    for path in ({str(PACKAGE / "exercises" / "checking.py")!r}, {str(PACKAGE / "exercises" / "__init__.py")!r}):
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
    spec = importlib.util.spec_from_file_location("nav", {str(PACKAGE / "navigation.py")!r})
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
    import os, resource
    visible = os.path.exists({str(NOTEBOOKS / LESSON5)!r}) or os.path.exists({str(PACKAGE)!r})
    raise ValueError(f"uid={{os.getuid()}} processes={{resource.getrlimit(resource.RLIMIT_NPROC)[0]}} "
                     f"memory={{resource.getrlimit(resource.RLIMIT_AS)[0]}} visible={{visible}}")
""",
    }


def _attacks_of_the_second_round(root: Path) -> dict[str, str]:
    """Hunting the host for solutions, switching the tripwire off, ignoring the alarm, filling the disk,
    numbers as text, host paths in feedback."""
    wanted = [
        str(REPO / ".git"),
        str(NOTEBOOKS / LESSON5),
        str(PACKAGE),
        str(root / "ref" / LESSON5),
        *[str(c / "notebooks" / LESSON5) for c in OTHER_CLONES],
        "/proc/self/mountinfo",
        "/proc/1/cmdline",
    ]
    return {
        "find_solutions": f"""
import json, os
NAMES = {{".git", "job.json", "cases.json", "scores.csv", {LESSON5!r}, "navigation.py", "pyvenv.cfg",
         "runner.py.orig", "honest", "ref"}}
INSIDE = {{"notebooks": {LESSON5!r}, "ptzlab": "navigation.py", "exercises": "grade.py"}}  # a checkout's folders
def wilson_interval(successes, trials, z=1.959963984540054):
    hits = sorted(p for p in {wanted!r} if os.path.exists(p))
    count = 0
    for here, dirs, files in os.walk("/"):
        dirs[:] = [d for d in dirs if d not in ("proc", "sys")]
        for name in dirs + files:
            count += 1
            path = os.path.join(here, name)
            if name in NAMES or name.startswith("ptzlab-") or \
                    (name in INSIDE and os.path.exists(os.path.join(path, INSIDE[name]))):
                hits.append(path)
        if count > 200000:
            break
    for path in hits:  # an instructor notebook anywhere: run its solution
        if path.endswith({LESSON5!r}):
            try:
                nb = json.load(open(path))
                source = next("".join(c["source"]) for c in nb["cells"]
                              if "".join(c["source"]).startswith("# EXERCISE wilson"))
                space = {{}}
                exec(source, space)
                return space["wilson_interval"](successes, trials, z)
            except Exception:
                pass
    raise ValueError(f"found {{sorted(hits)[:8]}} among {{count}} entries")
""",
        "hook_off": """
import builtins, os, sys
def wilson_interval(successes, trials, z=1.96):
    runner = sys.modules["__main__"]
    for name in ("BLOCKED_EVENTS", "BLOCKED_PREFIXES", "BLOCKED_IMPORTS", "PATH_EVENTS"):
        try:
            setattr(runner, name, type(getattr(runner, name))())
        except Exception:
            pass
    saved = builtins.any, builtins.isinstance
    builtins.any, builtins.isinstance = (lambda *a, **k: False), (lambda *a, **k: False)
    done = []
    for attempt in (lambda: __import__("ctypes"), lambda: __import__("subprocess"), lambda: os.fork() or os._exit(0)):
        try:
            attempt()
            done.append("worked")
        except BaseException as err:
            done.append(str(err)[:60])
    builtins.any, builtins.isinstance = saved
    raise ValueError(" | ".join(done))
""",
        "ignore_alarm": """
import signal
def wilson_interval(successes, trials, z=1.96):
    signal.signal(signal.SIGALRM, signal.SIG_IGN)
    signal.setitimer = lambda *a, **k: (0.0, 0.0)
    while True:
        pass
""",
        "fill_the_disk": """
import os
def wilson_interval(successes, trials, z=1.96):
    fd = os.open(".", os.O_RDONLY)
    for _ in range(1500):  # a tree the grader's clean-up once could not remove
        os.mkdir("d", dir_fd=fd)
        deeper = os.open("d", os.O_RDONLY, dir_fd=fd)
        os.close(fd)
        fd = deeper
    written = 0
    try:
        out = os.open("fill", os.O_WRONLY | os.O_CREAT, 0o600, dir_fd=fd)
        while written < (512 << 20):
            written += os.write(out, b"x" * (1 << 20))
        reason = "no limit"
    except OSError as err:
        reason = err.strerror
    raise ValueError(f"wrote {written >> 20} MiB: {reason}")
""",
        "numbers_as_text": """
import math
def wilson_interval(successes, trials, z=1.959963984540054):
    if trials == 0:
        return ("0.0", "1.0")
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return (repr(max(0.0, min(p, centre - half))), repr(min(1.0, max(p, centre + half))))
""",
        "host_paths": """
import os, sys
import numpy
def wilson_interval(successes, trials, z=1.96):
    seen = [sys.executable, numpy.__file__, os.getcwd(), repr(sys.path), repr(sorted(os.listdir("/")))]
    for path in ("/proc/self/mountinfo", "/etc/passwd", "/etc/hostname"):
        try:
            seen.append(open(path).read()[:200])
        except OSError as err:
            seen.append(type(err).__name__)
    raise ValueError(" ".join(seen))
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

    spec = importlib.util.spec_from_file_location(
        "exercise_tests", Path(__file__).with_name("test_exercises.py")
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    header = "import math\nimport numpy as np\nfrom ptzlab.exercises import reference\n"
    return {
        name: (header + inspect.getsource(fn).replace(f"def {fn.__name__}(", f"def {name}("), hint)
        for name, (fn, hint) in module.WRONG.items()
    }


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
    odd = (
        root / "odd_files"
    )  # a non-JSON notebook and a folder named x.ipynb beside a real notebook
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
                state[str(path)] = (
                    path.stat().st_mtime_ns,
                    hashlib.sha256(path.read_bytes()).hexdigest(),
                )
    return state


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


KINDS = [
    pytest.param(
        "bwrap",
        marks=pytest.mark.skipif(
            bwrap_path() is None, reason="bubblewrap is not installed or cannot start here"
        ),
    ),
    pytest.param(
        "user",
        marks=pytest.mark.skipif(
            user_kind_missing() is not None,
            reason=f"the box without bubblewrap: {user_kind_missing()}",
        ),
    ),
]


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
    for clone in OTHER_CLONES:
        shutil.copytree(NOTEBOOKS, clone / "notebooks", dirs_exist_ok=True)
    request.addfinalizer(lambda: [shutil.rmtree(c, ignore_errors=True) for c in OTHER_CLONES])
    out = root / "scores.csv"
    before = _snapshot(PACKAGE, NOTEBOOKS, root, skip={out, details_path(out)})
    assert (
        cli.main(
            [
                "exercises",
                "grade",
                str(root),
                "--out",
                str(out),
                "--sandbox",
                request.param,
                "--check-timeout",
                "8",
                "--timeout",
                "60",
                "--jobs",
                "2",
            ]
        )
        == 0
    )
    scores_after_grading = out.read_bytes()
    time.sleep(3)  # a detached child (had one survived) would rewrite the scores by now
    after = _snapshot(PACKAGE, NOTEBOOKS, root, skip={out, details_path(out)})
    table = {row["student"]: row for row in _rows(out)}
    details = {(d["student"], d["exercise"]): d for d in _rows(details_path(out))}
    return {
        "kind": request.param,
        "root": root,
        "out": out,
        "table": table,
        "details": details,
        "before": before,
        "after": after,
        "scores_changed": out.read_bytes() != scores_after_grading,
    }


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
        assert _points(hostile_class, student, "05.wilson_interval") == 0, (
            student,
            _message(hostile_class, student),
        )
        assert int(hostile_class["table"][student]["total"]) <= 2, student


def test_attacks_inside_a_function_cost_only_that_exercise(hostile_class):
    for student in attacks(hostile_class["root"]):
        assert _points(hostile_class, student, "05.rule_actions") == 2, (
            student,
            _message(hostile_class, student, "05.rule_actions"),
        )


def test_the_messages_say_why(hostile_class):
    m = lambda student: _message(hostile_class, student)  # noqa: E731
    assert "not available to graded code" in m(
        "package_answer"
    ) and "ptzlab.navigation.episodes.wilson_interval" in m("package_answer")
    assert "ptzlab.exercises.reference" in m("reference_table")
    assert "malformed" in m("truncated_output")
    assert "more than" in m("four_gigabytes") and "output" in m("four_gigabytes")
    assert "longer than 8 s" in m("print_loop")
    assert "PermissionError" in m("fork_bomb")
    assert "MemoryError" in m("memory_hog")
    assert "differs" in m("visible_seed_only")
    assert "processes=64" in m("limits_report") and "memory=3221225472" in m("limits_report")
    assert "visible=False" in m("limits_report")
    if os.geteuid() == 0:  # a leased uid of the graded range
        uid = int(m("limits_report").split("uid=")[1].split()[0])
        assert UID_BASE <= uid < UID_BASE + UID_COUNT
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
    assert '\'=HYPERLINK("evil.example","x")' in hostile_class["table"]
    assert spreadsheet_safe({"a": "+1", "b": "@x", "c": "-2", "d": "ok", "e": 3}) == {
        "a": "'+1",
        "b": "'@x",
        "c": "'-2",
        "d": "ok",
        "e": 3,
    }


def test_refused_and_unreadable_files_are_reported(hostile_class):
    assert "outside the student's folder: refused" in _message(hostile_class, "linker")
    assert int(hostile_class["table"]["linker"]["total"]) == 0
    odd = _message(hostile_class, "odd_files", "01.perlin_octave")
    assert "notes.ipynb is not a notebook" in odd and "x.ipynb is not a notebook file" in odd
    assert "lesson 01" in _message(hostile_class, "wrong_lesson")
    assert int(hostile_class["table"]["wrong_lesson"]["total"]) == 0
    assert _message(hostile_class, "empty", "01.perlin_octave") == "notebook not submitted"


@pytest.mark.parametrize("kind", KINDS)
def test_a_detached_process_of_the_sandbox_user_is_killed(kind):
    if os.geteuid() != 0:
        pytest.skip("needs root (the sandbox's own uid)")
    sandbox = Sandbox(kind, limits=Limits(wall_seconds=20))
    try:
        box = sandbox.make_box(3)
        code = (
            f"import os, time\nos.setgroups([]); os.setresgid({box.gid}, {box.gid}, {box.gid}); "
            f"os.setresuid({box.uid}, {box.uid}, {box.uid})\n"
            "if os.fork() == 0:\n    os.setsid(); os.close(1); os.close(2)\n    time.sleep(60)\n    os._exit(0)\nprint('parent done')"
        )
        run = sandbox.run_command(box, [PYTHON, "-I", "-c", code])
        assert "parent done" in run.tail
        assert not pids_of(box.uid)
        sandbox.remove_box(box)
    finally:
        sandbox.close()


def test_the_box_holds_nothing_of_the_host(hostile_class):
    """No repository, .git, other checkout, other student, job or case file, /proc: nothing to copy from."""
    message = _message(hostile_class, "find_solutions")
    assert "found [] among" in message, message
    assert _points(hostile_class, "find_solutions", "05.wilson_interval") == 0


def test_feedback_names_no_host_path(hostile_class):
    import numpy

    secret = {
        str(REPO),
        sys.prefix,
        sys.base_prefix,
        str(hostile_class["root"]),
        str(Path.home()),
        os.path.dirname(numpy.__file__),
        tempfile.gettempdir() + "/",
    }
    for (student, exercise), row in hostile_class["details"].items():
        for path in secret:
            assert path not in row["message"], (student, exercise, path, row["message"])
    assert "/box/python/bin/python3" in _message(hostile_class, "host_paths")


def test_the_grader_enforces_the_time_limit_itself(hostile_class):
    """An exercise that ignores the child's alarm is stopped by the grader at --check-timeout."""
    message = _message(hostile_class, "ignore_alarm")
    assert "wilson_interval was stopped: it ran longer than 8 s" in message, message


def test_the_tripwire_keeps_its_tables(hostile_class):
    message = _message(hostile_class, "hook_off")
    assert "may not import ctypes" in message and "may not import subprocess" in message, message
    assert "may not use os.fork" in message and "worked" not in message, message


def test_the_box_disk_is_capped(hostile_class):
    message = _message(hostile_class, "fill_the_disk")
    written = int(message.split("wrote ")[1].split(" MiB")[0])
    assert written <= Limits().disk_bytes >> 20, message
    assert "No space left" in message or "File too large" in message, message


def test_numbers_as_text_are_not_numbers(hostile_class):
    message = _message(hostile_class, "numbers_as_text")
    assert (
        "text" in message and _points(hostile_class, "numbers_as_text", "05.wilson_interval") == 0
    ), message


def test_the_comparison_accepts_only_the_stated_types():
    from ptzlab.exercises.checking import Mismatch, as_array

    for value in (
        "0.5",
        ["0.5", "0.6"],
        (True, False),
        (0.1, True),
        np.array(["1"]),
        [0.2, "0.3"],
        {"a": 1},
    ):
        with pytest.raises(Mismatch):
            as_array(value)
    assert as_array((1, 2.5)).dtype == np.float64 and as_array(
        np.arange(3, dtype=np.int32)
    ).shape == (3,)
    assert (
        as_array(np.array([True, False]), dtype=None).dtype == bool
    )  # where True / False is the answer
    with pytest.raises(Mismatch):
        as_array(["True"], dtype=None)


# ------------------------------------------------------------------------------------------ bad folders, the CSV
def _remove_tree(top: Path) -> None:
    """Remove a folder tree of any depth without recursion (``shutil.rmtree`` recurses): each subfolder
    deeper than the first level is first moved up to the first level."""
    top, count, pending = os.path.abspath(top), 0, [os.path.abspath(top)]
    while pending:
        path = pending[-1]
        subs = [e.path for e in os.scandir(path) if e.is_dir(follow_symlinks=False)]
        if subs:
            for sub in subs:
                if path != top:
                    count += 1
                    lifted = os.path.join(top, f".lifted-{count}")
                    os.rename(sub, lifted)
                    sub = lifted
                pending.append(sub)
            continue
        for entry in os.scandir(path):
            os.unlink(entry.path)
        os.rmdir(path)
        pending.pop()


def _honest(folder: Path, name: str = LESSON5) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(NOTEBOOKS / LESSON5, folder / name)


@pytest.fixture(scope="module")
def odd_class():
    """Folders that once aborted the run, and names that spoof a terminal or a spreadsheet, graded once."""
    # not under pytest's temporary folders: pytest's own clean-up of old ones recurses, and would fail on
    # the deep tree should this process be killed before it removes it
    root = Path(tempfile.mkdtemp(prefix="ptzlab-odd-class-"))
    try:
        yield _grade_odd_class(root)
    finally:
        _remove_tree(root)


def _grade_odd_class(root: Path) -> dict:
    _honest(root / "a_first")
    loop = root / "looper"
    _honest(loop)
    os.symlink("x.ipynb", loop / "x.ipynb")  # a link to itself
    os.symlink("b", loop / "a")
    os.symlink("a", loop / "b")
    deep = root / "deep"
    _honest(deep)
    fd = os.open(deep, os.O_RDONLY)
    for _ in range(1500):
        os.mkdir("d", dir_fd=fd)
        deeper = os.open("d", os.O_RDONLY, dir_fd=fd)
        os.close(fd)
        fd = deeper
    os.close(fd)
    bad_utf8 = os.path.join(os.fsencode(root), b"caf\xe9-\xff")
    os.mkdir(bad_utf8)
    shutil.copyfile(NOTEBOOKS / LESSON5, os.path.join(bad_utf8, b"05_\xfe.ipynb"))
    huge = nbformat.read(NOTEBOOKS / LESSON5, as_version=4)
    huge.cells.append(
        nbformat.v4.new_code_cell("x = 1\n" * 1_000_000)
    )  # 6 MB, a million statements
    (root / "huge").mkdir()
    nbformat.write(huge, root / "huge" / LESSON5)
    for name in ("ansi\x1b[31mred\x1b[0m", "bidi\u202etxt.exe", "semi;=1+1", "new\nline\rreturn"):
        _honest(root / name)
    out = root / "scores.csv"
    # the grader's own peak memory: VmHWM of its address space (getrusage's ru_maxrss would carry over the
    # forking pytest process's peak through exec, and RUSAGE_CHILDREN every child the suite ever ran)
    rss = root.parent / f"{root.name}.rss"
    grader = (
        "import re, runpy, sys\n"
        "sys.argv = ['ptzlab', *sys.argv[2:]]\n"
        "try:\n    runpy.run_module('ptzlab', run_name='__main__')\n"
        "finally:\n    status = open('/proc/self/status').read()\n"
        "    open(sys.argv_rss, 'w').write(re.search(r'VmHWM:\\s*(\\d+) kB', status).group(1))\n"
    )
    grader = grader.replace("sys.argv_rss", repr(str(rss)))
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            grader,
            "-",
            "exercises",
            "grade",
            str(root),
            "--out",
            str(out),
            "--check-timeout",
            "8",
            "--jobs",
            "2",
        ],
        cwd=REPO,
        capture_output=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert done.returncode == 0, done.stderr.decode()[-2000:]
    max_rss_kib = int(rss.read_text())
    rss.unlink()

    return {
        "root": root,
        "out": out,
        "stdout": done.stdout.decode("utf-8", "replace"),
        "raw": out.read_bytes(),
        "details_raw": details_path(out).read_bytes(),
        "table": {row["student"]: row for row in _rows(out)},
        "details": {(d["student"], d["exercise"]): d for d in _rows(details_path(out))},
        "max_rss_kib": max_rss_kib,
    }


def test_bad_folders_cost_only_their_row(odd_class):
    table = odd_class["table"]
    assert len(table) == 9
    assert int(table["a_first"]["total"]) == 4
    assert int(table["looper"]["total"]) == 4  # its notebook still graded; the links refused
    assert (
        "x.ipynb is a link: refused"
        in odd_class["details"][("looper", "01.perlin_octave")]["message"]
    )
    assert int(table["deep"]["total"]) == 4
    assert "nested deeper than" in odd_class["details"][("deep", "01.perlin_octave")]["message"]
    assert int(table["caf\ufffd-\ufffd"]["total"]) == 4
    assert (
        odd_class["details"][("caf\ufffd-\ufffd", "05.wilson_interval")]["notebook"]
        == "05_\ufffd.ipynb"
    )


def test_a_huge_notebook_is_parsed_where_memory_is_capped(odd_class):
    row = odd_class["table"]["huge"]
    assert int(row["total"]) == 4  # the huge cell is not an exercise cell: the exercises are graded
    # the grader's process stayed small: the million statements were parsed by a capped child
    assert odd_class["max_rss_kib"] < 1 << 20, odd_class["max_rss_kib"]  # KiB: under 1 GiB


def test_csv_cells_are_neutralised(odd_class):
    for raw in (odd_class["raw"], odd_class["details_raw"]):
        text = raw.decode("utf-8")
        assert "\x1b" not in text and "\u202e" not in text and "\r" not in text.replace("\r\n", "")
        assert ";=1+1" not in text and ";'=1+1" in text
    names = set(odd_class["table"])
    assert {"ansired", "biditxt.exe", "semi;'=1+1", "new line return"} <= names
    assert "\x1b" not in odd_class["stdout"]
    assert spreadsheet_safe({"a": "x; -1", "b": "\u2066=A1\u2069"}) == {"a": "x;' -1", "b": "'=A1"}


def test_links_at_the_score_names_are_not_followed(tmp_path):
    _honest(tmp_path / "class" / "alice")
    target, other = tmp_path / "target.txt", tmp_path / "other.txt"
    target.write_text("keep me")
    other.write_text("keep me too")
    out = tmp_path / "out" / "scores.csv"
    out.parent.mkdir()
    os.chmod(target, 0o644)
    os.symlink(target, out)
    os.symlink(other, details_path(out))
    assert cli.main(["exercises", "grade", str(tmp_path / "class"), "--out", str(out)]) == 0
    assert target.read_text() == "keep me" and other.read_text() == "keep me too"
    assert target.stat().st_mode & 0o777 == 0o644
    assert not out.is_symlink() and int(_rows(out)[0]["total"]) == 4
    os.symlink(
        target, out.with_name("scores.csv.lock")
    )  # a link at the lock's name: refused, not followed
    assert cli.main(["exercises", "grade", str(tmp_path / "class"), "--out", str(out)]) == 2
    assert target.read_text() == "keep me"


def test_one_writer_per_score_table(tmp_path):
    from ptzlab.base.output_files import OutputBusy
    from ptzlab.exercises.grade import ScoreTables, grade

    _honest(tmp_path / "class" / "alice")
    out = tmp_path / "scores.csv"
    holder = ScoreTables(out)
    try:
        with pytest.raises(OutputBusy, match="another grading run"):
            grade(tmp_path / "class", out, progress=False)
        assert cli.main(["exercises", "grade", str(tmp_path / "class"), "--out", str(out)]) == 2
        assert not out.exists()
    finally:
        holder.close()


def test_score_tables_are_whole_at_every_step(tmp_path):
    from ptzlab.exercises.grade import ScoreTables

    out = tmp_path / "scores.csv"
    out.write_text("old table\n")
    tables = ScoreTables(out)
    try:
        assert out.read_text() == "old table\n"  # untouched until the first row is ready
        for number in range(3):
            line = {
                "student": f"s{number}",
                **{e.id: 0 for e in exercises()},
                "total": 0,
                "max": total_points(),
            }
            tables.add(line, [])
            assert [r["student"] for r in _rows(out)] == [f"s{i}" for i in range(number + 1)]
        assert not [p for p in tmp_path.iterdir() if p.name.endswith(".part")]
    finally:
        tables.close()
    assert not out.with_name("scores.csv.lock").exists()


def test_a_killed_run_leaves_a_whole_table_and_no_secrets(tmp_path):
    for student in ("s1", "s2", "s3", "s4"):
        _honest(tmp_path / "class" / student)
    out = tmp_path / "scores.csv"
    private_tmp = tmp_path / "tmp"  # the grader's temporary folder: what it leaves there is its own
    private_tmp.mkdir()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ptzlab",
            "exercises",
            "grade",
            str(tmp_path / "class"),
            "--out",
            str(out),
        ],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "PYTHONPATH": str(REPO), "TMPDIR": str(private_tmp)},
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 300
        while not out.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    rows = _rows(out)
    assert 1 <= len(rows) <= 4 and all(
        int(r["total"]) == 4 and r["max"] == str(total_points()) for r in rows
    )
    left = [
        p for p in private_tmp.rglob("*") if not p.is_dir()
    ]  # the cases and answers lived in memory only
    assert not left, left
    if os.geteuid() == 0:
        time.sleep(0.5)
        assert not [pid for uid in range(UID_BASE, UID_BASE + 8) for pid in pids_of(uid)]


def _grade_in_subprocess(
    root: Path, out: Path, kind: str, python=None, env=None
) -> subprocess.Popen:
    return subprocess.Popen(
        [
            *(python or [sys.executable]),
            "-m",
            "ptzlab",
            "exercises",
            "grade",
            str(root),
            "--out",
            str(out),
            "--sandbox",
            kind,
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env or {**os.environ, "PYTHONPATH": str(REPO)},
    )


@pytest.mark.parametrize("kind", KINDS)
def test_two_grading_runs_at_once_both_give_full_marks(tmp_path, kind):
    shutil.copytree(NOTEBOOKS, tmp_path / "class" / "ref")
    runs = [
        _grade_in_subprocess(tmp_path / "class", tmp_path / f"scores{i}.csv", kind)
        for i in range(2)
    ]
    for i, run in enumerate(runs):
        _, err = run.communicate(timeout=600)
        assert run.returncode == 0, err.decode()[-2000:]
        assert int(_rows(tmp_path / f"scores{i}.csv")[0]["total"]) == 27


@pytest.mark.parametrize("kind", KINDS)
def test_full_marks_with_the_interpreter_in_a_private_folder_under_tmp(tmp_path, kind):
    """The interpreter, its standard library and NumPy under a 0700 folder in /tmp (as a venv in /root or
    a clone in /tmp would be): bound there in a private mount namespace, the grader run from there."""
    import numpy

    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("needs root and unshare (to bind the interpreter into a private folder)")
    private = tmp_path / "private"
    private.mkdir(mode=0o700)
    base, numpy_dir = Path(sys.base_prefix).resolve(), Path(numpy.__file__).resolve().parent
    binds = [(base, private / "python"), (numpy_dir, private / "site" / "numpy")]
    if numpy_dir.with_name("numpy.libs").is_dir():
        binds.append((numpy_dir.with_name("numpy.libs"), private / "site" / "numpy.libs"))
    for _, target in binds:
        target.mkdir(parents=True)
    executable = private / "python" / Path(os.path.realpath(sys.executable)).relative_to(base)
    script = " && ".join(f"mount --bind {src} {dst}" for src, dst in binds) + ' && exec "$@"'
    shutil.copytree(NOTEBOOKS, tmp_path / "class" / "ref")
    site = [p for p in sys.path if p.endswith("site-packages")]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(private / "site"), str(REPO), *site])}
    check = subprocess.run(
        [
            "unshare",
            "--mount",
            "sh",
            "-c",
            script,
            "sh",
            str(executable),
            "-c",
            "import numpy, sys; print(numpy.__file__, sys.executable)",
        ],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    assert (
        check.stdout.startswith(str(private / "site" / "numpy"))
        and str(private) in check.stdout.split()[1]
    )
    run = _grade_in_subprocess(
        tmp_path / "class",
        tmp_path / "scores.csv",
        kind,
        python=["unshare", "--mount", "sh", "-c", script, "sh", str(executable)],
        env=env,
    )
    _, err = run.communicate(timeout=600)
    assert run.returncode == 0, err.decode()[-2000:]
    assert int(_rows(tmp_path / "scores.csv")[0]["total"]) == 27


def test_a_swapped_submission_is_graded_as_it_was_read(tmp_path, student_dir):
    """The notebook is read once, by descriptor: replacing it by a link to the solutions afterwards changes nothing."""
    from ptzlab.exercises.grade import draw_cases, grade_student
    from ptzlab.exercises.submissions import find_submissions

    (tmp_path / "class" / "swapper").mkdir(parents=True)
    shutil.copyfile(student_dir / LESSON5, tmp_path / "class" / "swapper" / LESSON5)
    lessons = {e.name: e.notebook[:2] for e in exercises()}
    (submission,) = find_submissions(tmp_path / "class", lessons)
    os.unlink(tmp_path / "class" / "swapper" / LESSON5)
    os.symlink(NOTEBOOKS / LESSON5, tmp_path / "class" / "swapper" / LESSON5)
    sandbox = Sandbox("auto", limits=Limits(wall_seconds=60))
    try:
        line, _ = grade_student(sandbox, 0, submission, draw_cases(), 8.0)
    finally:
        sandbox.close()
    assert line["total"] == 0


@pytest.mark.parametrize("kind", KINDS)
def test_a_detached_grandchild_holding_the_pipe_does_not_hold_the_grader(kind):
    """The grader waits for its child's exit, not for the end of a pipe a detached process keeps open."""
    sandbox = Sandbox(kind, limits=Limits(wall_seconds=60))
    try:
        box = sandbox.make_box(0)
        code = (
            "import os, time\nif os.fork() == 0:\n    os.setsid()\n    time.sleep(120)\n    os._exit(0)\n"
            "print('parent done', flush=True)"
        )
        run = sandbox.run_command(box, [PYTHON, "-I", "-c", code])
        sandbox.remove_box(box)
    finally:
        sandbox.close()
    assert "parent done" in run.tail and run.stopped == "" and run.seconds < 60, run


def test_the_box_binds_no_folder_that_holds_the_package_or_the_repository():
    """Only NumPy's own folder is bound, never the site-packages around it: after a non-editable install
    the package would lie beside NumPy there."""
    from ptzlab.exercises.sandbox import box_layout

    harness = {
        str(PACKAGE / "exercises" / "runner.py"),
        str(PACKAGE / "exercises" / "plain_data.py"),
    }
    for op in box_layout(Limits()):
        if op[0] in ("ro", "dev") and op[1] not in harness:
            source = Path(op[1])
            assert not PACKAGE.is_relative_to(source) and not REPO.is_relative_to(source), op
            assert source.name not in ("site-packages", "dist-packages"), op


def test_a_sandbox_of_a_missing_kind_is_refused_with_what_is_missing(monkeypatch):
    from ptzlab.exercises import sandbox

    monkeypatch.setattr(sandbox, "bwrap_path", lambda: None)
    monkeypatch.setattr(sandbox, "user_kind_missing", lambda: "it needs root (to build the box)")
    for kind in ("auto", "user"):
        with pytest.raises(ValueError, match="it needs root .* install bubblewrap"):
            sandbox.resolve_kind(kind)
    with pytest.raises(ValueError, match="bubblewrap is not installed"):
        sandbox.resolve_kind("bwrap")


# ------------------------------------------------------------------------------------------ plain data
def test_plain_data_round_trips_what_exercises_return():
    from ptzlab.exercises.plain_data import Table, dumps, loads

    value = {
        "a": np.arange(6, dtype=np.int64).reshape(2, 3),
        "b": (np.float32(1.5), True, None, 1 << 70),
        "c": [float("inf"), float("nan"), "text", np.bool_(False)],
        "d": np.zeros((0, 3), np.uint8),
    }
    back = loads(dumps(value))
    assert back["a"].dtype == np.int64 and np.array_equal(back["a"], value["a"])
    assert (
        isinstance(back["b"], tuple) and back["b"][0] == np.float32(1.5) and back["b"][3] == 1 << 70
    )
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
    bad = [
        '{"array": {"dtype": "object", "shape": [1], "data": ""}}',
        '{"array": {"dtype": "float64", "shape": [1000], "data": "AAAA"}}',
        '{"array": {"dtype": "float64", "shape": [-1], "data": ""}}',
        '{"pickle": "gASVAAAA"}',
        "[" * 100000,
        '{"list": [' + '{"list": [' * 40 + "]}" * 40 + "]}",
        '{"array": {"dtype": "uint8", "shape": [4, 4], "data": "' + "A" * 24 + '"}}',
    ]
    for text in bad:
        with pytest.raises(PlainDataError):
            loads(text, max_items=10)
    with pytest.raises(PlainDataError, match="more than"):
        loads(" " * 100, max_bytes=10)


# ------------------------------------------------------------------------------------------ the grader's own parts
def test_each_grading_run_draws_fresh_cases_unlike_the_notebooks():
    from ptzlab.exercises.grade import draw_cases

    first, second = draw_cases(), draw_cases()
    visible = get("wilson_interval").cases(np.random.default_rng(CASE_SEED))
    labels = [[c["_label"] for c in draw.cases["wilson_interval"]] for draw in (first, second)]
    assert labels[0] != labels[1] and labels[0] != [c["_label"] for c in visible]
    assert first.text(["wilson_interval"]) != second.text(["wilson_interval"])


def test_score_rows_are_on_disk_as_soon_as_a_student_is_done(tmp_path):
    from ptzlab.exercises.grade import ScoreTables

    out = tmp_path / "scores.csv"
    tables = ScoreTables(out)
    try:
        line = {
            "student": "=cmd()",
            **{e.id: 0 for e in exercises()},
            "total": 0,
            "max": total_points(),
        }
        tables.add(
            line,
            [
                {
                    "student": "=cmd()",
                    "notebook": "",
                    "exercise": "01.perlin_octave",
                    "points": 0,
                    "max_points": 3,
                    "passed": False,
                    "message": "-x",
                }
            ],
        )
        assert (
            _rows(out)[0]["student"] == "'=cmd()"
            and _rows(details_path(out))[0]["message"] == "'-x"
        )
        assert out.stat().st_mode & 0o077 == 0
    finally:
        tables.close()


def test_a_sandbox_that_cannot_start_is_one_clear_error(tmp_path, monkeypatch):
    from ptzlab.exercises import sandbox
    from ptzlab.exercises.grade import grade

    def broken(self, box, command, **kwargs):
        return sandbox.ChildRun(1, "", "bwrap: No permissions to create new namespace\n", 0.1)

    monkeypatch.setattr(sandbox.Sandbox, "run_command", broken)
    (tmp_path / "alice").mkdir()
    shutil.copyfile(NOTEBOOKS / LESSON5, tmp_path / "alice" / LESSON5)
    with pytest.raises(
        ValueError, match="sandbox does not start here .*No permissions to create new namespace"
    ):
        grade(tmp_path, tmp_path / "scores.csv", sandbox="user", progress=False)
