"""Exercises with autograded checks: a function to write in each lesson, checked against the package.

Each notebook has 2-3 exercises (13 in all, 27 points). An exercise is a code cell in which the student
writes one function; the cell after it calls :func:`check`, which runs the function on seeded random
cases against ptzlab's own implementation and returns a :class:`Result` (passed, points, message). A
mismatch names the case, says what differs and gives a hint, never the answer.

One source, two versions
    The notebooks in ``notebooks/`` carry the solutions between nbgrader's markers ``### BEGIN SOLUTION``
    and ``### END SOLUTION``. ``python -m ptzlab exercises build --out DIR`` writes the student versions,
    each marked region replaced by nbgrader's placeholder ``raise NotImplementedError()``
    (:mod:`ptzlab.exercises.notebooks`). ``python -m ptzlab exercises grade DIR --out scores.csv`` grades
    submitted notebooks (:mod:`ptzlab.exercises.grade`).

Later cells that build on an exercise call :func:`solved_or_reference`: the student's function when it
passes its check, else the package's reference with a note, so an unsolved exercise never breaks the
rest of the lesson.

The exercises, by notebook (``python -m ptzlab exercises list``):

* 01 ``perlin_octave`` (3), ``to_grey_levels`` (2), ``fractal_sum`` (2) - :mod:`.noise_fields`
* 02 ``ptz_label`` (2), ``box_iou`` (2), ``says_no_overlap`` (1) - :mod:`.crop_labels`
* 03 ``constant_guess_loss`` (2), ``overlap_probability`` (1), ``should_switch`` (2) - :mod:`.curriculum`
* 04 ``ray_distance`` (3), ``motion_ptz`` (3) - :mod:`.motion`
* 05 ``wilson_interval`` (2), ``rule_actions`` (2) - :mod:`.policy_rules`
"""

from __future__ import annotations

from collections.abc import Callable

from ptzlab.exercises import crop_labels, curriculum, motion, noise_fields, policy_rules  # noqa: F401 (register)
from ptzlab.exercises.checking import REGISTRY, Exercise, Result, run_check

__all__ = [
    "check",
    "solved_or_reference",
    "reference",
    "exercises",
    "get",
    "Result",
    "Exercise",
    "total_points",
]


def get(name: str) -> Exercise:
    """The exercise called ``name`` (its function's name, e.g. ``'perlin_octave'``, or its id ``'01.perlin_octave'``)."""
    short = name.split(".", 1)[1] if "." in name else name
    if short not in REGISTRY:
        raise KeyError(f"no exercise {name!r}; there are: {', '.join(REGISTRY)}")
    return REGISTRY[short]


def exercises(notebook: str | None = None) -> list[Exercise]:
    """All exercises in notebook order, or those of one notebook (its stem, e.g. ``'01_noise'``, or ``'01'``)."""
    items = sorted(
        REGISTRY.values(), key=lambda e: e.notebook
    )  # stable: registration order inside a notebook
    if notebook is None:
        return items
    return [e for e in items if e.notebook == notebook or e.notebook[:2] == notebook[:2]]


def total_points() -> int:
    return sum(e.points for e in REGISTRY.values())


def check(name: str, fn: Callable) -> Result:
    """Check the student's function ``fn`` for the exercise ``name``.

    Parameters
    ----------
    name : str
        The exercise (its function's name).
    fn : callable
        The student's function.

    Returns
    -------
    Result
        Displayed in a notebook as one line: passed or not, points, and what differs with a hint.
        Call ``.raise_if_failed()`` on it to stop a notebook or a script at a failure.
    """
    return run_check(get(name), fn)


def reference(name: str) -> Callable:
    """The package's implementation of an exercise, with the student's signature."""
    return get(name).reference


def solved_or_reference(name: str, fn: Callable | None, quiet: bool = False) -> Callable:
    """The student's ``fn`` when it passes its check, else the package's reference (saying so).

    For the cells that build on an exercise: the lesson goes on with a correct function either way.
    """
    if fn is not None and check(name, fn).passed:
        return fn
    if not quiet:
        print(
            f"[{get(name).id}] not solved yet (its check says why), so this cell uses ptzlab's reference "
            f"implementation instead of yours."
        )
    return reference(name)
