"""The PTZ drag widget's logic: crops at the asked (p, t, z), a perfect encoder scores IoU 1, bad input."""

import matplotlib
import numpy as np
import pytest
import torch

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ptzlab.viz import ptz_widget as pw  # noqa: E402

C = 16
SCALE = 7  # pixel value = SCALE * coordinate; 7 * 31 = 217 fits in uint8


def coordinate_image(size=2 * C):
    """uint8 (size, size, 3): R = SCALE * column, G = SCALE * row, B = 128."""
    rows, cols = np.mgrid[0:size, 0:size]
    return np.stack([SCALE * cols, SCALE * rows, np.full_like(cols, 128)], axis=-1).astype(np.uint8)


class CoordinateReader(torch.nn.Module):
    """A 'perfect' encoder for coordinate images: reads the goal's place off the pixel values.

    Channel 0 of each view holds SCALE * column index (normalised to [-1, 1]); the goal view's samples sit
    at index positions u_j = x0 + (j + 0.5) s / C - 0.5, so their mean gives the centre and their spread
    the side s. Overlap pairs only (it never says "no overlap").
    """

    def __init__(self, crop_size=C):
        super().__init__()
        self.crop_size = crop_size
        self.dummy = torch.nn.Parameter(torch.zeros(1))

    def forward(self, x):
        c = self.crop_size
        coord = (x + 1.0) * 127.5 / SCALE  # back to index coordinates
        cur_x0, cur_y0 = coord[:, 0, 0, 0], coord[:, 1, 0, 0]
        gx, gy = coord[:, 3, 0, :], coord[:, 4, :, 0]  # goal's column / row positions
        side = (gx[:, -1] - gx[:, 0]) * c / (c - 1)
        p = (gx.mean(dim=1) + 0.5 - cur_x0) / c
        t = (gy.mean(dim=1) + 0.5 - cur_y0) / c
        return torch.stack([p, t, side / c], dim=1) + 0 * self.dummy


class Constant(torch.nn.Module):
    def __init__(self, value, crop_size=C):
        super().__init__()
        self.crop_size = crop_size
        self.value = torch.nn.Parameter(torch.tensor(value, dtype=torch.float32))

    def forward(self, x):
        return self.value.expand(len(x), 3)


@pytest.mark.parametrize(
    "current_xy, ptz",
    [
        ((4, 6), (0.5, 0.5, 1.0)),
        ((8, 8), (0.3, 0.7, 0.5)),
        ((10, 2), (0.62, 0.41, 0.77)),
        ((0, 16), (0.55, 0.2, 0.6)),
    ],
)
def test_goal_view_comes_from_the_labelled_place(current_xy, ptz):
    image = coordinate_image()
    res = pw.predict_goal_box(Constant([0.5, 0.5, 0.5]), image, current_xy, *ptz)
    assert res["true_ptz"] == pytest.approx(np.float32(ptz))
    x0, y0 = current_xy
    assert np.array_equal(res["current_view"], image[y0 : y0 + C, x0 : x0 + C])
    p, t, z = ptz
    side = z * C
    gx0, gy0 = x0 + p * C - side / 2, y0 + t * C - side / 2
    assert res["goal_box"] == pytest.approx([gx0, gy0, gx0 + side, gy0 + side])
    # bilinear resampling of a linear ramp is exact: sample j sits at index gx0 + (j + .5) s / C - .5
    u = gx0 + (np.arange(C) + 0.5) * side / C - 0.5
    v = gy0 + (np.arange(C) + 0.5) * side / C - 0.5
    u, v = np.clip(u, 0, 2 * C - 1), np.clip(v, 0, 2 * C - 1)  # replicated border
    goal = res["goal_view"].astype(float)
    assert np.abs(goal[:, :, 0] - SCALE * u[None, :]).max() <= 0.51
    assert np.abs(goal[:, :, 1] - SCALE * v[:, None]).max() <= 0.51
    assert goal.shape == (C, C, 3) and res["goal_view"].dtype == np.uint8


@pytest.mark.parametrize(
    "current_xy, ptz",
    [((4, 6), (0.5, 0.5, 1.0)), ((8, 8), (0.3, 0.7, 0.5)), ((5, 9), (0.45, 0.58, 0.83))],
)
def test_perfect_encoder_gets_iou_one(current_xy, ptz):
    res = pw.predict_goal_box(CoordinateReader(), coordinate_image(), current_xy, *ptz)
    assert res["pred_ptz"] == pytest.approx(np.float32(ptz), abs=1e-4)
    assert res["iou"] == pytest.approx(1.0, abs=1e-3)
    assert res["pred_box"] == pytest.approx(res["goal_box"], abs=1e-2)


