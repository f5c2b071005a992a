"""The noise generators' shared rules: argument checks, the periods rule, per-image random streams.

Every generator of :mod:`ptzlab.noise.fields` (and :mod:`ptzlab.noise.drawn`) checks its arguments here and draws
image ``i`` of a call from ``image_rng(seed, first_index + i, STREAM[kind])``, so a data set built in chunks
is byte-identical to one built in one call.
"""

from __future__ import annotations

from numbers import Integral

import numpy as np

KINDS = ("gaussian", "perlin", "fractal", "shapes", "dead_leaves", "spectral", "tiled")
PAPER_PERIODS = (2, 4, 8)
PAPER_OCTAVES = (1, 2, 3, 4, 5)
MODES = ("clip", "minmax")
# largest image side the generators make (the paper's scale is 256; beyond this, memory runs out first)
MAX_SIZE = 4096


# ----------------------------------------------------------------------------------------------
# validation
# ----------------------------------------------------------------------------------------------
def check_int(value, name: str, minimum: int = 1) -> int:
    """``value`` as an int, or ValueError naming ``name`` where it is not an integer >= ``minimum`` (bools refused).

    Lesson 1.
    """
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_common(count, size, seed, first_index=0) -> tuple[int, int, int, int]:
    """The generators' shared arguments checked (:func:`check_int`): ``count`` >= 1, ``1 <= size <=
    MAX_SIZE``, ``seed`` and ``first_index`` >= 0; returns them as ints. Lesson 1."""
    size = check_int(size, "size", 1)
    if size > MAX_SIZE:
        raise ValueError(
            f"size must be at most {MAX_SIZE} pixels (one {MAX_SIZE}² RGB image is "
            f"{3 * MAX_SIZE**2 / 1e6:.0f} MB, its float temporaries several times that), got {size}"
        )
    return (
        check_int(count, "count", 1),
        size,
        check_int(seed, "seed", 0),
        check_int(first_index, "first_index", 0),
    )


def int_choices(value, name: str, default: tuple[int, ...], minimum: int = 1) -> tuple[int, ...]:
    """None -> the paper's choices; an int -> that value; a non-empty sequence -> choose among them.

    Lesson 1.
    """
    if value is None:
        return default
    if isinstance(value, (Integral,)) and not isinstance(value, bool):
        return (check_int(value, name, minimum),)
    try:
        values = tuple(value)
    except TypeError:
        raise ValueError(
            f"{name} must be None, an integer or a sequence of integers, got {value!r}"
        ) from None
    if not values:
        raise ValueError(f"{name} must not be an empty sequence")
    return tuple(check_int(v, name, minimum) for v in values)


def check_mode(mode) -> tuple[str, ...]:
    """The modes to choose among: ``MODES`` for None, else ``(mode,)``; ValueError unless it is one of
    them ('clip', 'minmax'). Lesson 1 §2.
    """
    if mode is None:
        return MODES
    if mode not in MODES:
        raise ValueError(f"mode must be None, 'clip' or 'minmax', got {mode!r}")
    return (mode,)


def check_periods(size: int, periods, octaves=1, lacunarity: int = 2) -> None:
    """Raise ValueError unless ``period * lacunarity**k`` divides ``size`` for every octave ``k`` and
    ``period < size``. Lesson 1 §3.

    Perlin noise is zero at its lattice nodes, so a period equal to the side (a node on every pixel)
    would give all-zero images: the period must divide the side and be at most ``size / 2``. Finer
    octaves of a fractal that reach one node per pixel add exactly zero and are skipped.

    Parameters
    ----------
    size : int
        Image side S in pixels.
    periods, octaves : int or sequence of int
        Every combination is checked (the largest octave count decides).
    lacunarity : int
        Frequency factor between octaves.
    """
    periods = int_choices(periods, "periods", PAPER_PERIODS)
    octaves = int_choices(octaves, "octaves", PAPER_OCTAVES)
    top = max(octaves)
    for period in periods:
        if period >= size:
            raise ValueError(
                f"periods={period} at size={size}: with a lattice node on every pixel Perlin noise is exactly "
                f"zero (it vanishes at its nodes), so every image would be blank; periods must divide the "
                f"side and be at most size/2 = {size / 2:g}"
            )
        for k in range(top):
            cells = period * lacunarity**k
            if size % cells:
                raise ValueError(
                    f"periods={period} with octaves={top} and lacunarity={lacunarity} needs the side to be a "
                    f"multiple of {period}*{lacunarity}**{k}={cells} (octave {k + 1}), but size={size}; "
                    "the periods must divide the side at every octave"
                )


# ----------------------------------------------------------------------------------------------
# seeding
# ----------------------------------------------------------------------------------------------
def image_rng(seed: int, index: int, stream: int) -> np.random.Generator:
    """The random stream of image ``index`` of a ``seed``; ``stream`` separates the kinds.

    Lesson 1.
    """
    return np.random.default_rng([seed, index, stream])


STREAM = {kind: number for number, kind in enumerate(KINDS, start=1)}
