"""Drawn noise: random shapes on white (the paper's shapes sets) and dead leaves (occluding discs).

Both return ``uint8`` arrays ``(N, S, S, 3)``, deterministic per ``(seed, first_index + i)`` like every
generator of :mod:`ptzlab.noise.fields`, which re-exports them (``ptzlab.noise.fields.shapes``, ``ptzlab.noise.fields.dead_leaves``).
"""

from __future__ import annotations

import math
from numbers import Real

import numpy as np

from ptzlab.noise.checks import STREAM, check_common, check_int, image_rng

# ----------------------------------------------------------------------------------------------
# random shapes
# ----------------------------------------------------------------------------------------------
SHAPE_SETTINGS = {
    # overlapping: (min count, max count, min size, max size) at S = 256, as in the paper's code
    True: (80, 100, 20, 50),
    False: (60, 80, 10, 30),
}
SHAPE_TYPES = ("rectangle", "ellipse", "triangle")


def _draw_shape(
    canvas: np.ndarray, kind: str, x0: int, y0: int, w: int, h: int, color, rng
) -> None:
    """Fill one shape whose bounding box is (x0, y0, w, h) on ``canvas`` (S, S, 3) uint8 in place."""
    import cv2

    if kind == "rectangle":
        cv2.rectangle(canvas, (x0, y0), (x0 + w - 1, y0 + h - 1), color, thickness=-1)
    elif kind == "ellipse":
        cv2.ellipse(
            canvas,
            (x0 + w // 2, y0 + h // 2),
            (max(w // 2, 1), max(h // 2, 1)),
            0.0,
            0.0,
            360.0,
            color,
            thickness=-1,
        )
    else:
        apex = x0 + int(rng.integers(w))
        pts = np.array([[x0, y0 + h - 1], [x0 + w - 1, y0 + h - 1], [apex, y0]], dtype=np.int32)
        cv2.fillPoly(canvas, [pts], color)


def shapes(
    count: int,
    size: int,
    overlapping=None,
    seed: int = 0,
    *,
    first_index: int = 0,
    max_trials: int = 100,
) -> np.ndarray:
    """Random rectangles, ellipses and triangles of random colour on a white background.
    Lesson 1 §4.

    Overlapping images draw 80-100 shapes of 20-50 px (at S=256) that may occlude each other;
    non-overlapping images place 60-80 shapes of 10-30 px whose bounding boxes never overlap (each shape
    gets up to ``max_trials`` positions; a shape that finds no free place is skipped, as in
    ``skimage.draw.random_shapes`` that the paper used). Sizes scale with S/256 (at least 2 px).
    Each channel's intensity is uniform in 0-255.

    Parameters
    ----------
    count, size : int > 0
    overlapping : None or bool
        None draws per image 50/50.
    seed : int >= 0
    first_index : int >= 0
        As in :func:`fractal`.
    max_trials : int > 0
        Placement attempts per shape in the non-overlapping case.

    Returns
    -------
    np.ndarray uint8 (N, S, S, 3)
    """
    count, size, seed, first_index = check_common(count, size, seed, first_index)
    if overlapping is not None and not isinstance(overlapping, (bool, np.bool_)):
        raise ValueError(f"overlapping must be None, True or False, got {overlapping!r}")
    max_trials = check_int(max_trials, "max_trials", 1)
    if size < 4:
        raise ValueError(f"shapes need size >= 4 pixels, got size={size}")
    scale = size / 256.0
    out = np.full((count, size, size, 3), 255, dtype=np.uint8)
    for i in range(count):
        rng = image_rng(seed, first_index + i, STREAM["shapes"])
        overlap = bool(rng.integers(2)) if overlapping is None else bool(overlapping)
        n_min, n_max, s_min, s_max = SHAPE_SETTINGS[overlap]
        s_lo = max(2, round(s_min * scale))
        s_hi = min(size, max(s_lo, round(s_max * scale)))
        n = int(rng.integers(n_min, n_max + 1))
        kinds = rng.integers(len(SHAPE_TYPES), size=n)
        dims = rng.integers(s_lo, s_hi + 1, size=(n, 2))  # (w, h)
        colors = rng.integers(0, 256, size=(n, 3))
        canvas = out[i]
        occupied = None if overlap else np.zeros((size, size), dtype=bool)
        for j in range(n):
            w, h = int(dims[j, 0]), int(dims[j, 1])
            color = tuple(int(c) for c in colors[j])
            if overlap:
                x0, y0 = (int(v) for v in rng.integers(0, [size - w + 1, size - h + 1]))
            else:
                xs = rng.integers(0, size - w + 1, size=max_trials)
                ys = rng.integers(0, size - h + 1, size=max_trials)
                for x0, y0 in zip(xs.tolist(), ys.tolist()):
                    if not occupied[y0 : y0 + h, x0 : x0 + w].any():
                        break
                else:
                    continue
                occupied[y0 : y0 + h, x0 : x0 + w] = True
            _draw_shape(canvas, SHAPE_TYPES[kinds[j]], x0, y0, w, h, color, rng)
    return out


# ----------------------------------------------------------------------------------------------
# dead leaves
# ----------------------------------------------------------------------------------------------
def dead_leaves_radii(
    count: int, r_min: float, r_max: float, rng: np.random.Generator
) -> np.ndarray:
    """Radii with density ∝ r^-3 on [r_min, r_max] (scale-invariant), float64 (count,).

    Lesson 1 §5.
    """
    a, b = r_min**-2.0, r_max**-2.0
    return (a - rng.random(count) * (a - b)) ** -0.5


def dead_leaves(
    count: int, size: int, seed: int = 0, *, first_index: int = 0, coverage: float = 0.99
) -> np.ndarray:
    """Dead-leaves images: opaque discs of random colour, radii ∝ r^-3 from S/64 to S/4, stacked.
    Lesson 1 §5.

    Discs are drawn back to front until, in expectation, ``coverage`` of the image is covered (any
    uncovered pixel shows a random background colour). The r^-3 law makes the image statistically
    scale-invariant, one of the properties of natural images.

    Parameters
    ----------
    count, size : int > 0
    seed, first_index : int >= 0
    coverage : float in (0, 1)
        Expected covered fraction; sets the number of discs.

    Returns
    -------
    np.ndarray uint8 (N, S, S, 3)
    """
    import cv2

    count, size, seed, first_index = check_common(count, size, seed, first_index)
    if not (isinstance(coverage, Real) and 0 < coverage < 1):
        raise ValueError(f"coverage must be a number in (0, 1), got {coverage!r}")
    r_min, r_max = max(1.0, size / 64), max(1.0, size / 4)
    if r_max > r_min:
        mean_r2 = 2 * math.log(r_max / r_min) / (r_min**-2 - r_max**-2)
    else:
        mean_r2 = r_min**2
    n = math.ceil(-math.log(1 - coverage) * size * size / (math.pi * mean_r2))
    out = np.empty((count, size, size, 3), dtype=np.uint8)
    for i in range(count):
        rng = image_rng(seed, first_index + i, STREAM["dead_leaves"])
        canvas = out[i]
        canvas[:] = rng.integers(0, 256, size=3, dtype=np.uint8)
        radii = np.maximum(1, np.rint(dead_leaves_radii(n, r_min, r_max, rng))).astype(int).tolist()
        centres = rng.integers(0, size, size=(n, 2)).tolist()
        colors = rng.integers(0, 256, size=(n, 3)).tolist()
        for (cx, cy), r, color in zip(centres, radii, colors):
            cv2.circle(canvas, (cx, cy), r, color, thickness=-1)
    return out
