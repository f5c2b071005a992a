"""What every exercise shares: the result object, the registry, safe calls and array comparisons.

An :class:`Exercise` knows the name of the function the student writes, its points, the notebook it
belongs to, a ``cases(rng)`` generator of seeded test inputs, the package's ``reference`` with the
student's signature, and a ``diagnose`` function that turns a mismatch into a hint. :func:`run_check`
calls the student's function on every case and compares; the first mismatch ends the check with a
message saying which case, what differs and a hint, never the expected code.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Seed of the cases every check draws (the same cases in the notebook and in the grader).
CASE_SEED = 20_231


@dataclass
class Result:
    """The outcome of one check.

    Attributes
    ----------
    exercise : str
        The exercise's id, e.g. ``'01.perlin_octave'``.
    passed : bool
        True when every case agreed with the reference.
    points : int
        ``max_points`` when passed, else 0 (all or nothing).
    max_points : int
    message : str
        One line (or a few) for the student: what was checked, what differs, a hint.
    """

    exercise: str
    passed: bool
    points: int
    max_points: int
    message: str

    def __repr__(self) -> str:
        mark = "passed" if self.passed else "not yet"
        return f"[{self.exercise}: {mark}, {self.points}/{self.max_points} points] {self.message}"

    def _repr_pretty_(self, printer, cycle) -> None:  # IPython's display of the last expression
        printer.text(repr(self))

    def raise_if_failed(self) -> Result:
        """Raise ``AssertionError`` with the message unless the check passed; return self."""
        if not self.passed:
            raise AssertionError(repr(self))
        return self


class Mismatch(Exception):
    """Raised inside a comparison: ``str(err)`` says what differs (no hint yet)."""


class NotSolved(Exception):
    """The student's function raised ``NotImplementedError`` (the student version's placeholder)."""


@dataclass
class Exercise:
    """One exercise: the function a student writes, how it is checked, and what it is worth.

    Attributes
    ----------
    name : str
        The function's name in the notebook (also the short id, unique over all notebooks).
    notebook : str
        Stem of its notebook, e.g. ``'01_noise'``.
    points : int
    title : str
        What the function does, in a few words.
    reference : callable
        The package's implementation with the student's signature (imported at call time).
    cases : callable
        ``cases(rng) -> list of dict``: keyword arguments of each case (``'_label'`` describes it).
    compare : callable
        ``compare(got, want, case)``: raises :class:`Mismatch` describing the difference.
    diagnose : callable
        ``diagnose(got, want, case) -> str``: a hint for a known mistake, or ``''``.
    expected : callable or None
        ``expected(case) -> want``; None calls ``reference`` on the case's arguments. Keys of a case that
        start with ``_`` are hidden from the student's function (e.g. the room a ray is cast in).
    """

    name: str
    notebook: str
    points: int
    title: str
    reference: Callable
    cases: Callable
    compare: Callable
    diagnose: Callable = field(default=lambda got, want, case: "")
    expected: Callable | None = None

    def want(self, case: dict):
        """The package's answer for one case."""
        if self.expected is not None:
            return self.expected(case)
        return self.reference(**student_arguments(case))

    @property
    def id(self) -> str:
        return f"{self.notebook[:2]}.{self.name}"


REGISTRY: dict[str, Exercise] = {}


def register(exercise: Exercise) -> Exercise:
    if exercise.name in REGISTRY:
        raise ValueError(f"exercise {exercise.name!r} is registered twice")
    REGISTRY[exercise.name] = exercise
    return exercise


def student_arguments(case: dict) -> dict:
    """The keyword arguments a student's function gets for ``case``: its keys without ``_``, arrays copied."""
    return {
        k: (v.copy() if isinstance(v, np.ndarray) else v)
        for k, v in case.items()
        if not k.startswith("_")
    }


def call_student(fn: Callable, case: dict) -> Any:
    """Call ``fn`` on a copy of the case's arguments; NotImplementedError becomes :class:`NotSolved`."""
    try:
        return fn(**student_arguments(case))
    except NotImplementedError as err:
        raise NotSolved(str(err)) from None


@dataclass
class Outcome:
    """What a student's function did on one case: returned ``value``, or raised (``error`` says what).

    ``not_solved`` is True when it raised ``NotImplementedError`` (the student version's placeholder).
    The grader's child process reports these as plain data; :func:`judge` turns them into a :class:`Result`.
    """

    value: Any = None
    error: str | None = (
        None  # what went wrong, as a verb phrase: 'raised ValueError: ...'; 'returned a set, ...'
    )
    not_solved: bool = False


def outcome_of(fn: Callable, case: dict) -> Outcome:
    """Call ``fn`` on one case (:func:`call_student`); an exception becomes an :class:`Outcome` with its line."""
    try:
        return Outcome(value=call_student(fn, case))
    except NotSolved:
        return Outcome(not_solved=True)
    except Exception as err:  # the student's bug: report it, do not crash the notebook
        return Outcome(error=describe_error(err))


def describe_error(err: BaseException) -> str:
    """``'raised ValueError: message (line 3: the line)'``: an exception in a few words, where it was raised."""
    frames = traceback.extract_tb(err.__traceback__)
    where = f" (line {frames[-1].lineno}: {frames[-1].line!s})" if frames else ""
    return f"raised {type(err).__name__}: {err}{where}"


def run_check(exercise: Exercise, fn: Callable, seed: int = CASE_SEED) -> Result:
    """Check ``fn`` against ``exercise.reference`` on the exercise's seeded cases.

    Parameters
    ----------
    exercise : Exercise
    fn : callable with the exercise's signature
    seed : int
        Seed of the random cases (the default is the one the notebooks show; the grader draws its own).

    Returns
    -------
    Result
        Never raises for a wrong, unfinished or crashing student function: the message says what happened.
    """
    if not callable(fn):
        return Result(
            exercise.id,
            False,
            0,
            exercise.points,
            f"{exercise.name}: expected a function, got {type(fn).__name__}",
        )
    cases = exercise.cases(np.random.default_rng(seed))
    return judge(exercise, cases, (outcome_of(fn, case) for case in cases))


