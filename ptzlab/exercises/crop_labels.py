"""Notebook 02's exercises: the (p, t, z) label of a crop pair, the IoU of two PTZ boxes, the no-overlap test.

References (imported at call time): ``ptzlab.ptz.crops.PairSampler.draw_boxes`` (the protocol's boxes and
labels), ``ptzlab.ptz.metrics.box_iou`` and ``ptzlab.ptz.metrics.nonoverlap_success`` with
``ptzlab.ptz.metrics.tolerance_px``.
"""

from __future__ import annotations

import numpy as np

from ptzlab.exercises.checking import Exercise, as_array, close, compare_arrays, register

NOTEBOOK = "02_crop_prediction"


# ------------------------------------------------------------------------------------------ ptz_label
def _draw(height: int, width: int, crop_size: int, count: int, seed: int) -> dict:
    import torch

    # lazy: heavy import (torch, through ptzlab.ptz.crops); ptzlab.exercises stays torch-free to import
    from ptzlab.ptz.crops import PairSampler

    sampler = PairSampler(torch.zeros(1, height, width, 3, dtype=torch.uint8), crop_size)
    geo = sampler.draw_boxes(count, generator=torch.Generator().manual_seed(seed))
    return {k: v.numpy() for k, v in geo.items()}


def reference_ptz_label(current, goal, crop_size):
    """The protocol's (p, t, z) of pairs of boxes (x0, y0, x1, y1), float64 (N, 3).

    Written from ``ptzlab.ptz.crops``' rule and checked, on every case a checker draws, against the labels
    ``PairSampler.draw_boxes`` drew with those boxes (a change of the package's convention stops the check).
    """
    current, goal = np.asarray(current, np.float64), np.asarray(goal, np.float64)
    c = float(crop_size)
    gx, gy = (goal[:, 0] + goal[:, 2]) / 2, (goal[:, 1] + goal[:, 3]) / 2
    inside = (
        (gx >= current[:, 0])
        & (gx <= current[:, 2])
        & (gy >= current[:, 1])
        & (gy <= current[:, 3])
    )
    label = np.stack(
        [(gx - current[:, 0]) / c, (gy - current[:, 1]) / c, (goal[:, 2] - goal[:, 0]) / c], axis=1
    )
    label[~inside] = 0.0
    return label


def _label_cases(rng):
    cases = []
    for _k, (crop, height, width) in enumerate(
        [(16, 32, 32), (32, 64, 64), (64, 128, 128), (32, 80, 70), (64, 150, 128), (16, 40, 33)]
    ):
        geo = _draw(height, width, crop, 64, int(rng.integers(1 << 30)))
        current, goal = geo["current"], geo["goal"]
        if not np.allclose(reference_ptz_label(current, goal, crop), geo["label"], atol=1e-12):
            raise RuntimeError(
                "ptzlab.ptz.crops' labels no longer follow the rule of reference_ptz_label: "
                "update ptzlab/exercises/crop_labels.py"
            )
        cases.append(
            {
                "current": current,
                "goal": goal,
                "crop_size": crop,
                "_label": f"64 pairs, crops {crop} px from {height} x {width} images, "
                f"{int((~geo['overlap']).sum())} of them without overlap",
            }
        )
    return cases


def _label_diagnose(got, want, case):
    got = as_array(got)
    if got.shape != want.shape:
        return "one row (p, t, z) per pair."
    overlap = want[:, 2] > 0
    c = case["crop_size"]
    if close(got[overlap][:, [1, 0, 2]], want[overlap]):
        return "p and t are swapped: the order is pan (x, columns) first, then tilt (y, rows)."
    if not close(got[~overlap], 0 * want[~overlap]):
        if close(got[overlap], want[overlap]):
            return "the overlap pairs are right; a pair whose goal centre is outside the current view has a special label."
    half = want[overlap, 2:3] / 2
    if close(got[overlap, :2], want[overlap, :2] - half):
        return "p and t locate the goal's centre, not its top-left corner."
    if close(got[overlap, 2], want[overlap, 2] * c):
        return "z is a fraction of the crop side, like p and t."
    if close(got[overlap, :2], want[overlap, :2] * c):
        return "p and t are fractions of the crop side C, not pixels."
    g = np.asarray(case["goal"])
    absolute = np.c_[(g[:, 0] + g[:, 2]) / 2, (g[:, 1] + g[:, 3]) / 2] / c
    if close(got[overlap, :2], absolute[overlap]):
        return (
            "p and t are measured from the current view's left and top edges, not from the image's."
        )
    if close(got[overlap, :2], 1 - want[overlap, :2]):
        return "p grows to the right and t downwards (image coordinates)."
    return ""


