"""Notebook 01's exercises: one octave of Perlin noise, the fractal sum of octaves, the map to grey levels.

References (imported at call time): ``ptzlab.noise.fields.fractal_fields`` (the batched Perlin / fractal kernel
behind ``noise.perlin`` and ``noise.fractal``) and ``ptzlab.noise.fields.to_grey_levels`` (their clip / min-max
map to [0, 255]).

Conventions the student functions follow (those of ``ptzlab.noise.fields``)
------------------------------------------------------------------
* An octave with ``c`` cells per side has ``(c + 1) x (c + 1)`` lattice nodes; ``angles[i, j]`` in [0, 1)
  is the gradient direction at row node ``i``, column node ``j`` as a fraction of a full turn; the
  gradient is ``(cos 2 pi a, sin 2 pi a)`` = (its component along rows, along columns).
* Pixel ``(r, q)`` of an ``S x S`` field sits at lattice coordinates ``(r c / S, q c / S)``.
* Each corner contributes its gradient dotted with the offset from the corner to the pixel, weighted by
  the fade ``f(u) = 6u^5 - 15u^4 + 10u^3`` of the pixel's offset ``u`` in the cell (``1 - f(u)`` towards
  the lower corner, ``f(u)`` towards the upper one) along rows times along columns; the sum is scaled
  by sqrt(2), which brings the field to about [-1, 1].
"""

from __future__ import annotations

import numpy as np

from ptzlab.exercises.checking import Exercise, Mismatch, as_array, close, compare_arrays, register
from ptzlab.exercises.plain_data import Table
from ptzlab.noise.fields import fractal_fields, to_grey_levels

NOTEBOOK = "01_noise"


def _kernel(grids, size: int, persistence: float = 0.5) -> np.ndarray:
    """The package's field for lattices ``grids`` (one (c_k + 1)^2 array per octave), float64 (S, S)."""
    import torch

    grids = [np.asarray(g, dtype=np.float32) for g in grids]
    period = grids[0].shape[0] - 1
    angles = [
        torch.from_numpy(np.ascontiguousarray(np.repeat(g[None, None], 3, axis=1))) for g in grids
    ]
    out = fractal_fields(
        angles, int(size), period, len(grids), float(persistence), 2, torch.device("cpu")
    )
    return out[0, :, :, 0].double().numpy()


# ------------------------------------------------------------------------------------------ perlin_octave
def reference_perlin_octave(angles, size):
    """The package's single Perlin octave: float64 (S, S) for ``angles`` (c + 1, c + 1) in [0, 1)."""
    return _kernel([angles], size)


def _octave_cases(rng):
    cases = []
    for size, cells in [(16, 2), (32, 4), (32, 8), (64, 4), (64, 16), (48, 3), (32, 2), (64, 8)]:
        angles = rng.random((cells + 1, cells + 1)).astype(np.float32)
        cases.append(
            {"angles": angles, "size": size, "_label": f"size {size}, {cells} cells per side"}
        )
    return cases


def _field_compare(got, want, case):
    compare_arrays(got, want, atol=2e-4, index_names=("row", "column"))


def _octave_diagnose(got, want, case):
    got = as_array(got)
    if got.shape != want.shape:
        return "the field is S x S: one value per pixel, with S = size."
    cells = case["angles"].shape[0] - 1
    step = case["size"] // cells
    if np.abs(got[::step, ::step]).max() > 1e-4:
        return (
            "Perlin noise is exactly zero on every lattice node (the offset to the own corner is zero "
            "there, the other corners have weight zero); yours is not: check the fade weights."
        )
    if close(got, want.T, 2e-4):
        return "rows and columns are swapped: angles[i, j] sits at row node i, column node j."
    ratio = float(np.sum(got * want) / max(np.sum(want * want), 1e-12))
    if abs(ratio - 1) > 1e-3 and close(got, ratio * want, 2e-4):
        return f"your field is {ratio:.3f} times the reference: check the overall scale the docstring asks for."
    if close(got, _swapped_components(case), 2e-4):
        return "the gradient's two components are swapped: cos goes with the row offset, sin with the column offset."
    if close(got, -want, 2e-4):
        return "the sign is flipped: the offset points from the corner to the pixel."
    return (
        "compare your value at one pixel inside the first cell by hand: the four corners' gradients dotted "
        "with the offsets, weighted by the fade of the position in the cell."
    )


def _swapped_components(case):
    angles = np.asarray(case["angles"], dtype=np.float64)
    return reference_perlin_octave(((0.25 - angles) % 1.0), case["size"])


register(
    Exercise(
        name="perlin_octave",
        notebook=NOTEBOOK,
        points=3,
        title="one octave of Perlin gradient noise",
        reference=reference_perlin_octave,
        cases=_octave_cases,
        compare=_field_compare,
        diagnose=_octave_diagnose,
    )
)


# ------------------------------------------------------------------------------------------ to_grey_levels
def reference_to_grey_levels(field, mode):
    """The package's map of a raw field (S, S, 3) to uint8 grey levels, ``mode`` 'clip' or 'minmax'."""
    import torch

    field = np.asarray(field, dtype=np.float32)
    levels = to_grey_levels(torch.from_numpy(field[None].copy()), np.array([mode == "clip"]))
    out = np.empty(field.shape, dtype=np.uint8)
    out[:] = levels[0]
    return out


def _grey_cases(rng):
    cases = []
    for k, (size, mode) in enumerate(
        [(16, "clip"), (16, "minmax"), (32, "clip"), (32, "minmax"), (24, "minmax"), (24, "clip")]
    ):
        field = (rng.normal(size=(size, size, 3)) * (0.6 + 0.3 * k)).astype(np.float32)
        field[..., 2] *= 0.5  # channels of different ranges: min-max is over the whole RGB image
        cases.append(
            {"field": field, "mode": mode, "_label": f"{size} x {size} x 3 field, mode {mode!r}"}
        )
    return cases


