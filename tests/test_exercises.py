"""Exercises: the checkers, the student build, the grader (full marks, zero, each wrong answer caught)."""

import csv
import math
import re
import shutil
from pathlib import Path

import nbformat
import numpy as np
import pytest

from ptzlab import cli
from ptzlab.exercises import check, exercises, get, reference, solved_or_reference, total_points
from ptzlab.exercises.grade import details_path, grade
from ptzlab.exercises.notebooks import (
    BEGIN,
    END,
    MarkerError,
    build,
    exercise_cells,
    exercise_name,
    strip_solutions,
)

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def student_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("student")
    assert cli.main(["exercises", "build", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def graded(tmp_path_factory, student_dir):
    """Three students: the instructor's notebooks, the blank student versions, one with a wrong answer."""
    root = tmp_path_factory.mktemp("submissions")
    shutil.copytree(NOTEBOOKS, root / "solutions")
    shutil.copytree(student_dir, root / "blank")
    wrong = root / "wrong"
    wrong.mkdir()
    path = wrong / "05_policy_data_efficiency.ipynb"
    nb = nbformat.read(NOTEBOOKS / path.name, as_version=4)
    for cell in nb.cells:
        if exercise_name(cell.source) == "wilson_interval":
            cell.source = cell.source.replace(
                "centre = (p + z * z / (2 * trials)) / denom", "centre = p"
            )
    nbformat.write(nb, path)
    out = root / "scores.csv"
    assert cli.main(["exercises", "grade", str(root), "--out", str(out)]) == 0
    return {row["student"]: row for row in _rows(out)}, _rows(details_path(out))


# ------------------------------------------------------------------------------------------ the exercises
def test_every_notebook_has_two_to_four_exercises_and_twelve_or_more_in_all():
    names = sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb"))
    counts = {stem: len(exercises(stem)) for stem in names}
    assert all(2 <= n <= 4 for n in counts.values()), counts
    assert sum(counts.values()) >= 12
    assert total_points() == sum(e.points for e in exercises())


@pytest.mark.parametrize("path", sorted(NOTEBOOKS.glob("*.ipynb")), ids=lambda p: p.name)
def test_each_exercise_has_one_cell_with_a_solution_and_a_check_cell(path):
    nb = nbformat.read(path, as_version=4)
    for exercise in exercises(path.stem):
        cells = [
            c.source
            for c in nb.cells
            if c.cell_type == "code" and exercise_name(c.source) == exercise.name
        ]
        assert len(cells) == 1, f"{path.name}: {exercise.name} has {len(cells)} exercise cells"
        assert BEGIN in cells[0] and END in cells[0]
        assert f"def {exercise.name}(" in cells[0]
        checks = [c for c in nb.cells if f'check("{exercise.name}", {exercise.name})' in c.source]
        assert len(checks) == 1, f"{path.name}: {exercise.name} needs one check cell"


@pytest.mark.parametrize("exercise", exercises(), ids=lambda e: e.id)
def test_the_reference_passes_its_own_check(exercise):
    result = check(exercise.name, exercise.reference)
    assert result.passed and result.points == exercise.points, result


# one typical wrong answer per exercise, written on top of the reference
def _wrong_perlin(angles, size):
    return reference("perlin_octave")(angles, size).T


def _wrong_grey(field, mode):
    field = np.asarray(field, np.float64)
    scaled = (
        np.clip(field, 0, 1) * 255
        if mode == "clip"
        else (field - field.min()) / np.ptp(field) * 255
    )
    return np.round(scaled).astype(np.uint8)  # rounds instead of truncating


def _wrong_fractal(angle_grids, size, persistence=0.5, octave=None):
    return sum(octave(g, size) for g in angle_grids)  # no persistence


def _wrong_label(current, goal, crop_size):
    return reference("ptz_label")(current, goal, crop_size)[:, [1, 0, 2]]


def _wrong_iou(a, b):
    a, b = np.asarray(a), np.asarray(b)
    lo = np.maximum(a[:, :2] - a[:, 2:] / 2, b[:, :2] - b[:, 2:] / 2)
    hi = np.minimum(a[:, :2] + a[:, 2:] / 2, b[:, :2] + b[:, 2:] / 2)
    inter = np.prod(hi - lo, axis=1)  # no clamp: disjoint boxes get a positive "intersection"
    union = a[:, 2] ** 2 + b[:, 2] ** 2 - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0)


def _wrong_no_overlap(pred, crop_size):
    pred = np.asarray(pred)
    return (
        np.hypot(pred[:, 0], pred[:, 1]) * crop_size < 10 * crop_size / 128
    )  # the circle excluded


def _wrong_constant(labels):
    labels = np.asarray(labels)
    return float(np.abs(labels - labels.mean(axis=0)).mean())


def _wrong_overlap(stage, curriculum, nonoverlap):
    return 1.0 if (curriculum and stage == 1) else 2 / 3  # forgets nonoverlap=False


def _wrong_switch(
    step, seconds, max_steps, max_seconds, stage1_fraction=0.6, bad_evals=0, patience=0
):
    shares = [s / m for s, m in ((step, max_steps), (seconds, max_seconds)) if m is not None]
    return bool(max(shares) >= stage1_fraction)  # no plateau test


def _wrong_motion(before, after, depth):
    turn = after[2] - before[2]
    if abs(turn) > 1e-6:
        return np.array([0.5 * (1 - np.tan(turn)), 0.5, 1.0])
    return np.array(
        [0.5, 0.5, depth / (depth - np.hypot(*(np.asarray(after[:2]) - before[:2])))]
    )  # inverted


def _wrong_ray(origin, heading, walls):
    walls = np.asarray(walls, np.float64)
    d = np.array([np.cos(heading), np.sin(heading)])
    a, e = walls[:, :2], walls[:, 2:] - walls[:, :2]
    q = a - np.asarray(origin)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (q[:, 0] * e[:, 1] - q[:, 1] * e[:, 0]) / (d[0] * e[:, 1] - d[1] * e[:, 0])
    t = t[np.isfinite(t) & (t > 0)]  # the whole line through each segment
    return float(t.min()) if t.size else float("inf")


def _wrong_rules(ptz, band=0.09, no_overlap=5 / 64):
    actions = reference("rule_actions")(ptz, band, no_overlap)
    return np.where(actions == 2, 3, np.where(actions == 3, 2, actions))


def _wrong_wilson(successes, trials, z=1.959963984540054):
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    half = z * math.sqrt(p * (1 - p) / trials)
    return max(0.0, p - half), min(1.0, p + half)


WRONG = {
    "perlin_octave": (_wrong_perlin, "swapped"),
    "to_grey_levels": (_wrong_grey, "one too high"),
    "fractal_sum": (_wrong_fractal, "full strength"),
    "ptz_label": (_wrong_label, "swapped"),
    "box_iou": (_wrong_iou, "negative overlap"),
    "says_no_overlap": (_wrong_no_overlap, "exactly on the tolerance circle"),
    "constant_guess_loss": (_wrong_constant, "squared loss"),
    "overlap_probability": (_wrong_overlap, "never shows a no-overlap pair"),
    "should_switch": (_wrong_switch, "stopped improving"),
    "motion_ptz": (_wrong_motion, "at most 1"),
    "ray_distance": (_wrong_ray, "between its two ends"),
    "rule_actions": (_wrong_rules, "swapped"),
    "wilson_interval": (_wrong_wilson, "Wald"),
}


def test_there_is_a_wrong_answer_for_every_exercise():
    assert set(WRONG) == {e.name for e in exercises()}


@pytest.mark.parametrize("name", sorted(WRONG))
def test_a_wrong_answer_is_caught_with_a_hint(name):
    fn, hint = WRONG[name]
    result = check(name, fn)
    assert not result.passed and result.points == 0
    assert "differs from ptzlab's on case" in result.message
    assert hint in result.message, result.message


def test_hints_do_not_name_the_answer():
    assert "median" not in check("constant_guess_loss", _wrong_constant).message
    assert "<=" not in check("says_no_overlap", _wrong_no_overlap).message


def test_unsolved_crashing_and_malformed_functions_give_messages_not_errors():
    def unsolved(successes, trials, z=1.96):
        raise NotImplementedError()

    def crashing(successes, trials, z=1.96):
        return 1 / 0

    assert "not solved yet" in check("wilson_interval", unsolved).message
    crash = check("wilson_interval", crashing)
    assert not crash.passed and "ZeroDivisionError" in crash.message
    shape = check("box_iou", lambda a, b: np.zeros(3))
    assert not shape.passed and "shape" in shape.message
    assert not check("box_iou", None).passed
    with pytest.raises(AssertionError, match="wilson_interval"):
        crash.raise_if_failed()


def test_solved_or_reference_keeps_the_lesson_going(capsys):
    def unsolved(ptz, band=0.09, no_overlap=5 / 64):
        raise NotImplementedError()

    fn = solved_or_reference("rule_actions", unsolved)
    assert fn is reference("rule_actions")
    assert "not solved yet" in capsys.readouterr().out
    mine = reference("wilson_interval")
    assert solved_or_reference("wilson_interval", mine) is mine
    assert get("05.wilson_interval") is get("wilson_interval")


# ------------------------------------------------------------------------------------------ student versions
def test_strip_solutions_keeps_the_signature_and_indentation():
    source = f"def f(x):\n    y = 1\n    {BEGIN}\n    return x + y\n    {END}\n"
    stripped = strip_solutions(source)
    assert "return x + y" not in stripped and "    y = 1" in stripped
    assert "    raise NotImplementedError()" in stripped
    with pytest.raises(MarkerError):
        strip_solutions(f"{BEGIN}\nx = 1\n")
    with pytest.raises(MarkerError):
        strip_solutions(f"x = 1\n{END}\n")


def test_student_notebooks_have_no_solutions_and_keep_everything_else(student_dir):
    for source in sorted(NOTEBOOKS.glob("*.ipynb")):
        original = nbformat.read(source, as_version=4)
        student = nbformat.read(student_dir / source.name, as_version=4)
        assert len(student.cells) == len(original.cells)
        for a, b in zip(original.cells, student.cells):
            if BEGIN in a.source:
                assert BEGIN not in b.source and "raise NotImplementedError()" in b.source
                assert exercise_name(b.source) == exercise_name(a.source)
            else:
                assert a.source == b.source and a.get("outputs") == b.get("outputs")
    with pytest.raises(ValueError, match="overwrite"):
        build(NOTEBOOKS, NOTEBOOKS)


def test_exercise_cells_are_found_by_marker_or_by_definition():
    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_code_cell(
            "import numpy as np\n%matplotlib inline\ndef box_iou(a, b):\n    return 0"
        ),
        nbformat.v4.new_code_cell("print('hello')"),
        nbformat.v4.new_code_cell("# EXERCISE says_no_overlap\nx = 1"),
    ]
    found = exercise_cells(nb, ["box_iou", "says_no_overlap"])
    assert [i for i, _ in found] == [0, 2]
    assert "%matplotlib" not in found[0][1]