register(
    Exercise(
        name="ptz_label",
        notebook=NOTEBOOK,
        points=2,
        title="the (p, t, z) label of a crop pair",
        reference=reference_ptz_label,
        cases=_label_cases,
        compare=lambda got, want, case: compare_arrays(
            got, want, atol=1e-9, what="label value", index_names=("pair", "column")
        ),
        diagnose=_label_diagnose,
    )
)


# ------------------------------------------------------------------------------------------ box_iou
def reference_box_iou(a, b):
    """``ptzlab.ptz.metrics.box_iou``: float64 (N,) IoU of the squares of two sets of (p, t, z) rows."""
    # lazy: heavy import (torch, through ptzlab.ptz.metrics); ptzlab.exercises stays torch-free to import
    from ptzlab.ptz.metrics import box_iou

    return np.asarray(box_iou(np.asarray(a, np.float64), np.asarray(b, np.float64)))


def _iou_cases(rng):
    def rows(n, lo=0.5):
        return np.c_[rng.uniform(0, 1, (n, 2)), rng.uniform(lo, 1, n)]

    a = rows(40)
    nested = a.copy()
    nested[:, 2] *= 0.5
    far = a.copy()
    far[:, 0] += 2.0  # side-by-side, no intersection
    touching = a.copy()
    touching[:, 0] += touching[:, 2]  # sharing one edge
    empty = a.copy()
    empty[::2, 2] = 0.0
    zeros = np.zeros((4, 3))
    return [
        {"a": a, "b": rows(40), "_label": "40 random pairs of boxes"},
        {"a": a, "b": a.copy(), "_label": "identical boxes"},
        {"a": a, "b": nested, "_label": "one box centred inside the other, half its side"},
        {"a": a, "b": far, "_label": "boxes far apart"},
        {"a": a, "b": touching, "_label": "boxes that share only an edge"},
        {"a": empty, "b": a, "_label": "every other box has zoom 0 (empty)"},
        {"a": zeros, "b": zeros.copy(), "_label": "two empty boxes, (0, 0, 0) each"},
        {"a": rows(30, 0.2), "b": rows(30, 0.2), "_label": "30 random pairs, small zooms too"},
    ]


def _iou_diagnose(got, want, case):
    got = as_array(got)
    if got.shape != want.shape:
        return "one IoU per row: shape (N,)."
    if np.isnan(got).any():
        return "two empty boxes have no union: their IoU is defined as 0 (guard the division)."
    if np.any(got > 1 + 1e-9):
        return "an IoU above 1: the union counts the intersection twice."
    if np.any(got < -1e-12) or (
        case["_label"].startswith("boxes far") and np.any(np.abs(got) > 1e-9)
    ):
        return "boxes that do not meet have a negative overlap width or height: it must not count below 0."
    a, b = np.asarray(case["a"]), np.asarray(case["b"])
    inter_w = np.clip(
        np.minimum(a[:, 0] + a[:, 2] / 2, b[:, 0] + b[:, 2] / 2)
        - np.maximum(a[:, 0] - a[:, 2] / 2, b[:, 0] - b[:, 2] / 2),
        0,
        None,
    )
    if close(
        got, want * 0 + np.where(want > 0, inter_w / np.maximum(a[:, 2] + b[:, 2], 1e-12), 0), 1e-9
    ):
        return "the IoU compares areas: intersection width times height over the union's area."
    return "a box is the square centred at (p, t) with side z; the IoU is the intersection's area over the union's."


register(
    Exercise(
        name="box_iou",
        notebook=NOTEBOOK,
        points=2,
        title="the IoU of two PTZ boxes",
        reference=reference_box_iou,
        cases=_iou_cases,
        compare=lambda got, want, case: compare_arrays(
            got, want, atol=1e-9, what="IoU", index_names=("row",)
        ),
        diagnose=_iou_diagnose,
    )
)


