"""``python -m ptzlab <command> …``: one entry point; each command lives in the module of its idea.

Every command module exposes ``cli(argv: list[str]) -> int`` that parses its own arguments, so that
``python -m ptzlab noise --help`` shows that command's options.

A bad input - an :class:`ptzlab.base.inputs.InputError` such as a missing or corrupt checkpoint
(:class:`ptzlab.base.checkpoints.CheckpointError`), an unknown data set or row, an unwritable output path, a
full disk (:class:`ptzlab.base.output_files.OutOfSpace`), an output another run is writing
(:class:`ptzlab.base.output_files.OutputBusy`) - and every ``argparse`` error (a bad option or value) is printed
as one line ``python -m ptzlab <command>: error: ...`` on stderr with exit status 2, without the usage block
(:func:`ptzlab.base.inputs.one_line_parser_errors`). Ctrl-C (SIGINT) and SIGTERM stop a command with one line
saying what was kept (training saves its state: the same command resumes) and exit status 130 / 143; a
closed pipe (``--help | head``) ends it quietly. Any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import importlib
import signal
import sys

from ptzlab.base.inputs import InputError, one_line_parser_errors
from ptzlab.base.output_files import (
    Interrupted,
    OutOfSpace,
    full_disk_notes,
    release_claimed_outputs,
)

# command -> (module, one-line help)
COMMANDS = {
    "noise": ("ptzlab.data.image_folders", "write a noise data set as PNG files + manifest"),
    "bench": (
        "ptzlab.bench",
        "benchmarks: noise | crops | augment | render | motion_pairs | collect | navigate | train | threads | notebooks",
    ),
    "train": ("ptzlab.training.train", "train one PTZ encoder (with or without the curriculum)"),
    "table1": ("ptzlab.paper.table1", "train/evaluate the Table 1 encoders on photos and rooms"),
    "collect": ("ptzlab.world.explore", "collect exploration data sets D_2k, D_30k, D_60k"),
    "fig4": ("ptzlab.paper.fig4.driver", "train/evaluate the Figure 4 navigation policies"),
    "reproduce": ("ptzlab.paper.reproduce", "the whole paper in one resumable command"),
    "exercises": (
        "ptzlab.exercises.cli",
        "exercises: build the student notebooks, grade submissions (or on Gradescope)",
    ),
    "notebooks": (
        "ptzlab.course.notebook_html",
        "execute the notebooks into a static HTML rendering (--html OUTDIR)",
    ),
    "lab": (
        "ptzlab.course.lab",
        "open the notebooks in JupyterLab (adds --allow-root when run as root)",
    ),
}


def usage() -> str:
    lines = ["usage: python -m ptzlab <command> [options]", "", "commands:"]
    lines += [f"  {name:<10} {text}" for name, (_, text) in COMMANDS.items()]
    lines += ["", "python -m ptzlab <command> --help shows a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in {"-h", "--help", "help"}:
        try:
            print(usage(), flush=True)
        except BrokenPipeError:
            _silence_stdout()
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(
            f"python -m ptzlab: error: unknown command {name!r} (one of {', '.join(COMMANDS)}; "
            "python -m ptzlab --help lists them)",
            file=sys.stderr,
        )
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    previous = _raise_on_sigterm()
    try:
        with one_line_parser_errors():
            return int(module.cli(rest) or 0)
    except InputError as err:
        notes = full_disk_notes() if isinstance(err, OutOfSpace) else []
        print(
            f"python -m ptzlab {name}: error: {one_line('; '.join([str(err), *notes]))}",
            file=sys.stderr,
        )
        return 2
    except (
        KeyboardInterrupt
    ) as exc:  # Ctrl-C, or SIGTERM (Interrupted): one line, what was kept, 128 + signal
        signum = getattr(exc, "signum", signal.SIGINT)
        note = (
            getattr(exc, "note", "")
            or "every output is as it was or whole (files are replaced whole or not at all)"
        )
        print(
            f"python -m ptzlab {name}: interrupted ({signal.Signals(signum).name}); {one_line(note)}",
            file=sys.stderr,
        )
        return 128 + int(signum)
    except BrokenPipeError:  # `... --help | head`: the reader left; say nothing more
        _silence_stdout()
        return 128 + int(signal.SIGPIPE)
    finally:
        release_claimed_outputs()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _raise_on_sigterm():
    """Make SIGTERM raise :class:`ptzlab.base.output_files.Interrupted` (as Ctrl-C raises KeyboardInterrupt), so
    that a command stopped either way cleans up and says what it kept; returns the previous handler (None
    where it cannot be set: not the main thread)."""

    def handler(signum, _frame):
        raise Interrupted(signum)

    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:
        return None


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush to a closed pipe stays quiet."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def one_line(text: str) -> str:
    """``text`` with its line breaks folded into spaces (an error message is one line)."""
    return " ".join(text.split())
