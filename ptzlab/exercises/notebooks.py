"""Student versions from the instructor's notebooks, and the exercise cells of a submitted notebook.

Markers (nbgrader's, so the notebooks also work with nbgrader's ``ClearSolutions``)::

    # EXERCISE perlin_octave
    def perlin_octave(angles, size):
        \"\"\"...\"\"\"
        ### BEGIN SOLUTION
        ...the instructor's code...
        ### END SOLUTION

``strip_solutions`` replaces every region from ``### BEGIN SOLUTION`` to ``### END SOLUTION`` (both
lines included) by nbgrader's placeholder at the marker's indentation::

        # YOUR CODE HERE
        raise NotImplementedError()

An exercise cell is a code cell whose first line is ``# EXERCISE <name>``; everything else of the
notebook (the check cells, the widgets, the figures) is copied unchanged.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

BEGIN, END = "### BEGIN SOLUTION", "### END SOLUTION"
PLACEHOLDER = ("# YOUR CODE HERE", "raise NotImplementedError()")
EXERCISE_LINE = re.compile(r"^#\s*EXERCISE\s+([A-Za-z_]\w*)")


class MarkerError(ValueError):
    """A solution region that is not closed, or an end marker without a beginning."""


def strip_solutions(source: str, where: str = "cell") -> str:
    """``source`` with each solution region replaced by the placeholder (see the module docstring)."""
    out, inside, indent = [], False, ""
    for number, line in enumerate(source.split("\n"), start=1):
        marker = line.strip()
        if marker == BEGIN:
            if inside:
                raise MarkerError(f"{where}, line {number}: {BEGIN} inside a solution region")
            inside, indent = True, line[: len(line) - len(line.lstrip())]
            out += [indent + text for text in PLACEHOLDER]
        elif marker == END:
            if not inside:
                raise MarkerError(f"{where}, line {number}: {END} without {BEGIN}")
            inside = False
        elif not inside:
            out.append(line)
    if inside:
        raise MarkerError(f"{where}: {BEGIN} is never closed by {END}")
    return "\n".join(out)


def has_solution(source: str) -> bool:
    return any(line.strip() == BEGIN for line in source.split("\n"))


def exercise_name(source: str) -> str | None:
    """The exercise a cell holds (its first line ``# EXERCISE <name>``), or None."""
    first = source.lstrip("\n").split("\n", 1)[0]
    match = EXERCISE_LINE.match(first)
    return match.group(1) if match else None


def student_notebook(nb, where: str = "notebook"):
    """A copy of the nbformat notebook ``nb`` with every solution region stripped."""
    import copy

    nb = copy.deepcopy(nb)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code" and has_solution(cell.source):
            cell.source = strip_solutions(cell.source, f"{where} cell {i}")
            cell.outputs, cell.execution_count = [], None
    return nb


def build(source_dir, out_dir) -> list[Path]:
    """Write the student version of every ``*.ipynb`` in ``source_dir`` into ``out_dir``.

    Parameters
    ----------
    source_dir, out_dir : path-like
        The instructor's notebooks; where the student versions go (created; must differ from the source).

    Returns
    -------
    list of Path
        The notebooks written, in name order.
    """
    import nbformat

    source_dir, out_dir = Path(source_dir), Path(out_dir)
    if out_dir.resolve() == source_dir.resolve():
        raise ValueError(
            f"the student versions would overwrite the instructor's notebooks in {source_dir}"
        )
    sources = sorted(source_dir.glob("*.ipynb"))
    if not sources:
        raise FileNotFoundError(f"no notebooks in {source_dir}")
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for path in sources:
        nb = student_notebook(nbformat.read(path, as_version=4), path.name)
        target = out_dir / path.name
        nbformat.write(nb, target)
        written.append(target)
    return written


def exercise_cells(nb, names) -> list[tuple[int, str]]:
    """The cells of ``nb`` that hold exercises: ``(index, source)`` in notebook order.

    A cell counts when its first line is ``# EXERCISE <name>``, or when it defines (at top level) a
    function called like one of ``names`` (a student who deleted the marker line is still graded).
    IPython magics and shell lines (``%``, ``!``) are dropped from the source.
    """
    names = set(names)
    found = []
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        source = "\n".join(
            line for line in cell.source.split("\n") if not line.lstrip().startswith(("%", "!"))
        )
        if exercise_name(source) is not None or names & _defined_functions(source):
            found.append((i, source))
    return found


def _defined_functions(source: str) -> set[str]:
    try:
        tree = ast.parse(source)
    except (
        SyntaxError,
        ValueError,
        RecursionError,
        MemoryError,
    ):  # null bytes, absurd nesting, huge cells
        return {m.group(1) for m in re.finditer(r"^def\s+([A-Za-z_]\w*)", source, re.M)}
    return {
        node.name for node in tree.body if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
    }