# ------------------------------------------------------------------------------------------ grading
def test_grading_the_solutions_gives_full_marks(graded):
    table, _ = graded
    row = table["solutions"]
    assert int(row["total"]) == int(row["max"]) == total_points()
    assert all(int(row[e.id]) == e.points for e in exercises())


def test_grading_the_blank_notebooks_gives_zero_with_each_checks_message(graded):
    table, details = graded
    assert int(table["blank"]["total"]) == 0
    mine = [d for d in details if d["student"] == "blank"]
    assert len(mine) == len(exercises())
    assert all(d["passed"] == "False" and "not solved yet" in d["message"] for d in mine), mine


def test_grading_catches_one_wrong_answer_and_keeps_the_rest(graded):
    table, details = graded
    row = table["wrong"]  # submitted notebook 05 only, with a wrong Wilson interval
    assert int(row["05.wilson_interval"]) == 0
    assert int(row["05.rule_actions"]) == get("rule_actions").points
    assert int(row["total"]) == get("rule_actions").points
    message = next(
        d["message"]
        for d in details
        if d["student"] == "wrong" and d["exercise"] == "05.wilson_interval"
    )
    assert "differs" in message


def test_grading_survives_syntax_errors_endless_loops_and_missing_notebooks(tmp_path):
    folder = tmp_path / "alice"
    folder.mkdir()
    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_code_cell(
            "# EXERCISE rule_actions\ndef rule_actions(ptz, band=0.09, no_overlap=5 / 64):\n"
            "    while True:\n        pass"
        ),
        nbformat.v4.new_code_cell(
            "# EXERCISE wilson_interval\ndef wilson_interval(successes, trials:\n"
        ),
    ]
    nbformat.write(nb, folder / "05_policy_data_efficiency.ipynb")
    out = tmp_path / "scores.csv"
    table = grade(tmp_path, out, timeout=120, check_timeout=2, progress=False)
    assert [r["student"] for r in table] == ["alice"] and table[0]["total"] == 0
    details = {d["exercise"]: d["message"] for d in _rows(details_path(out))}
    assert "longer than" in details["05.rule_actions"]
    assert "SyntaxError" in details["05.wilson_interval"]
    assert details["01.perlin_octave"] == "notebook not submitted"


