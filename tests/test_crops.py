"""The PTZ crop-pair sampler: labels, pixel provenance, no-overlap geometry, determinism, bad input."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from ptzlab.ptz.crops import (
    MIN_GOAL_PIXELS,
    PairSampler,
    check_min_zoom,
    gather_crops,
    normalize_views,
    pair_input,
    sample_pairs,
    views_to_uint8,
)


def coordinate_images(count, height, width):
    """uint8 (N, H, W, 3) whose pixels encode their own position: R = column, G = row, B = image index."""
    assert height <= 256 and width <= 256 and count <= 256
    rows, cols = np.mgrid[0:height, 0:width]
    img = np.empty((count, height, width, 3), np.uint8)
    img[..., 0] = cols
    img[..., 1] = rows
    img[..., 2] = np.arange(count)[:, None, None]
    return img


def to_pixels(x):
    """Model input back to float pixel values 0..255 (no rounding): float64 (B, 6, C, C)."""
    return (x.double() + 1.0) * 127.5


geometry = st.tuples(
    st.integers(
        8, 48
    ),  # C (>= 8: the protocol's goal crops, min_zoom 0.5 * C, are >= MIN_GOAL_PIXELS = 4 px)
    st.integers(0, 9),  # extra height beyond 2C
    st.integers(0, 9),  # extra width beyond 2C
    st.integers(1, 4),  # number of images
    st.integers(0, 2**31 - 1),  # seed
)


@settings(max_examples=40, deadline=None)
@given(geometry, st.sampled_from([0.0, 2 / 3, 1.0]), st.sampled_from([0.5, 0.25]))
def test_labels_in_range_and_boxes_consistent(geo, overlap_prob, min_zoom):
    c, eh, ew, n, seed = geo
    min_zoom = max(min_zoom, MIN_GOAL_PIXELS / c)  # the smallest zoom this crop size allows
    h, w = 2 * c + eh, 2 * c + ew
    images = coordinate_images(n, h, w)
    x, y, boxes = sample_pairs(
        images,
        48,
        c,
        overlap_prob,
        torch.Generator().manual_seed(seed),
        return_boxes=True,
        min_zoom=min_zoom,
    )
    assert x.shape == (48, 6, c, c) and x.dtype == torch.float32
    assert y.shape == (48, 3) and y.dtype == torch.float32
    assert float(x.min()) >= -1.0 and float(x.max()) <= 1.0
    ov = boxes["overlap"]
    if overlap_prob == 1.0:
        assert bool(ov.all())
    if overlap_prob == 0.0:
        assert not bool(ov.any())
    p, t, z = y.double().unbind(1)
    assert torch.all(y[~ov] == 0)
    zo = z[ov]
    assert torch.all((zo >= min_zoom) & (zo <= 1.0))
    assert torch.all((p[ov] >= 0) & (p[ov] <= 1) & (t[ov] >= 0) & (t[ov] <= 1))
    in_view = ov & (z < 1)
    eps = 1e-5
    assert torch.all(p[in_view] >= z[in_view] / 2 - eps) and torch.all(
        p[in_view] <= 1 - z[in_view] / 2 + eps
    )
    assert torch.all(t[in_view] >= z[in_view] / 2 - eps) and torch.all(
        t[in_view] <= 1 - z[in_view] / 2 + eps
    )
    cur, goal = boxes["current"].double(), boxes["goal"].double()
    for b in (cur, goal):  # inside the image
        assert torch.all(b[:, 0] >= 0) and torch.all(b[:, 1] >= 0)
        assert torch.all(b[:, 2] <= w + 1e-4) and torch.all(b[:, 3] <= h + 1e-4)
    assert torch.allclose(cur[:, 2] - cur[:, 0], torch.full((48,), float(c), dtype=torch.float64))
    # the label is the goal box expressed in the current view
    centre_x = (goal[:, 0] + goal[:, 2]) / 2
    centre_y = (goal[:, 1] + goal[:, 3]) / 2
    assert torch.allclose(p[ov], ((centre_x - cur[:, 0]) / c)[ov], atol=1e-5)
    assert torch.allclose(t[ov], ((centre_y - cur[:, 1]) / c)[ov], atol=1e-5)
    assert torch.allclose(z[ov], ((goal[:, 2] - goal[:, 0]) / c)[ov], atol=1e-5)
    assert torch.all((boxes["index"] >= 0) & (boxes["index"] < n))


@settings(max_examples=30, deadline=None)
@given(
    geometry,
    st.sampled_from([2 / 3, 1.0]),
    st.sampled_from(["numba", "torch"]),
    st.sampled_from([0.5, 0.25]),
)
def test_goal_pixels_come_from_where_the_label_says(geo, overlap_prob, backend, min_zoom):
    """Read the current view's position off its own pixels, then predict every goal pixel from (p, t, z)."""
    c, eh, ew, n, seed = geo
    min_zoom = max(min_zoom, MIN_GOAL_PIXELS / c)  # the smallest zoom this crop size allows
    h, w = 2 * c + eh, 2 * c + ew
    images = coordinate_images(n, h, w)
    sampler = PairSampler(images, c, backend=backend)
    assert sampler.backend == backend
    x, y, boxes = sampler.sample(
        32, overlap_prob, torch.Generator().manual_seed(seed), return_boxes=True, min_zoom=min_zoom
    )
    v = to_pixels(x)
    ar = torch.arange(c, dtype=torch.float64)
    cx0 = v[:, 0, 0, 0].round()
    cy0 = v[:, 1, 0, 0].round()
    src = v[:, 2, 0, 0].round()
    # current view: an exact integer crop of one image
    assert torch.allclose(v[:, 0], cx0[:, None, None] + ar[None, None, :], atol=1e-3)
    assert torch.allclose(v[:, 1], cy0[:, None, None] + ar[None, :, None], atol=1e-3)
    assert torch.allclose(v[:, 2], src[:, None, None].expand(-1, c, c), atol=1e-3)
    assert torch.equal(src.long(), boxes["index"])
    ov = boxes["overlap"]
    p, t, z = y.double().unbind(1)
    # goal pixel j sits at continuous x = left + (j + 0.5) * z, i.e. index coordinate minus 0.5; bilinear
    # interpolation of a linear ramp is exact, and the ramp is clamped to the outermost pixel centres.
    left = cx0 + (p - z / 2) * c
    top = cy0 + (t - z / 2) * c
    exp_r = (left[:, None] + (ar[None, :] + 0.5) * z[:, None] - 0.5).clamp(0, w - 1)
    exp_g = (top[:, None] + (ar[None, :] + 0.5) * z[:, None] - 0.5).clamp(0, h - 1)
    tol = 2e-3 * max(h, w)  # float32 sampling grid
    got_r, got_g, got_b = v[:, 3], v[:, 4], v[:, 5]
    assert torch.allclose(got_r[ov], exp_r[ov][:, None, :].expand(-1, c, -1), atol=tol)
    assert torch.allclose(got_g[ov], exp_g[ov][:, :, None].expand(-1, -1, c), atol=tol)
    assert torch.allclose(
        got_b, src[:, None, None].expand(-1, c, c), atol=1e-3
    )  # same source image
    # zoom 1 goals are plain pixel copies (integer positions)
    full = ov & (z == 1)
    assert torch.allclose(got_r[full], got_r[full].round(), atol=1e-3)


