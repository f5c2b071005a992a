"""ptzlab.ptz.matcher: brute-force template matching finds protocol goals exactly and says "no overlap" by threshold."""

import numpy as np
import pytest
import torch

from ptzlab.noise import fields as noise
from ptzlab.ptz.crops import sample_pairs
from ptzlab.ptz.matcher import (
    TemplateMatcher,
    best_in_view_placement,
    best_partial_placement,
    views_as_float,
)
from ptzlab.ptz.metrics import evaluate_encoder, nonoverlap_success, overlap_iou

C = 32


@pytest.fixture(scope="module")
def images():
    """Spectral (1/f) noise: every placement of a crop is distinct, so the matcher's answers are exact."""
    return noise.generate("spectral", 24, 2 * C, seed=3)


def pairs(images, count, seed, **kw):
    return sample_pairs(images, count, C, generator=torch.Generator().manual_seed(seed), **kw)


def iou_per_pair(pred, target):
    return np.array([overlap_iou(p[None], t[None]) for p, t in zip(pred, target)])


def test_in_view_goals_found_to_sub_pixel_precision(images):
    x, y = pairs(images, 60, 0, overlap_prob=1.0, in_view_prob=1.0)
    found = TemplateMatcher(C).search(x)
    box = torch.from_numpy(found["box"]).float()
    error_px = (box - y).abs() * C
    assert error_px.max() < 1.5
    # continuous goal positions: the integer grid alone leaves a mean centre error of about 0.15 px here
    # (0.45 px on the side); the parabola refinement halves it
    assert error_px[:, :2].mean() < 0.11 and error_px[:, 2].mean() < 0.35
    assert iou_per_pair(box, y).mean() > 0.95


def test_partial_goals_found_exactly(images):
    x, y, boxes = sample_pairs(
        images,
        80,
        C,
        overlap_prob=1.0,
        in_view_prob=0.0,
        generator=torch.Generator().manual_seed(1),
        return_boxes=True,
    )
    dx, dy, mse = best_partial_placement(*views_as_float(x))
    truth = boxes["goal"][:, :2] - boxes["current"][:, :2]  # integer shifts of the z = 1 goals
    assert np.array_equal(dx, truth[:, 0].numpy().astype(np.int64))
    assert np.array_equal(dy, truth[:, 1].numpy().astype(np.int64))
    assert mse.max() < 1e-9  # pixel copies
    found = TemplateMatcher(C).search(x)
    assert np.allclose(found["box"], y.numpy(), atol=1e-6)


def test_no_overlap_decided_by_the_threshold(images):
    x, y = pairs(images, 90, 2, overlap_prob=0.0)
    matcher = TemplateMatcher(C, threshold=1e-3)
    pred = matcher(x)
    assert pred.shape == (90, 3) and pred.dtype == torch.float32
    assert (
        nonoverlap_success(pred, y, C) > 0.95
    )  # another quadrant of the noise matches nowhere closely
    assert (
        nonoverlap_success(TemplateMatcher(C, threshold=10.0)(x), y, C) < 0.2
    )  # everything is an overlap


def test_worker_threads_give_the_same_answers(images):
    x, _ = pairs(images, 25, 4)
    one, three = (
        TemplateMatcher(C, threshold=0.002).search(x),
        TemplateMatcher(C, threshold=0.002, workers=3).search(x),
    )
    assert all(np.array_equal(one[k], three[k]) for k in one)
    assert TemplateMatcher(C, threshold=0.002, workers=3)(x[:2]).shape == (
        2,
        3,
    )  # fewer pairs than workers


def test_calibrated_matcher_scores_high_through_evaluate_encoder(images):
    matcher = TemplateMatcher(C)
    threshold = matcher.calibrate(images, pairs=150, seed=5)
    assert threshold == matcher.threshold and threshold >= 0
    res = evaluate_encoder(
        matcher, noise.generate("spectral", 12, 2 * C, seed=9), passes=2, pairs_per_pass=60
    )
    assert res["crop_size"] == C
    assert res["overlap_iou"][0] > 0.9 and res["nonoverlap_success"][0] > 0.9


def test_in_view_placement_of_a_shrunk_copy():
    import cv2

    current = cv2.GaussianBlur(
        np.random.default_rng(0).random((C, C, 3), dtype=np.float32), (0, 0), 1.5
    )
    goal = cv2.resize(
        current[5:29, 3:27], (C, C), interpolation=cv2.INTER_LINEAR
    )  # a 24 px box at (3, 5)
    x0, y0, side, mse = best_in_view_placement(current, goal, range(16, C + 1))
    assert abs(x0 - 3) < 0.6 and abs(y0 - 5) < 0.6 and abs(side - 24) < 0.6 and mse < 0.01


def test_bad_input_is_named():
    with pytest.raises(ValueError, match=r"crop_size"):
        TemplateMatcher(4)
    with pytest.raises(ValueError, match=r"workers"):
        TemplateMatcher(C, workers=0)
    with pytest.raises(ValueError, match=r"threshold"):
        TemplateMatcher(C, threshold=-1.0)
    with pytest.raises(ValueError, match=r"\(N, 6, 32, 32\)"):
        TemplateMatcher(C, threshold=0.01)(torch.zeros(2, 6, 16, 16))
    with pytest.raises(RuntimeError, match="calibrate"):
        TemplateMatcher(C)(torch.zeros(1, 6, C, C))
    with pytest.raises(ValueError, match="max_shift"):
        best_partial_placement(
            np.zeros((1, C, C, 3), np.float32), np.zeros((1, C, C, 3), np.float32), max_shift=C
        )
    with pytest.raises(ValueError, match="pairs"):
        TemplateMatcher(C).calibrate(np.zeros((2, 2 * C, 2 * C, 3), np.uint8), pairs=3)