def test_cli_lists_the_exercises(capsys):
    assert cli.main(["exercises", "list"]) == 0
    out = capsys.readouterr().out
    assert all(e.id in out for e in exercises()) and f"{total_points()} points" in out


@pytest.mark.slow
def test_a_student_runs_notebook_01_top_to_bottom_without_solutions(student_dir):
    """Unsolved exercises never break a later cell: the checks say "not yet", the figures use the reference."""
    from nbclient import NotebookClient

    nb = nbformat.read(student_dir / "01_noise.ipynb", as_version=4)
    NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}
    ).execute()
    text = "".join(
        o.get("text", "") + o.get("data", {}).get("text/plain", "")
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.outputs
    )
    assert text.count("is not solved yet") == len(exercises("01"))
    assert "uses ptzlab's reference implementation" in text
    assert not [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"
    ]


# ------------------------------------------------------------------------------------------ public API only
EXERCISE_MODULES = sorted(
    (Path(__file__).resolve().parents[1] / "ptzlab" / "exercises").glob("*.py")
)


def _foreign_names(path):
    """``(module, name, line)`` of every name an exercise module takes from a ptzlab module: imports and
    attribute reads of an imported ptzlab module (``import ptzlab.x as m; m.name``)."""
    import ast

    tree = ast.parse(path.read_text())
    found, aliases = [], {}
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.ImportFrom)
            and node.module
            and node.module.startswith("ptzlab")
            and node.level == 0
        ):
            for alias in node.names:
                found.append((node.module, alias.name, node.lineno))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("ptzlab"):
                    found.append((alias.name, None, node.lineno))
                    aliases[alias.asname or alias.name] = alias.name
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in aliases
        ):
            found.append((aliases[node.value.id], node.attr, node.lineno))
        elif (
            isinstance(node, ast.Constant)
            and isinstance(node.value, str)
            and re.fullmatch(r"ptzlab(\.\w+)*:\w+", node.value)
        ):  # a 'module:function' place looked up by name
            module, name = node.value.split(":")
            found.append((module, name, node.lineno))
    return found