@settings(max_examples=30, deadline=None)
@given(geometry)
def test_no_overlap_pairs_share_no_source_pixel(geo):
    c, eh, ew, n, seed = geo
    h, w = 2 * c + eh, 2 * c + ew
    images = coordinate_images(n, h, w)
    x, y, boxes = sample_pairs(
        images, 32, c, 0.0, torch.Generator().manual_seed(seed), return_boxes=True
    )
    assert torch.all(y == 0)
    cur, goal = boxes["current"], boxes["goal"]
    inter_w = (torch.minimum(cur[:, 2], goal[:, 2]) - torch.maximum(cur[:, 0], goal[:, 0])).clamp(
        min=0
    )
    inter_h = (torch.minimum(cur[:, 3], goal[:, 3]) - torch.maximum(cur[:, 1], goal[:, 1])).clamp(
        min=0
    )
    assert torch.all(inter_w * inter_h == 0)
    # both views are C x C quadrants of one 2C x 2C window
    assert torch.all(
        torch.maximum(cur[:, 2], goal[:, 2]) - torch.minimum(cur[:, 0], goal[:, 0]) <= 2 * c
    )
    assert torch.all(
        torch.maximum(cur[:, 3], goal[:, 3]) - torch.minimum(cur[:, 1], goal[:, 1]) <= 2 * c
    )
    # and from the pixels themselves: no (column, row) coordinate appears in both views
    v = to_pixels(x).round().long()
    for k in range(len(v)):
        a = set(zip(v[k, 0].flatten().tolist(), v[k, 1].flatten().tolist()))
        b = set(zip(v[k, 3].flatten().tolist(), v[k, 4].flatten().tolist()))
        assert len(a) == c * c and len(b) == c * c and not (a & b)
        assert int(v[k, 3, 0, 0]) == int(goal[k, 0]) and int(v[k, 4, 0, 0]) == int(goal[k, 1])