def _grey_compare(got, want, case):
    arr = as_array(got, dtype=None)
    if arr.shape != want.shape:
        raise Mismatch(f"shape {arr.shape}, expected {want.shape}")
    if arr.dtype != np.uint8:
        raise Mismatch(f"dtype {arr.dtype}, expected uint8 (grey levels 0-255)")
    diff = np.abs(arr.astype(np.int64) - want.astype(np.int64))
    # float32 against float64 arithmetic may flip a level exactly at an integer boundary: allow 1 in 200
    if diff.max() > 1 or (diff > 0).mean() > 0.005:
        worst = np.unravel_index(np.argmax(diff), diff.shape)
        raise Mismatch(
            f"{int((diff > 0).sum())} of {diff.size} grey levels are off, the largest by {diff.max()} "
            f"(you gave {arr[worst]} at row {worst[0]}, column {worst[1]}, channel {worst[2]})"
        )


def _grey_diagnose(got, want, case):
    arr = as_array(got)
    field = np.asarray(case["field"], dtype=np.float64)
    if case["mode"] == "minmax":
        per_channel = (field - field.min(axis=(0, 1))) / np.ptp(field, axis=(0, 1)) * 255
        if np.mean(np.abs(arr - np.floor(per_channel)) <= 1) > 0.99:
            return "min-max is taken over the whole RGB image (all three channels together), not per channel."
    diff = np.asarray(arr, np.float64) - np.asarray(want, np.float64)
    off = diff != 0
    # rounding instead of truncating: every level that is off is one too high (the share of such levels
    # depends on the field: in 'clip' mode most of it is clipped to 0 or 255 and matches either way)
    if off.mean() > 0.05 and np.mean(diff[off] == 1) > 0.95:
        return "many levels are one too high: how does the docstring turn the scaled values into integers?"
    if case["mode"] == "clip" and np.mean(arr == 0) < np.mean(want == 0) - 0.05:
        return "'clip' keeps [0, 1] of the raw field: values below 0 become black, above 1 white."
    if arr.max() <= 1.0:
        return "the result is grey levels 0-255, not a fraction."
    return ""


register(
    Exercise(
        name="to_grey_levels",
        notebook=NOTEBOOK,
        points=2,
        title="a raw field to grey levels (clip or min-max)",
        reference=reference_to_grey_levels,
        cases=_grey_cases,
        compare=_grey_compare,
        diagnose=_grey_diagnose,
    )
)


# ------------------------------------------------------------------------------------------ fractal_sum
def reference_fractal_sum(angle_grids, size, persistence=0.5, octave=None):
    """The package's fractal field: octave k (``angle_grids[k]``) weighted by ``persistence ** k``.

    ``octave`` is accepted for the student's signature and ignored (the package uses its own kernel).
    """
    return _kernel(angle_grids, size, persistence)


def _fractal_cases(rng):
    cases = []
    for size, period, octaves, persistence in [
        (32, 2, 1, 0.5),
        (32, 2, 3, 0.5),
        (64, 4, 3, 0.5),
        (64, 2, 5, 0.5),
        (64, 4, 2, 0.7),
        (32, 4, 3, 0.35),
        (48, 3, 3, 0.5),
    ]:
        grids = [
            rng.random((period * 2**k + 1, period * 2**k + 1)).astype(np.float32)
            for k in range(octaves)
        ]
        cases.append(
            {
                "angle_grids": grids,
                "size": size,
                "persistence": persistence,
                "octave": _octave_table(grids, size),
                "_label": f"size {size}, period {period}, {octaves} octaves, persistence {persistence}",
            }
        )
    return cases


def _octave_table(grids, size: int) -> Table:
    """The package's octave on this case's lattices only: the ``octave`` a student's ``fractal_sum`` is handed."""
    return Table(
        [((g, size), reference_perlin_octave(g, size)) for g in grids], names=("angles", "size")
    )


def _fractal_diagnose(got, want, case):
    got = as_array(got)
    grids, size, pers = case["angle_grids"], case["size"], case["persistence"]
    fields = [reference_perlin_octave(g, size) for g in grids]
    if close(got, sum(fields), 2e-4):
        return "every octave is added at full strength: each one is weaker than the one before."
    if close(got, sum(pers ** (k + 1) * f for k, f in enumerate(fields)), 2e-4):
        return "the first octave (k = 0) keeps its full amplitude."
    if close(got, fields[0], 2e-4) and len(fields) > 1:
        return "only the first octave is in your sum: loop over all the grids."
    if close(got, fields[-1] * pers ** (len(fields) - 1), 2e-4) and len(fields) > 1:
        return "only the last octave survives: accumulate the octaves instead of overwriting."
    if close(got, sum(f / (k + 1) for k, f in enumerate(fields)), 2e-4):
        return "the amplitude falls geometrically (persistence to the power k), not as 1 / (k + 1)."
    return "call `octave(angle_grids[k], size)` for each grid and weight it; use the `octave` argument you are given."


register(
    Exercise(
        name="fractal_sum",
        notebook=NOTEBOOK,
        points=2,
        title="the fractal sum of Perlin octaves",
        reference=reference_fractal_sum,
        cases=_fractal_cases,
        compare=lambda got, want, case: compare_arrays(
            got, want, atol=2e-4, index_names=("row", "column")
        ),
        diagnose=_fractal_diagnose,
    )
)