# ------------------------------------------------------------------------------------------ says_no_overlap
def reference_says_no_overlap(pred, crop_size):
    """Per row, does ``ptzlab.ptz.metrics.nonoverlap_success`` count this prediction as a correct "no overlap"?"""
    # lazy: heavy import (torch, through ptzlab.ptz.metrics); ptzlab.exercises stays torch-free to import
    from ptzlab.ptz.metrics import nonoverlap_success

    pred = np.asarray(pred, np.float64)
    return np.array(
        [nonoverlap_success(row[None], np.zeros((1, 3)), crop_size) == 1.0 for row in pred]
    )


def tolerance_px(crop_size: int) -> float:
    """``ptzlab.ptz.metrics.tolerance_px``: the no-overlap success radius in pixels."""
    # lazy: heavy import (torch, through ptzlab.ptz.metrics); ptzlab.exercises stays torch-free to import
    from ptzlab.ptz.metrics import tolerance_px as package_tolerance

    return package_tolerance(crop_size)


def _no_overlap_cases(rng):
    cases = []
    for crop in (64, 128, 32, 64):
        tol = tolerance_px(crop) / crop  # the tolerance as a fraction of the crop side
        radius = rng.uniform(0, 2.5 * tol, 60)
        angle = rng.uniform(0, np.pi / 2, 60)
        pred = np.c_[radius * np.cos(angle), radius * np.sin(angle), rng.uniform(0, 1, 60)]
        cases.append(
            {
                "pred": pred,
                "crop_size": crop,
                "_label": f"60 predictions near (0, 0), crop {crop} px",
            }
        )
    c = 64
    exact = np.array(
        [
            [5 / c, 0, 0.7],
            [0, 5 / c, 0.0],
            [3 / c, 4 / c, 0.9],
            [0, 0, 1.0],
            [0.5, 0.5, 0.0],
            [5.01 / c, 0, 0.0],
            [3 / c, 4.01 / c, 0.2],
        ]
    )
    cases.append(
        {
            "pred": exact,
            "crop_size": c,
            "_label": "predictions exactly on the tolerance circle and just outside",
        }
    )
    return cases


def _no_overlap_diagnose(got, want, case):
    got = as_array(got, dtype=None)
    if got.shape != want.shape:
        return "one answer (True / False) per row: shape (N,)."
    got = got.astype(bool)
    pred, c = np.asarray(case["pred"]), case["crop_size"]
    dist = np.hypot(pred[:, 0], pred[:, 1]) * c
    tol = tolerance_px(c)
    if np.array_equal(got, pred[:, 2] <= 1e-9) or np.array_equal(got, pred[:, 2] < 0.5):
        return "the test looks at the predicted centre (p, t), whatever the predicted zoom."
    if np.array_equal(got, dist < tol):
        return "a centre exactly on the tolerance circle counts as a success."
    if np.array_equal(got, np.hypot(pred[:, 0], pred[:, 1]) <= tol):
        return (
            "the tolerance is in pixels: scale the centre (a fraction of the crop) to pixels first."
        )
    if np.array_equal(got, dist <= 5.0) and c != 64:
        return "the tolerance depends on the crop size (the docstring says how)."
    if np.array_equal(got, (np.abs(pred[:, 0]) * c <= tol) & (np.abs(pred[:, 1]) * c <= tol)):
        return "the tolerance is a circle (Euclidean distance), not a square."
    return ""


def _answers_compare(got, want, case):
    arr = as_array(got, dtype=None)
    if arr.shape == want.shape:
        arr = arr.astype(bool)
    compare_arrays(
        arr.astype(np.float64), want.astype(np.float64), what="answer", index_names=("row",)
    )


register(
    Exercise(
        name="says_no_overlap",
        notebook=NOTEBOOK,
        points=1,
        title="the no-overlap test of a prediction",
        reference=reference_says_no_overlap,
        cases=_no_overlap_cases,
        compare=_answers_compare,
        diagnose=_no_overlap_diagnose,
    )
)