def test_exact_2c_images_use_quadrants_and_all_12_orders():
    c = 8
    images = coordinate_images(1, 2 * c, 2 * c)
    _, _, boxes = sample_pairs(
        images, 600, c, 0.0, torch.Generator().manual_seed(3), return_boxes=True
    )
    corners = {(0.0, 0.0), (8.0, 0.0), (0.0, 8.0), (8.0, 8.0)}
    pairs = set()
    for cur, goal in zip(boxes["current"].tolist(), boxes["goal"].tolist()):
        assert (cur[0], cur[1]) in corners and (goal[0], goal[1]) in corners
        pairs.add((cur[0], cur[1], goal[0], goal[1]))
    assert len(pairs) == 12


def test_min_zoom_widens_the_in_view_zooms_and_its_default_is_the_protocol():
    images = coordinate_images(4, 64, 64)
    draw = lambda **kw: sample_pairs(images, 4000, 32, 1.0, torch.Generator().manual_seed(3), **kw)
    x0, y0 = draw()
    x1, y1 = draw(min_zoom=0.5)
    assert torch.equal(x0, x1) and torch.equal(
        y0, y1
    )  # 0.5 is the protocol's U(0.5, 1), bit for bit
    _, y2 = draw(min_zoom=0.25)
    z = y2[:, 2][y2[:, 2] < 1].double()  # the in-view half: z ~ U(0.25, 1)
    assert 0.25 <= float(z.min()) < 0.27 and abs(float(z.mean()) - 0.625) < 0.02
    assert abs(float((z < 0.5).double().mean()) - 1 / 3) < 0.04


def test_in_view_prob_weights_partial_goals_and_its_default_is_the_protocol():
    images = coordinate_images(4, 64, 64)
    draw = lambda **kw: sample_pairs(images, 6000, 32, 1.0, torch.Generator().manual_seed(5), **kw)
    x0, y0 = draw()
    x1, y1 = draw(in_view_prob=0.5)
    assert torch.equal(x0, x1) and torch.equal(
        y0, y1
    )  # 0.5 is the protocol's half in view, bit for bit
    _, y2 = draw(in_view_prob=0.25)
    assert abs(float((y2[:, 2] < 1).double().mean()) - 0.25) < 0.02
    _, y3 = draw(in_view_prob=0.0)
    assert torch.all(y3[:, 2] == 1)  # every pair partial: z = 1, centre inside the current view
    assert torch.all((y3[:, :2] >= 0) & (y3[:, :2] <= 1))