def judge(exercise: Exercise, cases: list, outcomes, wants: list | None = None) -> Result:
    """The :class:`Result` of a student's ``outcomes`` (one :class:`Outcome` per case, in order; may be lazy).

    ``wants`` are the package's answers (computed here when None). The first case that is missing,
    unsolved, raised or differs ends the check with its message. This runs in the grader's own process.
    """
    head = exercise.name

    def fail(message: str) -> Result:
        return Result(exercise.id, False, 0, exercise.points, message)

    outcomes = iter(outcomes)
    for number, case in enumerate(cases, start=1):
        where = f"case {number} of {len(cases)} ({case.get('_label', '')})"
        want = exercise.want(case) if wants is None else wants[number - 1]
        got = next(outcomes, None)
        if got is None:
            return fail(f"{head} gave no answer on {where}")
        if got.not_solved:
            return fail(
                f"{head} is not solved yet: it still raises NotImplementedError. Replace the placeholder "
                f"with your code and run the cell again."
            )
        if got.error is not None:
            return fail(f"{head} {got.error} on {where}")
        try:
            exercise.compare(got.value, want, case)
        except Mismatch as err:
            hint = ""
            try:
                hint = exercise.diagnose(got.value, want, case)
            except Exception:  # a diagnosis that cannot run on odd output gives no hint
                hint = ""
            return fail(
                f"{head} differs from ptzlab's on {where}: {err}."
                + (f" Hint: {hint}" if hint else "")
            )
        except Exception as err:  # a comparison that cannot read odd output: a mismatch too
            return fail(
                f"{head} differs from ptzlab's on {where}: its result could not be compared "
                f"({type(err).__name__})."
            )
    return Result(
        exercise.id,
        True,
        exercise.points,
        exercise.points,
        f"{head}: all {len(cases)} cases agree with ptzlab's implementation.",
    )


# ------------------------------------------------------------------------------------------- comparisons
def as_array(got, name: str = "your result", dtype=np.float64) -> np.ndarray:
    """``got`` as a NumPy array (tensors and lists accepted); :class:`Mismatch` if it is not of the stated type.

    With a float ``dtype`` (the default) only integers and floats are numbers: booleans and text
    (``True``, ``"0.5"``) are refused, not converted. With ``dtype=None`` booleans pass too (for the
    exercises whose answers are True / False); text, objects and other kinds never do.
    """
    if hasattr(got, "detach"):
        got = got.detach().cpu().numpy()
    try:
        arr = np.asarray(got)
    except (TypeError, ValueError) as err:
        raise Mismatch(f"{name} is not an array of numbers ({type(got).__name__}: {err})") from None
    allowed = "iuf" if dtype is not None and np.dtype(dtype).kind == "f" else "biuf"
    if "b" not in allowed and arr.dtype.kind != "b" and _holds_bool_or_text(got):
        raise Mismatch(f"{name} holds booleans or text among its numbers ({type(got).__name__})")
    if arr.dtype.kind not in allowed:
        what = {"b": "booleans", "U": "text", "S": "bytes", "O": "Python objects"}.get(
            arr.dtype.kind, str(arr.dtype)
        )
        raise Mismatch(
            f"{name} holds {what}, not numbers ({type(got).__name__} of dtype {arr.dtype})"
        )
    if dtype is not None:
        arr = arr.astype(dtype)
    return arr


def _holds_bool_or_text(value, depth: int = 0) -> bool:
    """Whether a list or tuple (nested) holds a bool or a text that NumPy would turn into a number."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        return True
    if isinstance(value, (list, tuple)) and depth < 32:
        return any(_holds_bool_or_text(v, depth + 1) for v in value)
    return False


def compare_arrays(
    got,
    want,
    atol: float = 1e-6,
    rtol: float = 0.0,
    what: str = "value",
    index_names: tuple[str, ...] = (),
) -> None:
    """Raise :class:`Mismatch` unless ``got`` has ``want``'s shape and agrees within ``atol + rtol |want|``.

    The message gives the shape problem, or the number of entries off, the largest difference and where
    it is (using ``index_names`` for the axes), never the whole expected array.
    """
    want = np.asarray(want, dtype=np.float64)
    got = as_array(got)
    if got.shape != want.shape:
        raise Mismatch(f"shape {got.shape}, expected {want.shape}")
    if not np.isfinite(got).all() and np.isfinite(want).all():
        bad = np.argwhere(~np.isfinite(got))[0]
        raise Mismatch(
            f"your result has NaN or infinite entries (the first at {_where(bad, index_names)})"
        )
    diff = np.abs(got - want)
    off = diff > atol + rtol * np.abs(want)
    if off.any():
        worst = np.unravel_index(np.argmax(np.where(off, diff, -1.0)), diff.shape)
        raise Mismatch(
            f"{int(off.sum())} of {off.size} {what}s are off, the largest by {diff[worst]:.4g} "
            f"(you gave {got[worst]:.6g} at {_where(worst, index_names)})"
        )


def _where(index, names) -> str:
    index = tuple(int(i) for i in index)
    if not index:
        return "the only entry"
    if names and len(names) == len(index):
        return ", ".join(f"{n} {i}" for n, i in zip(names, index))
    return f"index {index}"


def close(a, b, atol: float = 1e-6) -> bool:
    """True when two arrays have one shape and agree within ``atol`` (used by the diagnoses)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= atol))