@pytest.mark.parametrize("path", EXERCISE_MODULES, ids=lambda p: p.name)
def test_exercise_modules_use_only_public_names_of_modules_that_exist(path):
    import importlib

    for module, name, line in _foreign_names(path):
        where = f"{path.name}, line {line}: {module}" + (f".{name}" if name else "")
        assert importlib.util.find_spec(module) is not None, f"{where}: no such module"
        if name is None:
            continue
        assert not name.startswith("_") or (name.startswith("__") and name.endswith("__")), (
            f"{where}: a private name of another module"
        )
        imported = importlib.import_module(module)
        assert (
            hasattr(imported, name) or importlib.util.find_spec(f"{module}.{name}") is not None
        ), f"{where}: the module has no such name"


def test_the_private_name_check_catches_what_it_should(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text(
        "from ptzlab.training.train import _secret\nimport ptzlab.viz.gone as g\nx = g._hidden\n"
        "f = lookup('ptzlab.viz.table1_plots:constant_guess_loss')\n"
    )
    found = _foreign_names(bad)
    assert ("ptzlab.training.train", "_secret", 1) in found and (
        "ptzlab.viz.gone",
        "_hidden",
        3,
    ) in found
    assert ("ptzlab.viz.table1_plots", "constant_guess_loss", 4) in found