def test_mixture_frequencies_follow_the_protocol():
    images = coordinate_images(2, 64, 64)
    _, y, boxes = sample_pairs(
        images, 6000, 32, 2 / 3, torch.Generator().manual_seed(0), return_boxes=True
    )
    ov = boxes["overlap"]
    assert abs(float(ov.double().mean()) - 2 / 3) < 0.03
    z = y[ov, 2].double()
    in_view = z < 1
    assert abs(float(in_view.double().mean()) - 0.5) < 0.03
    assert abs(float(z[in_view].mean()) - 0.75) < 0.01  # U(0.5, 1)
    # z = 1 goals: centre inside the current view, not only in view
    p_full = y[ov][~in_view, 0].double()
    assert float(p_full.min()) < 0.25 and float(p_full.max()) > 0.75


def test_same_seed_same_pairs_and_numpy_equals_torch_input():
    images = np.random.default_rng(0).integers(0, 256, (5, 40, 44, 3), dtype=np.uint8)
    a = sample_pairs(images, 20, 20, generator=torch.Generator().manual_seed(7))
    b = sample_pairs(torch.from_numpy(images), 20, 20, generator=torch.Generator().manual_seed(7))
    c = sample_pairs(images, 20, 20, generator=torch.Generator().manual_seed(8))
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    assert not torch.equal(a[1], c[1])
    sampler = PairSampler(images, 20)
    g = torch.Generator().manual_seed(7)
    first = sampler.sample(20, generator=g)
    second = sampler.sample(20, generator=g)
    assert torch.equal(first[0], a[0]) and not torch.equal(first[1], second[1])


def test_global_rng_is_used_without_a_generator():
    images = coordinate_images(2, 32, 32)
    torch.manual_seed(5)
    a = sample_pairs(images, 16)
    torch.manual_seed(5)
    b = sample_pairs(images, 16)
    assert torch.equal(a[1], b[1])


def test_crop_size_defaults_to_half_the_image():
    x, y = sample_pairs(coordinate_images(1, 24, 30), 4)
    assert x.shape == (4, 6, 12, 12)


def test_numpy_and_index_gathers_agree():
    images = torch.from_numpy(
        np.random.default_rng(1).integers(0, 256, (3, 30, 34, 3), dtype=np.uint8)
    )
    index = torch.tensor([0, 2, 1, 2])
    y0 = torch.tensor([0, 5, 20, 13])
    x0 = torch.tensor([24, 0, 3, 9])
    rows = torch.tensor([5, 1, 0, 3])
    outs = []
    for method in ("numpy", "index"):
        out = torch.zeros(6, 10, 10, 3, dtype=torch.uint8)
        gather_crops(images, out, index, y0, x0, rows, method=method)
        outs.append(out)
    assert torch.equal(outs[0], outs[1])
    assert torch.equal(outs[0][3], images[2, 13:23, 9:19])
    assert torch.all(outs[0][[2, 4]] == 0)
    with pytest.raises(ValueError, match="method"):
        gather_crops(images, outs[0], index, y0, x0, method="magic")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a GPU")
def test_gpu_images_give_the_same_pairs_on_the_gpu():
    images = np.random.default_rng(0).integers(0, 256, (4, 64, 64, 3), dtype=np.uint8)
    cpu = sample_pairs(images, 64, 32, generator=torch.Generator().manual_seed(1))
    gpu = sample_pairs(
        torch.from_numpy(images).cuda(), 64, 32, generator=torch.Generator().manual_seed(1)
    )
    assert gpu[0].device.type == "cuda" and gpu[1].device.type == "cuda"
    assert torch.equal(cpu[1], gpu[1].cpu())
    assert torch.allclose(cpu[0], gpu[0].cpu(), atol=1e-4)