def test_wrong_prediction_lowers_iou_and_training_mode_is_restored():
    enc = Constant([0.2, 0.2, 0.5])
    enc.train()
    res = pw.predict_goal_box(enc, coordinate_image(), (8, 8), 0.75, 0.75, 0.5)
    assert res["iou"] == pytest.approx(0.0)  # disjoint boxes
    assert enc.training
    res = pw.predict_goal_box(Constant([0.5, 0.5, 0.5]), coordinate_image(), (8, 8), 0.5, 0.5, 1.0)
    assert res["iou"] == pytest.approx(
        0.25, abs=1e-6
    )  # a centred half-size box inside the full box


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"current_xy": (17, 0)}, "leaves"),
        ({"current_xy": (-1, 0)}, "leaves"),
        ({"current_xy": (1.5, 0)}, "integer"),
        ({"p": 1.2}, r"p must lie in \[0.0, 1.0\]"),
        ({"t": float("nan")}, "t must lie"),
        ({"z": 0.0}, r"z must lie in \(0.0, 1.0\]"),
        ({"current_xy": (0, 0), "p": 0.1, "z": 1.0}, "goal box"),
    ],
)
def test_bad_input_raises(kwargs, match):
    args = {"current_xy": (8, 8), "p": 0.5, "t": 0.5, "z": 0.75, **kwargs}
    with pytest.raises(ValueError, match=match):
        pw.predict_goal_box(Constant([0.5, 0.5, 0.5]), coordinate_image(), **args)


def test_bad_image_and_encoder_raise():
    with pytest.raises(ValueError, match="uint8"):
        pw.predict_goal_box(
            Constant([0.5] * 3), coordinate_image().astype(np.float32), (0, 0), 0.5, 0.5, 1
        )
    with pytest.raises(ValueError, match="smaller than 2C"):
        pw.predict_goal_box(Constant([0.5] * 3), coordinate_image()[:20], (0, 0), 0.5, 0.5, 1)
    with pytest.raises(ValueError, match="crop_size"):
        pw.predict_goal_box(torch.nn.Identity(), coordinate_image(), (0, 0), 0.5, 0.5, 1)


def test_draw_explorer_and_widget():
    images = np.stack([coordinate_image(), 255 - coordinate_image()])
    res = pw.predict_goal_box(CoordinateReader(), images[0], (8, 8), 0.4, 0.6, 0.7)
    fig = pw.draw_explorer(res, images[0])
    assert len(fig.axes) == 3 and "IoU 1.00" in fig.axes[1].get_title()
    plt.close(fig)

    box = pw.ptz_explorer(CoordinateReader(), images)
    sliders = {w.description: w for row in box.children[0].children for w in row.children}
    assert set(sliders) == {
        "image",
        "current x0",
        "current y0",
        "p (pan, x)",
        "t (tilt, y)",
        "z (zoom)",
    }
    message, picture = box.children[1], box.children[2]
    assert "IoU" in message.value and "1.000" in message.value
    assert picture.value[:8] == b"\x89PNG\r\n\x1a\n"
    first = picture.value
    sliders["z (zoom)"].value = 0.5  # a callback fires: new picture, the prediction follows
    assert picture.value != first and "1.000" in message.value
    assert box.update()["true_ptz"][2] == pytest.approx(0.5)
    sliders["current x0"].value = 0
    sliders["p (pan, x)"].value = 0.05  # the goal box now leaves the image on the left
    assert "leaves" in message.value
    with pytest.raises(ValueError, match="smaller than 2C"):
        pw.ptz_explorer(CoordinateReader(), images[:, :20])


def test_explorer_picture_keeps_its_aspect_and_the_display_carries_a_snapshot():
    from ptzlab.viz.static_widget import SNAPSHOT_CLASS, WIDGET_VIEW_MIME, SnapshotBox, png_size

    images = np.stack([coordinate_image(), 255 - coordinate_image()])
    box = pw.ptz_explorer(CoordinateReader(), images)
    row, _, picture = box.children
    width, height = png_size(picture.value)
    assert (picture.width, picture.height) == (
        str(width),
        str(height),
    ) and width > 2 * height  # 11 x 3.9 in
    assert picture.layout.height == "auto" and picture.layout.max_width == "100%"
    assert row.layout.flex_flow == "row wrap"  # the two slider columns wrap in a narrow column
    assert isinstance(box, SnapshotBox)
    bundle = box._repr_mimebundle_()
    assert WIDGET_VIEW_MIME in bundle and SNAPSHOT_CLASS in bundle["text/html"]
    assert (
        f'width="{width}" height="{height}"' in bundle["text/html"]
        and "z (zoom)" in bundle["text/html"]
    )


def test_prediction_gallery_with_perfect_encoder():
    images = np.stack([coordinate_image()] * 3)
    fig = pw.prediction_gallery(CoordinateReader(), images, n=5, seed=3, overlap_prob=1.0, cols=3)
    res = fig.ptz_results
    assert res["true"].shape == (5, 3) and res["pred"].shape == (5, 3)
    assert np.allclose(res["iou"], 1.0, atol=1e-3)
    assert len(fig.axes) == 2 * 2 * 3  # 2 rows x 3 pairs x (current, goal)
    plt.close(fig)
    again = pw.prediction_gallery(CoordinateReader(), images, n=5, seed=3, overlap_prob=1.0, cols=3)
    assert np.array_equal(again.ptz_results["true"], res["true"])  # seeded
    plt.close(again)
    mixed = pw.prediction_gallery(
        Constant([0.0, 0.0, 0.0]), images, n=8, seed=1, overlap_prob=0.0, cols=4
    )
    assert np.isnan(mixed.ptz_results["iou"]).all()
    assert all("success" in ax.get_title() for ax in mixed.axes[::2])
    plt.close(mixed)
