"""Bad input from the user: :class:`InputError`, which ``python -m ptzlab`` prints as one line (exit status 2),
``argparse`` errors in the same one-line form, and the ``argparse`` number types that name what they expected."""

from __future__ import annotations

import contextlib


class InputError(ValueError):
    """A bad argument, file or folder given by the user (not a bug in ptzlab).

    ``python -m ptzlab`` prints these (and their subclasses, such as
    :class:`ptzlab.base.checkpoints.CheckpointError`) as one line ``python -m ptzlab <command>: error: ...`` and exits
    with status 2, as ``argparse`` does for a bad option; every other exception keeps its traceback.
    """


def _one_line_error(parser, message: str):
    """``argparse.ArgumentParser.error`` without the usage block: ``<prog>: error: <message> (see <prog> --help)``
    on stderr, exit status 2."""
    message = " ".join(str(message).split())
    parser.exit(2, f"{parser.prog}: error: {message} (see {parser.prog} --help)\n")


@contextlib.contextmanager
def one_line_parser_errors():
    """Within the block, every ``argparse`` parser reports a bad option or value in one line (exit 2)
    instead of its usage block followed by the reason; restored afterwards.

    ``python -m ptzlab`` runs each command inside it, so the commands' own parsers need no subclass.
    """
    import argparse

    saved = argparse.ArgumentParser.error
    argparse.ArgumentParser.error = _one_line_error
    try:
        yield
    finally:
        argparse.ArgumentParser.error = saved


def _number_type(kind, name: str, lower, inclusive: bool, upper=None):
    """An ``argparse`` ``type=`` callable: parse with ``kind`` and check ``value >(=) lower`` (and
    ``value <= upper`` when given)."""
    import argparse
    import math

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {name}, got {text!r}") from None
        if kind is float and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected {name}, got {text!r}")
        if (
            value < lower
            or (not inclusive and value == lower)
            or (upper is not None and value > upper)
        ):
            raise argparse.ArgumentTypeError(f"expected {name}, got {text!r}")
        return value

    parse.__name__ = name.replace(" ", "_")  # argparse names the type in its messages
    return parse


positive_int = _number_type(int, "a positive integer (>= 1)", 1, True)
"""``argparse`` type: an int >= 1 (``--batch-size``, ``--steps``, ``--count`` ...)."""
non_negative_int = _number_type(int, "an integer >= 0", 0, True)
"""``argparse`` type: an int >= 0 (``--seed``)."""
positive_float = _number_type(float, "a finite number > 0", 0.0, False)
"""``argparse`` type: a finite float > 0 (``--minutes``, ``--lr``, ``--checkpoint-minutes`` ...)."""
non_negative_float = _number_type(float, "a finite number >= 0", 0.0, True)
"""``argparse`` type: a finite float >= 0."""


def int_in(low: int, high: int):
    """``argparse`` type: an int in [``low``, ``high``] (counts and sizes with a sane ceiling)."""
    return _number_type(int, f"an integer in [{low}, {high}]", low, True, high)


def float_in(low: float, high: float, low_inclusive: bool = False):
    """``argparse`` type: a finite float in (``low``, ``high``] (``[low, high]`` with ``low_inclusive``)."""
    bracket = "[" if low_inclusive else "("
    return _number_type(float, f"a number in {bracket}{low:g}, {high:g}]", low, low_inclusive, high)


MAX_THREADS = 1024
thread_count = int_in(1, MAX_THREADS)
"""``argparse`` type: torch CPU threads, an int in [1, 1024] (``--threads``)."""
MAX_SECONDS = 24 * 3600.0
seconds_budget = float_in(0.0, MAX_SECONDS)
"""``argparse`` type: a time budget in seconds, a finite float in (0, 86400] (``bench --seconds``)."""
MAX_SEED = 2**32 - 1
seed_value = int_in(0, MAX_SEED)
"""``argparse`` type: a random seed, an int in [0, 2**32 - 1] (``--seed``)."""
MAX_MINUTES = 7 * 24 * 60.0
minutes_budget = float_in(0.0, MAX_MINUTES)
"""``argparse`` type: a time budget in minutes, a finite float in (0, 10080] (a week: ``--minutes``)."""
MAX_STEPS = 10**9
step_count = int_in(1, MAX_STEPS)
"""``argparse`` type: a step budget, an int in [1, 10**9] (``--steps``)."""


# ------------------------------------------------------------------------------------------- .npy files
def npy_header(path) -> tuple[tuple, object, int] | None:
    """(shape, dtype, data offset) from the header of ``.npy`` file ``path``, read without loading the array;
    None when it is not a ``.npy`` file (text, empty, a truncated header)."""
    import numpy as np

    try:
        with open(path, "rb") as fh:
            fmt = np.lib.format
            read = (
                fmt.read_array_header_1_0
                if fmt.read_magic(fh) == (1, 0)
                else fmt.read_array_header_2_0
            )
            shape, _, dtype = read(fh)
            return tuple(shape), dtype, fh.tell()
    except (OSError, ValueError, EOFError):
        return None


def read_images_file(path, crop_size: int, what: str = "--images"):
    """The images of a ``.npy`` file given on the command line: uint8 (N, S, S, 3), N >= 1, S >= 2 * ``crop_size``.

    The file's header is checked first (:func:`npy_header`: shape, dtype, the size it implies), then the
    array is read, without pickle. A file that is not a regular file, not ``.npy`` (text, truncated, empty),
    of another dtype (float32, objects) or shape is an :class:`InputError` naming ``what``, the file and the
    problem, before any work.
    """
    import os
    import stat
    from pathlib import Path

    import numpy as np

    name = f"{what} {str(path)!r}"
    try:
        info = os.stat(path)
    except OSError as exc:
        raise InputError(f"{name} cannot be read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(info.st_mode) or Path(path).resolve().is_relative_to("/proc"):
        raise InputError(f"{name} is not a regular .npy file")
    header = npy_header(path)
    if header is None:
        raise InputError(f"{name} is not a .npy array file")
    shape, dtype, offset = header
    if dtype != np.uint8:
        raise InputError(f"{name} holds {dtype} values; it must hold uint8 images (N, S, S, 3)")
    if len(shape) != 4 or shape[3] != 3 or shape[0] < 1 or shape[1] != shape[2]:
        raise InputError(
            f"{name} has shape {tuple(shape)}; it must hold uint8 images (N, S, S, 3) with N >= 1"
        )
    if shape[1] < 2 * crop_size:
        raise InputError(
            f"{name} holds {shape[1]}x{shape[2]} images, smaller than 2C = {2 * crop_size} for "
            f"crop size {crop_size}"
        )
    if info.st_size < offset + int(np.prod(shape)):
        raise InputError(
            f"{name} is truncated: its header promises {int(np.prod(shape)):,} bytes of images, "
            f"the file holds {info.st_size - offset:,}"
        )
    try:
        return np.ascontiguousarray(np.load(path, allow_pickle=False))
    except (OSError, ValueError, EOFError) as exc:
        raise InputError(f"{name} cannot be read as images ({exc})") from None