def test_normalize_pair_input_and_back():
    views = np.random.default_rng(2).integers(0, 256, (3, 8, 8, 3), dtype=np.uint8)
    norm = normalize_views(views)
    assert norm.shape == (3, 3, 8, 8) and norm.dtype == torch.float32
    assert torch.allclose(
        norm, (torch.from_numpy(views).permute(0, 3, 1, 2).float() / 255 - 0.5) / 0.5, atol=1e-6
    )
    every_value = normalize_views(np.arange(256, dtype=np.uint8).repeat(3).reshape(1, 16, 16, 3))
    exact = (torch.arange(256, dtype=torch.float64).reshape(16, 16) / 255 - 0.5) / 0.5
    assert float((every_value[0, 0].double() - exact).abs().max()) <= 1.2e-7
    assert float(every_value.min()) == -1.0 and float(every_value.max()) <= 1.0
    np.testing.assert_array_equal(views_to_uint8(norm), views)
    np.testing.assert_array_equal(views_to_uint8(norm[0]), views[0])
    pair = pair_input(views, norm.flip(0))
    assert pair.shape == (3, 6, 8, 8)
    assert torch.equal(pair[:, :3], norm) and torch.equal(pair[:, 3:], norm.flip(0))
    with pytest.raises(ValueError, match="same shape"):
        pair_input(views, views[:2])
    with pytest.raises(ValueError, match="float goal"):
        pair_input(views, norm.permute(0, 2, 3, 1))
    with pytest.raises(ValueError, match="views must have shape"):
        views_to_uint8(norm[:, :2])


@pytest.mark.parametrize(
    "images, kwargs, message",
    [
        (np.zeros((2, 32, 32, 3), np.float32), {}, "dtype uint8"),
        (np.zeros((32, 32, 3), np.uint8), {}, r"\(N, H, W, 3\)"),
        (np.zeros((2, 32, 32, 4), np.uint8), {}, r"\(N, H, W, 3\)"),
        (np.zeros((0, 32, 32, 3), np.uint8), {}, "at least one image"),
        ([[1, 2]], {}, "numpy array or torch tensor"),
        (np.zeros((2, 32, 31, 3), np.uint8), {"crop_size": 16}, "smaller than 2C x 2C = 32x32"),
        (np.zeros((2, 32, 32, 3), np.uint8), {"crop_size": 0}, "crop_size must be >= 1, got 0"),
        (np.zeros((2, 32, 32, 3), np.uint8), {"crop_size": 8.0}, "crop_size must be an integer"),
        (
            np.zeros((2, 32, 32, 3), np.uint8),
            {"overlap_prob": 1.5},
            r"overlap_prob must lie in \[0, 1\], got 1.5",
        ),
        (np.zeros((2, 32, 32, 3), np.uint8), {"overlap_prob": -0.1}, "overlap_prob"),
        (np.zeros((2, 32, 32, 3), np.uint8), {"overlap_prob": float("nan")}, "overlap_prob"),
        (np.zeros((2, 32, 32, 3), np.uint8), {"batch_size": 0}, "batch_size must be >= 1, got 0"),
        (np.zeros((2, 32, 32, 3), np.uint8), {"batch_size": 2.5}, "batch_size must be an integer"),
        (np.zeros((2, 32, 32, 3), np.uint8), {"generator": 3}, "torch.Generator"),
        (
            np.zeros((2, 32, 32, 3), np.uint8),
            {"min_zoom": 0.0},
            r"min_zoom must be a number in \(0, 1\], got 0.0",
        ),
        (np.zeros((2, 32, 32, 3), np.uint8), {"min_zoom": 1.5}, "min_zoom"),
        (np.zeros((2, 32, 32, 3), np.uint8), {"min_zoom": "0.3"}, "min_zoom"),
        (
            np.zeros((2, 32, 32, 3), np.uint8),
            {"in_view_prob": 1.2},
            r"in_view_prob must lie in \[0, 1\], got 1.2",
        ),
    ],
)
def test_bad_input_raises_value_error(images, kwargs, message):
    kwargs = {"batch_size": 4, **kwargs}
    with pytest.raises(ValueError, match=message):
        sample_pairs(images, **kwargs)


