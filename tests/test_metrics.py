"""Box IoU from (p, t, z), Overlap-IoU, Non-overlap success, mean_std and evaluate_encoder."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from ptzlab.ptz.metrics import (
    box_iou,
    evaluate_encoder,
    mean_std,
    nonoverlap_success,
    overlap_iou,
    ptz_to_box,
    tolerance_px,
)

ptz = st.tuples(st.floats(-0.5, 1.5), st.floats(-0.5, 1.5), st.floats(0.01, 1.5))
ptz_rows = st.lists(ptz, min_size=1, max_size=20)


@settings(max_examples=60, deadline=None)
@given(ptz_rows)
def test_iou_is_one_on_identical_boxes(rows):
    a = np.array(rows)
    np.testing.assert_allclose(box_iou(a, a), 1.0, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(ptz, ptz), min_size=1, max_size=20))
def test_iou_symmetric_and_in_unit_interval(pairs):
    a = np.array([p[0] for p in pairs])
    b = np.array([p[1] for p in pairs])
    ab, ba = box_iou(a, b), box_iou(b, a)
    np.testing.assert_allclose(ab, ba, atol=1e-12)
    assert np.all((ab >= 0) & (ab <= 1))


@settings(max_examples=60, deadline=None)
@given(ptz, st.floats(1e-9, 2.0))
def test_iou_zero_on_disjoint_boxes(row, gap):
    p, t, z = row
    moved = (p + z + gap, t, z)  # shifted right by at least its own side
    assert box_iou([row], [moved])[0] == 0.0
    assert box_iou([row], [(p, t - z - gap, z)])[0] == 0.0


def test_iou_known_values_and_types():
    # a square and the same square shifted by half its side: intersection 1/2, union 3/2
    assert box_iou([[0.5, 0.5, 0.5]], [[0.75, 0.5, 0.5]])[0] == pytest.approx(1 / 3)
    # nested squares: side 1 and side 0.5 with one centre -> 0.25
    assert box_iou([[0.5, 0.5, 1.0]], [[0.5, 0.5, 0.5]])[0] == pytest.approx(0.25)
    # empty squares
    assert box_iou([[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]])[0] == 0.0
    assert isinstance(box_iou(torch.zeros(2, 3), np.zeros((2, 3))), torch.Tensor)
    assert isinstance(box_iou([[0.5, 0.5, 1.0]], [[0.5, 0.5, 1.0]]), np.ndarray)
    assert box_iou([0.5, 0.5, 1.0], [0.5, 0.5, 1.0]).shape == (1,)


def test_ptz_to_box():
    box = ptz_to_box(torch.tensor([[0.5, 0.25, 0.5]]), 64)
    assert torch.allclose(box, torch.tensor([[16.0, 0.0, 48.0, 32.0]], dtype=torch.float64))
    np.testing.assert_allclose(ptz_to_box([[0.0, 0.0, 0.0]], 128), [[0, 0, 0, 0]])
    with pytest.raises(ValueError, match="crop_size"):
        ptz_to_box([[0.5, 0.5, 0.5]], 0)


def test_overlap_iou_uses_only_overlap_targets():
    target = np.array([[0.5, 0.5, 1.0], [0.5, 0.5, 0.5], [0.0, 0.0, 0.0]])
    pred = np.array([[0.5, 0.5, 1.0], [0.75, 0.5, 0.5], [0.9, 0.9, 0.9]])
    assert overlap_iou(pred, target) == pytest.approx((1.0 + 1 / 3) / 2)
    assert math.isnan(overlap_iou(pred[2:], target[2:]))


@settings(max_examples=60, deadline=None)
@given(
    st.sampled_from([32, 64, 128, 256]),
    st.lists(st.tuples(st.floats(0, 0.3), st.floats(0, 0.3)), min_size=1, max_size=30),
)
def test_nonoverlap_success_counts_exactly_the_tolerance_rule(c, centres):
    pred = np.array([(p, t, 0.7) for p, t in centres])
    target = np.zeros_like(pred)
    tol = 10 * c / 128
    expected = np.mean([math.hypot(p * c, t * c) <= tol for p, t in centres])
    assert nonoverlap_success(pred, target, c) == pytest.approx(expected)


def test_nonoverlap_success_boundaries_and_selection():
    c = 128  # tolerance 10 px
    target = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 0], [0.5, 0.5, 1.0]], dtype=float)
    pred = np.array(
        [[10 / 128, 0, 0.3], [6 / 128, 8.01 / 128, 0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    )
    # 10 px exactly: success; 10.006 px: failure; the overlap row is not counted
    assert nonoverlap_success(pred, target, c) == pytest.approx(2 / 3)
    assert tolerance_px(64) == 5.0 and tolerance_px(128) == 10.0
    assert math.isnan(nonoverlap_success(pred[3:], target[3:], c))


def test_mean_std():
    assert mean_std([1.0, 2.0, 3.0]) == pytest.approx([2.0, 1.0])
    assert mean_std([0.5]) == [0.5, 0.0]
    assert mean_std([0.5, float("nan"), 0.7]) == pytest.approx([0.6, np.std([0.5, 0.7], ddof=1)])
    assert all(math.isnan(v) for v in mean_std([]))


@pytest.mark.parametrize(
    "call",
    [
        lambda: box_iou(np.zeros((2, 3)), np.zeros((3, 3))),
        lambda: box_iou(np.zeros((2, 4)), np.zeros((2, 4))),
        lambda: overlap_iou(np.zeros((2, 2)), np.zeros((2, 2))),
        lambda: nonoverlap_success(np.zeros((2, 3)), np.zeros((1, 3)), 64),
        lambda: nonoverlap_success(np.zeros((2, 3)), np.zeros((2, 3)), -1),
        lambda: box_iou(np.array([["a", "b", "c"]]), np.zeros((1, 3))),
    ],
)
def test_bad_input_raises(call):
    with pytest.raises((ValueError, TypeError)):
        call()


class OracleFromPixels(torch.nn.Module):
    """A 'model' that reads the answer off coordinate-encoding images (R = column, G = row)."""

    crop_size = 16

    def __init__(self):
        super().__init__()
        self.scale = torch.nn.Parameter(torch.ones(()))  # so that the model has a device

    def forward(self, x):
        v = (x + 1) * 127.5
        c = x.shape[-1]
        cur_x0, cur_y0 = v[:, 0, 0, 0], v[:, 1, 0, 0]
        left, right = v[:, 3, 0, 0], v[:, 3, 0, -1]
        top = v[:, 4, 0, 0]
        z = (right - left) / (c - 1)  # sample spacing is z pixels
        gx0 = left + 0.5 - 0.5 * z
        gy0 = top + 0.5 - 0.5 * z
        p = (gx0 + z * c / 2 - cur_x0) / c
        t = (gy0 + z * c / 2 - cur_y0) / c
        out = torch.stack([p, t, z], 1)
        # no overlap: the goal's pixels are far from the current view's
        far = (torch.abs(gx0 - cur_x0) >= c - 0.5) | (torch.abs(gy0 - cur_y0) >= c - 0.5)
        return torch.where(far[:, None], torch.zeros_like(out), out) * self.scale


def coordinate_images(height, width):
    rows, cols = np.mgrid[0:height, 0:width]
    return np.stack([cols, rows, np.zeros_like(cols)], -1).astype(np.uint8)[None]


def test_evaluate_encoder_oracle_scores_one_and_is_deterministic():
    model = OracleFromPixels().train()
    images = coordinate_images(32, 32)
    res = evaluate_encoder(model, images, passes=3, pairs_per_pass=60, batch_size=25)
    # the oracle is exact except where border clamping hides the true position (IoU still high)
    assert res["overlap_iou"][0] > 0.97
    assert res["nonoverlap_success"] == [1.0, 0.0]
    assert res["passes"] == 3 and res["pairs_per_pass"] == 60 and res["crop_size"] == 16
    assert len(res["per_pass"]["overlap_iou"]) == 3
    assert model.training  # mode restored
    again = evaluate_encoder(model, images, passes=3, pairs_per_pass=60, batch_size=25)
    assert again["overlap_iou"] == res["overlap_iou"]


def test_evaluate_encoder_min_zoom_asks_about_smaller_goals():
    class ProtocolLimited(OracleFromPixels):  # exact, but never answers a zoom under 0.5
        def forward(self, x):
            out = super().forward(x)
            return torch.where(
                out[:, 2:] > 0, torch.cat([out[:, :2], out[:, 2:].clamp(min=0.5)], 1), out
            )

    images = coordinate_images(32, 32)
    kw = dict(passes=2, pairs_per_pass=200, overlap_prob=1.0)
    exact = evaluate_encoder(OracleFromPixels(), images, min_zoom=0.25, **kw)["overlap_iou"][0]
    assert (
        exact > 0.97 and evaluate_encoder(ProtocolLimited(), images, **kw)["overlap_iou"][0] > 0.97
    )
    # a sixth of the pairs (in view, z < 0.5) now score (2z)^2 ~ 0.58 on average: ~0.07 lost
    assert (
        evaluate_encoder(ProtocolLimited(), images, min_zoom=0.25, **kw)["overlap_iou"][0]
        < exact - 0.04
    )


def test_evaluate_encoder_constant_predictions():
    class Constant(torch.nn.Module):
        def __init__(self, value):
            super().__init__()
            self.value = torch.tensor(value)

        def forward(self, x):
            return self.value.expand(x.shape[0], 3)

    images = np.random.default_rng(0).integers(0, 256, (3, 32, 32, 3), dtype=np.uint8)
    zero = evaluate_encoder(Constant([0.0, 0.0, 0.0]), images, 16, passes=2, pairs_per_pass=50)
    assert zero["overlap_iou"] == [0.0, 0.0] and zero["nonoverlap_success"] == [1.0, 0.0]
    centre = evaluate_encoder(Constant([0.5, 0.5, 1.0]), images, 16, passes=2, pairs_per_pass=50)
    assert centre["nonoverlap_success"] == [0.0, 0.0]
    assert 0.0 < centre["overlap_iou"][0] < 1.0 and centre["overlap_iou"][1] > 0


def test_evaluate_encoder_validates():
    model = OracleFromPixels()
    images = coordinate_images(32, 32)
    with pytest.raises(ValueError, match="does not match"):
        evaluate_encoder(model, images, 8)
    with pytest.raises(ValueError, match="passes"):
        evaluate_encoder(model, images, passes=0)
    with pytest.raises(ValueError, match="pairs_per_pass"):
        evaluate_encoder(model, images, pairs_per_pass=0)
    with pytest.raises(ValueError, match="smaller than 2C"):
        evaluate_encoder(model, coordinate_images(20, 40))
