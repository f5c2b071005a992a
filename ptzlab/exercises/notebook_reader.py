"""Read submitted notebooks in a child process of capped memory and time (the grader never parses them itself).

Started by :mod:`ptzlab.exercises.submissions` as ``python -I notebook_reader.py``; standard library only,
plus ``notebooks.py`` beside it. Before reading anything it lowers its own limits (address space
:data:`MEMORY_BYTES`, CPU :data:`CPU_SECONDS`). stdin: one JSON line ``{"lessons": {exercise: lesson},
"names": [file name, ...], "sizes": [bytes, ...]}``, then the notebooks' bytes one after the other. stdout:
one JSON list, per notebook ``{"lesson", "note", "cells", "error"}``: the lesson it belongs to ('01' ... or
None), a note for the student, its exercise cells as ``[index, source]`` and why it is not a notebook
(or None). A notebook that exhausts the memory costs only itself (its error says so).
"""

import json
import os
import re
import resource
import sys
import types

MEMORY_BYTES = 1 << 30
CPU_SECONDS = 60
#: Largest exercise cell graded: an honest exercise is a few kilobytes.
MAX_CELL_CHARS = 1 << 20
DEF_LINE = re.compile(r"^def\s+([A-Za-z_]\w*)", re.MULTILINE)


def source_of(cell: dict) -> str:
    source = cell.get("source", "")
    if isinstance(source, list):
        source = "".join(s for s in source if isinstance(s, str))
    if not isinstance(source, str):
        raise TypeError("a cell's source is not text")
    return source


def read(name: str, data: bytes, lessons: dict, notebooks) -> dict:
    """One notebook's lesson, note and exercise cells (module docstring)."""
    try:
        nb = json.loads(data)
        cells = [
            (str(c.get("cell_type")), source_of(c)) for c in nb["cells"] if isinstance(c, dict)
        ]
    except (ValueError, RecursionError, KeyError, TypeError, MemoryError) as err:
        return {"error": f"{name} is not a notebook ({type(err).__name__}: {str(err)[:80]})"}
    del nb, data
    marked = [
        lessons[n]
        for n in (notebooks.exercise_name(s) for t, s in cells if t == "code")
        if n in lessons
    ]
    by_name = name[:2] if name[:2] in set(lessons.values()) else None
    most_marked = max(sorted(set(marked)), key=marked.count) if marked else None
    lesson = by_name or most_marked
    notes = []
    if by_name and marked and by_name not in marked:
        notes.append(f"{name} holds the exercises of lesson {most_marked}, not {by_name}")
    names = {n for n, the_lesson in lessons.items() if the_lesson == lesson}
    kept = []
    for index, (kind, source) in enumerate(cells):
        if kind == "code" and len(source) > MAX_CELL_CHARS:
            if notebooks.exercise_name(source) or names & set(DEF_LINE.findall(source)):
                notes.append(f"cell {index} is larger than {MAX_CELL_CHARS >> 20} MiB: not graded")
            kind = "too large"
        kept.append(types.SimpleNamespace(cell_type=kind, source=source))
    try:
        found = notebooks.exercise_cells(types.SimpleNamespace(cells=kept), names)
    except MemoryError:
        return {"error": f"{name} could not be read within {MEMORY_BYTES >> 20} MiB"}
    return {
        "lesson": lesson,
        "note": "; ".join(notes),
        "cells": [list(c) for c in found],
        "error": None,
    }


def main() -> int:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_BYTES, MEMORY_BYTES))
    resource.setrlimit(resource.RLIMIT_CPU, (CPU_SECONDS, CPU_SECONDS))
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import notebooks  # the standard-library-only module beside this file

    head = json.loads(sys.stdin.buffer.readline())
    answers = []
    for name, size in zip(head["names"], head["sizes"]):
        data = sys.stdin.buffer.read(size)
        try:
            answers.append(read(name, data, head["lessons"], notebooks))
        except MemoryError:
            answers.append({"error": f"{name} could not be read within {MEMORY_BYTES >> 20} MiB"})
        del data
    sys.stdout.write(json.dumps(answers))
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