# --------------------------------------------------------------------------------------------------
# ptzlab.viz.pairs (the crop-pair figures) and ptzlab.bench.crops
# --------------------------------------------------------------------------------------------------
def test_plot_crop_pairs_draws_the_sampled_boxes():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ptzlab.viz.pairs import CURRENT_COLOR, GOAL_COLOR, plot_crop_pairs

    images = coordinate_images(2, 32, 32)
    fig = plot_crop_pairs(images, n=3, seed=4)
    axes = fig.axes
    assert len(axes) == 9
    _, y, boxes = PairSampler(images, 16).sample(
        3, generator=torch.Generator().manual_seed(4), return_boxes=True
    )
    for k in range(3):
        rects = axes[3 * k].patches
        assert len(rects) == 2
        assert rects[0].get_xy() == pytest.approx(
            (float(boxes["current"][k, 0]) - 0.5, float(boxes["current"][k, 1]) - 0.5)
        )
        assert rects[1].get_width() == pytest.approx(
            float(boxes["goal"][k, 2] - boxes["goal"][k, 0]), abs=1e-4
        )
        assert matplotlib.colors.same_color(rects[0].get_edgecolor(), CURRENT_COLOR)
        assert matplotlib.colors.same_color(rects[1].get_edgecolor(), GOAL_COLOR)
        assert f"{float(y[k, 0]):.2f}" in axes[3 * k + 1].get_title()
    plt.close(fig)
    # with predictions: a fourth column
    fig = plot_crop_pairs(images, n=2, seed=4, pred=lambda x: torch.full((x.shape[0], 3), 0.5))
    assert len(fig.axes) == 8
    plt.close(fig)
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        plot_crop_pairs(images, n=2, pred=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="n must be"):
        plot_crop_pairs(images, n=0)


def test_draw_ptz_boxes_reports_iou_and_success():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ptzlab.viz.pairs import draw_ptz_boxes

    fig, ax = plt.subplots()
    view = np.zeros((64, 64, 3), np.uint8)
    assert draw_ptz_boxes(ax, view, (0.5, 0.5, 0.5)) is None
    assert draw_ptz_boxes(ax, view, (0.5, 0.5, 0.5), (0.75, 0.5, 0.5)) == pytest.approx(1 / 3)
    assert "IoU 0.33" in ax.get_title()
    assert (
        draw_ptz_boxes(ax, normalize_views(view[None])[0], (0, 0, 0), (4 / 64, 3 / 64, 0.2)) == 1.0
    )  # 5 px
    assert "success" in ax.get_title()
    assert draw_ptz_boxes(ax, view, (0, 0, 0), (4 / 64, 3.1 / 64, 0.2)) == 0.0
    with pytest.raises(ValueError, match="a view must be"):
        draw_ptz_boxes(ax, np.zeros((3, 64, 64), np.uint8), (0.5, 0.5, 0.5))
    plt.close(fig)


def test_bench_crops_record():
    import argparse

    from ptzlab.bench.crops import pil_pairs, run

    records = run(
        argparse.Namespace(
            seconds=0.01, extra=["--crop-size", "16", "--batch-size", "8", "--images", "2"]
        )
    )
    (rec,) = records
    assert rec["name"] == "crops" and rec["unit"] == "pairs/s"
    assert rec["value"] > 0 and rec["baseline"] > 0
    assert rec["ratio"] == pytest.approx(rec["value"] / rec["baseline"])
    # the PIL reference builds the same pairs as the batched sampler (up to interpolation rounding)
    images = np.random.default_rng(0).integers(0, 256, (2, 32, 32, 3), dtype=np.uint8)
    from PIL import Image

    sampler = PairSampler(images, 16)
    ref_x, ref_y = pil_pairs(
        [Image.fromarray(i) for i in images], sampler, 12, torch.Generator().manual_seed(2)
    )
    x, y = sampler.sample(12, generator=torch.Generator().manual_seed(2))
    assert torch.equal(ref_y, y)
    assert torch.allclose(ref_x[:, :3], x[:, :3], atol=1e-6)
    # PIL's bilinear resize(box=...) uses the same pixel-centre convention; it only rounds to uint8
    assert float((ref_x - x).abs().max()) <= 1 / 127.5 + 1e-5


def test_read_only_memory_map_input(tmp_path):
    images = np.random.default_rng(3).integers(0, 256, (3, 32, 32, 3), dtype=np.uint8)
    np.save(tmp_path / "images.npy", images)
    mapped = np.load(tmp_path / "images.npy", mmap_mode="r")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a = sample_pairs(mapped, 8, 16, generator=torch.Generator().manual_seed(0))
    b = sample_pairs(images, 8, 16, generator=torch.Generator().manual_seed(0))
    assert torch.equal(a[0], b[0])


def test_resample_boxes_matches_the_coordinate_model_and_validates():
    images = coordinate_images(2, 40, 40)
    sampler = PairSampler(images, 20)
    boxes = torch.tensor([[0.0, 0.0, 10.0, 10.0], [12.25, 7.5, 30.25, 25.5]], dtype=torch.float64)
    out = to_pixels(sampler.resample_boxes(torch.tensor([1, 0]), boxes))
    assert out.shape == (2, 3, 20, 20)
    ar = torch.arange(20, dtype=torch.float64)
    for k, (x0, y0, x1, _) in enumerate(boxes.tolist()):
        step = (x1 - x0) / 20
        exp_r = (x0 + (ar + 0.5) * step - 0.5).clamp(0, 39)
        exp_g = (y0 + (ar + 0.5) * step - 0.5).clamp(0, 39)
        assert torch.allclose(out[k, 0], exp_r[None, :].expand(20, -1), atol=1e-3)
        assert torch.allclose(out[k, 1], exp_g[:, None].expand(-1, 20), atol=1e-3)
    assert torch.allclose(out[:, 2, 0, 0], torch.tensor([1.0, 0.0], dtype=torch.float64), atol=1e-4)
    assert sampler.resample_boxes(torch.tensor([], dtype=torch.int64), torch.zeros(0, 4)).shape == (
        0,
        3,
        20,
        20,
    )
    with pytest.raises(ValueError, match="box sides"):
        sampler.resample_boxes(torch.tensor([0]), torch.tensor([[0.0, 0.0, 21.0, 21.0]]))
    with pytest.raises(ValueError, match="same length"):
        sampler.resample_boxes(torch.tensor([0, 1]), boxes[:1])


def test_the_gpu_gather_path_gives_the_same_pairs_on_cpu():
    """The advanced-indexing gather that GPUs use, run on the CPU through the whole sampler."""

    class IndexGatherSampler(PairSampler):
        def _gather(self, out, index, y0, x0, rows=None):
            gather_crops(self.images, out, index, y0, x0, rows, method="index")

    images = np.random.default_rng(4).integers(0, 256, (3, 40, 36, 3), dtype=np.uint8)
    a = PairSampler(images, 16).sample(40, generator=torch.Generator().manual_seed(9))
    b = IndexGatherSampler(images, 16).sample(40, generator=torch.Generator().manual_seed(9))
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])


@settings(max_examples=25, deadline=None)
@given(geometry, st.sampled_from([0.0, 2 / 3, 1.0]))
def test_numba_and_torch_backends_give_the_same_pairs(geo, overlap_prob):
    c, eh, ew, n, seed = geo
    images = np.random.default_rng(seed).integers(
        0, 256, (n, 2 * c + eh, 2 * c + ew, 3), dtype=np.uint8
    )
    a = PairSampler(images, c, backend="numba").sample(
        24, overlap_prob, torch.Generator().manual_seed(seed)
    )
    b = PairSampler(images, c, backend="torch").sample(
        24, overlap_prob, torch.Generator().manual_seed(seed)
    )
    assert torch.equal(a[1], b[1])
    assert float((a[0] - b[0]).abs().max()) < 5e-5
    assert float(a[0].min()) >= -1.0 and float(a[0].max()) <= 1.0


def test_numba_kernel_threads_split_the_batch_without_changing_it():
    images = np.random.default_rng(5).integers(0, 256, (4, 64, 64, 3), dtype=np.uint8)
    sampler = PairSampler(images, 32)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = sampler.sample(64, generator=torch.Generator().manual_seed(3))
        torch.set_num_threads(2)
        two = sampler.sample(64, generator=torch.Generator().manual_seed(3))
    finally:
        torch.set_num_threads(threads)
    assert torch.equal(one[0], two[0]) and torch.equal(one[1], two[1])


def test_backend_choice_is_validated():
    images = coordinate_images(1, 16, 16)
    assert PairSampler(images).backend == "numba"  # numba is in environment.txt
    with pytest.raises(ValueError, match="backend must be one of"):
        PairSampler(images, backend="cuda")


def test_sampling_still_works_in_a_forked_child():
    """DataLoader-style workers fork the process: the kernel's thread pool must be rebuilt there.

    The child does what torch's DataLoader workers do (``torch.set_num_threads(1)``: GNU OpenMP cannot
    run a parallel region in a child forked after the parent used one) and compares with NumPy.
    """
    import os
    import time

    from ptzlab.ptz import crops

    images = np.random.default_rng(6).integers(0, 256, (2, 64, 64, 3), dtype=np.uint8)
    sampler = PairSampler(images, 32)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        expected = sampler.sample(32, generator=torch.Generator().manual_seed(1))[
            0
        ].numpy()  # uses the pool
        pid = os.fork()
        if pid == 0:  # child
            try:
                torch.set_num_threads(1)
                got = sampler.sample(32, generator=torch.Generator().manual_seed(1))[0].numpy()
                pool_works = crops.thread_pool(2).submit(sum, [1, 2]).result(timeout=20) == 3
                os._exit(0 if np.array_equal(got, expected) and pool_works else 1)
            except BaseException:
                os._exit(2)
        deadline = time.monotonic() + 60
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                break
            if time.monotonic() > deadline:
                os.kill(pid, 9)
                os.waitpid(pid, 0)
                pytest.fail("sampling in a forked child hung")
            time.sleep(0.05)
        assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
    finally:
        torch.set_num_threads(threads)


@pytest.mark.parametrize("crop, min_zoom", [(64, 1e-6), (64, 0.06), (32, 0.1), (8, 0.49), (4, 0.5)])
def test_goal_crops_below_four_pixels_are_refused(crop, min_zoom):
    """The promise of the docstring: an in-view goal crop is at least MIN_GOAL_PIXELS = 4 px wide."""
    images = np.zeros((1, 2 * crop, 2 * crop, 3), np.uint8)
    with pytest.raises(ValueError, match=r"min_zoom \* crop_size must be >= 4 px") as err:
        sample_pairs(images, 4, crop, min_zoom=min_zoom)
    assert f"crop size {crop}" in str(err.value) and f"[{4 / crop:.4g}, 1]" in str(err.value)


@pytest.mark.parametrize("crop, min_zoom", [(64, 0.0625), (8, 0.5), (4, 1.0)])
def test_goal_crops_of_four_pixels_are_allowed(crop, min_zoom):
    images = np.zeros((1, 2 * crop, 2 * crop, 3), np.uint8)
    _, y = sample_pairs(
        images,
        64,
        crop,
        overlap_prob=1.0,
        min_zoom=min_zoom,
        generator=torch.Generator().manual_seed(0),
    )
    assert float(y[:, 2].min()) * crop >= MIN_GOAL_PIXELS - 1e-9
    assert check_min_zoom(min_zoom, crop) == min_zoom


@pytest.mark.parametrize("crop", [1, 2, 3])
def test_a_crop_too_small_for_a_goal_crop_is_named_with_the_minimum(crop):
    """Not 'min_zoom in [4, 1]': the crop itself is too small, and the message says the least side."""
    images = np.zeros((2, 16, 16, 3), np.uint8)
    with pytest.raises(ValueError) as err:
        sample_pairs(images, 4, crop)
    assert str(err.value).startswith(
        f"crop_size {crop} is too small: crops must be at least 4 px wide"
    )
    assert "min_zoom in" not in str(err.value)
    with pytest.raises(ValueError, match=f"crop_size {crop} is too small"):
        check_min_zoom(0.5, crop)
