"""Drag a goal box over an image and watch a PTZ encoder's prediction follow.

A student picks a source image (a photo or a room view, 2C x 2C), the current view's top-left corner and a
goal box ``(p, t, z)`` relative to that view; the goal view is cut from the *source image* exactly as the
crop-pair protocol does (:mod:`ptzlab.ptz.crops`: integer current view, goal box of side z*C resampled
bilinearly to C x C), the encoder predicts ``(p, t, z)`` from the pair, and the predicted box (blue) is
drawn over the true one (green) with their IoU.

The logic is the plain function :func:`predict_goal_box` (tested; widget callbacks never fire under nbval);
:func:`ptz_explorer` wires it to ipywidgets sliders, and :func:`prediction_gallery` draws many random
protocol pairs with their predictions at once.
"""

from __future__ import annotations

import io
import numbers

import numpy as np
import torch

from ptzlab.ptz.crops import PairSampler, gather_crops, pair_input, sample_pairs, views_to_uint8
from ptzlab.ptz.metrics import box_iou
from ptzlab.viz.pairs import CURRENT_COLOR, GOAL_COLOR, PRED_COLOR, draw_ptz_boxes


def _crop_size_of(encoder) -> int:
    crop = getattr(encoder, "crop_size", None)
    if isinstance(crop, bool) or not isinstance(crop, numbers.Integral) or crop < 1:
        raise ValueError(f"the encoder must have a positive int .crop_size (C), got {crop!r}")
    return int(crop)


def _check_unit(name: str, value, low: float, high: float, low_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    value = float(value)
    ok = (low < value if low_open else low <= value) and value <= high
    if not ok:  # also rejects NaN
        bracket = "(" if low_open else "["
        raise ValueError(f"{name} must lie in {bracket}{low}, {high}], got {value}")
    return value


def goal_box_pixels(current_xy, p: float, t: float, z: float, crop_size: int) -> np.ndarray:
    """The goal box ``(x0, y0, x1, y1)`` in source-image pixels for a label ``(p, t, z)``.

    Parameters
    ----------
    current_xy : (x0, y0) ints, top-left pixel of the current view in the source image.
    p, t : goal-centre x / y relative to the current view's left / top edge, divided by C.
    z : goal side divided by C.
    crop_size : C.

    Returns
    -------
    float64 (4,) in the continuous pixel coordinates of :mod:`ptzlab.ptz.crops` (pixel (i, j) covers
    [j, j+1] x [i, i+1]).

    Lesson 2 §5.
    """
    x0, y0 = current_xy
    c = float(crop_size)
    cx, cy, side = x0 + p * c, y0 + t * c, z * c
    return np.array([cx - side / 2, cy - side / 2, cx + side / 2, cy + side / 2], dtype=np.float64)


def _check_image_and_view(image, current_xy, c: int):
    """(uint8 image (H, W, 3), x0, y0) once the image is at least 2C x 2C and the C x C current view at
    integer ``current_xy`` = (x0, y0) lies inside it; ValueError naming the problem otherwise."""
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be uint8 (H, W, 3), got dtype {img.dtype} shape {img.shape}")
    h, w = img.shape[:2]
    if h < 2 * c or w < 2 * c:
        raise ValueError(f"image of {h}x{w} pixels is smaller than 2C x 2C = {2 * c}x{2 * c}")
    try:
        x0, y0 = (int(v) for v in current_xy)
    except (TypeError, ValueError):
        raise ValueError(f"current_xy must be two ints (x0, y0), got {current_xy!r}") from None
    if any(float(a) != int(a) for a in current_xy):
        raise ValueError(f"current_xy must be integer pixel positions, got {current_xy!r}")
    if not (0 <= x0 <= w - c and 0 <= y0 <= h - c):
        raise ValueError(
            f"current view at (x0, y0) = ({x0}, {y0}) leaves the {w}x{h} image: need "
            f"0 <= x0 <= {w - c} and 0 <= y0 <= {h - c}"
        )
    return img, x0, y0


@torch.no_grad()
def _encoder_answer(encoder, x: torch.Tensor) -> torch.Tensor:
    """The encoder's (p, t, z) float32 (3,) on CPU for one pair ``x`` (1, 6, C, C), run in eval mode on its
    own device (its training mode restored)."""
    device = next(iter(encoder.parameters()), torch.empty(0)).device
    was_training = encoder.training
    encoder.eval()
    try:
        return encoder(x.to(device)).detach().to("cpu", torch.float32)[0]
    finally:
        encoder.train(was_training)


@torch.no_grad()
def predict_goal_box(encoder, image, current_xy, p: float, t: float, z: float) -> dict:
    """Cut a (current, goal) pair at a chosen ``(p, t, z)`` and let the encoder find the goal.

    Parameters
    ----------
    encoder : torch.nn.Module with ``.crop_size`` = C
        Maps (N, 6, C, C) float in [-1, 1] to (N, 3) ``(p, t, z)`` (a :class:`ptzlab.ptz.models.PTZEncoder`).
        Run in eval mode under ``no_grad`` on its own device; its training mode is restored afterwards.
    image : uint8 array (H, W, 3), H and W >= 2C
        The source image (a photo window or a room view).
    current_xy : (int, int)
        ``(x0, y0)``: top-left pixel of the C x C current view; the view must lie inside the image.
    p, t : float in [0, 1]
        Goal-centre x / y relative to the current view's left / top edge, divided by C (the goal's centre
        lies inside the current view, as in every overlap pair of the protocol).
    z : float in (0, 1]
        Goal side / C (the protocol trains on z in [0.5, 1]; smaller is out of its range). The goal box
        must lie inside the source image.

    Returns
    -------
    dict
        ``true_ptz`` float32 (3,) = (p, t, z) as asked; ``pred_ptz`` float32 (3,) the encoder's output;
        ``iou`` float in [0, 1] between the two boxes (:func:`ptzlab.ptz.metrics.box_iou`);
        ``current_view``, ``goal_view`` uint8 (C, C, 3) for display (the encoder saw the float goal view,
        never re-quantised); ``current_box``, ``goal_box``, ``pred_box`` float64 (4,) ``(x0, y0, x1, y1)``
        in source-image pixels.

    Raises
    ------
    ValueError
        a bad image, a current view or goal box outside the image, p / t / z out of range, or an encoder
        without ``.crop_size``.

    Lesson 2 §5.
    """
    c = _crop_size_of(encoder)
    img, x0, y0 = _check_image_and_view(image, current_xy, c)
    h, w = img.shape[:2]
    p = _check_unit("p", p, 0.0, 1.0)
    t = _check_unit("t", t, 0.0, 1.0)
    z = _check_unit("z", z, 0.0, 1.0, low_open=True)
    goal_box = goal_box_pixels((x0, y0), p, t, z, c)
    if goal_box[0] < 0 or goal_box[1] < 0 or goal_box[2] > w or goal_box[3] > h:
        raise ValueError(
            f"goal box {np.round(goal_box, 2).tolist()} for (p, t, z) = ({p}, {t}, {z}) leaves "
            f"the {w}x{h} image; move the current view or shrink z"
        )

    # the protocol's own crop code: integer copy for the current view, bilinear resampling for the goal
    sampler = PairSampler(img[None], crop_size=c)
    index = torch.zeros(1, dtype=torch.int64)
    current = torch.empty(1, c, c, 3, dtype=torch.uint8)
    gather_crops(sampler.images, current, index, torch.tensor([y0]), torch.tensor([x0]))
    goal = sampler.resample_boxes(
        index, torch.from_numpy(goal_box)[None]
    )  # (1, 3, C, C) in [-1, 1]
    x = pair_input(current, goal)

    pred = _encoder_answer(encoder, x)
    true = torch.tensor([p, t, z], dtype=torch.float32)
    iou = float(box_iou(true[None], pred[None])[0])
    return {
        "true_ptz": true.numpy(),
        "pred_ptz": pred.numpy(),
        "iou": iou,
        "current_view": current[0].numpy(),
        "goal_view": views_to_uint8(goal[0]),
        "current_box": np.array([x0, y0, x0 + c, y0 + c], dtype=np.float64),
        "goal_box": goal_box,
        "pred_box": goal_box_pixels((x0, y0), *pred.tolist(), c),
    }


def _draw_box(ax, box, colour, label=None, lw=2.0, ls="-"):
    from matplotlib.patches import Rectangle

    x0, y0, x1, y1 = (float(v) for v in box)
    # pixel (i, j) covers [j, j+1] x [i, i+1]; imshow puts its centre at (j, i): shift by half a pixel
    ax.add_patch(
        Rectangle(
            (x0 - 0.5, y0 - 0.5),
            x1 - x0,
            y1 - y0,
            fill=False,
            edgecolor=colour,
            lw=lw,
            ls=ls,
            label=label,
        )
    )


def draw_explorer(result: dict, image, fig=None):
    """Draw one :func:`predict_goal_box` result: source image, current view with boxes, goal view.

    Parameters
    ----------
    result : dict returned by :func:`predict_goal_box` for ``image``.
    image : uint8 (H, W, 3) the source image.
    fig : matplotlib Figure to draw into (cleared first); a new one when None.

    Returns
    -------
    matplotlib.figure.Figure with three axes: the source image with the current view (red), the true
    goal box (green) and the predicted one (blue); the current view with the true and predicted boxes
    and the IoU; the goal view as the encoder saw it.

    Lesson 2 §5.
    """
    import matplotlib.pyplot as plt

    if fig is None:
        fig = plt.figure(figsize=(11, 3.9))
    fig.clear()
    axes = fig.subplots(1, 3)
    p, t, z = (float(v) for v in result["true_ptz"])
    pp, pt, pz = (float(v) for v in result["pred_ptz"])

    axes[0].imshow(np.asarray(image))
    _draw_box(axes[0], result["current_box"], CURRENT_COLOR, "current view")
    _draw_box(axes[0], result["goal_box"], GOAL_COLOR, "goal (truth)")
    _draw_box(axes[0], result["pred_box"], PRED_COLOR, "prediction", ls="--")
    axes[0].set_title("source image")
    axes[0].legend(loc="lower right", fontsize=7)

    draw_ptz_boxes(axes[1], result["current_view"], result["true_ptz"], result["pred_ptz"])
    axes[1].set_title(
        f"current view: IoU {result['iou']:.2f}\ntrue ({p:.2f}, {t:.2f}, {z:.2f})  "
        f"pred ({pp:.2f}, {pt:.2f}, {pz:.2f})",
        fontsize=9,
    )
    axes[2].imshow(result["goal_view"])
    axes[2].set_title("goal view (resized to C x C)", fontsize=9)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    fig.tight_layout()  # the first pass resizes the square axes; the second makes room for the two-line title
    return fig


def _check_images(images, crop_size: int) -> np.ndarray:
    imgs = np.asarray(images)
    if imgs.dtype != np.uint8 or imgs.ndim != 4 or imgs.shape[-1] != 3 or len(imgs) == 0:
        raise ValueError(
            f"images must be uint8 (N, H, W, 3) with N >= 1, got dtype {imgs.dtype} "
            f"shape {imgs.shape}"
        )
    if imgs.shape[1] < 2 * crop_size or imgs.shape[2] < 2 * crop_size:
        raise ValueError(
            f"images of {imgs.shape[1]}x{imgs.shape[2]} pixels are smaller than 2C x 2C "
            f"for the encoder's C = {crop_size}"
        )
    return imgs


def ptz_explorer(
    encoder,
    images,
    index: int = 0,
    current_xy=None,
    p: float = 0.5,
    t: float = 0.5,
    z: float = 0.75,
):
    """An ipywidgets explorer: sliders move the goal box ``(p, t, z)`` and the current view.

    Parameters
    ----------
    encoder : PTZ encoder with ``.crop_size`` = C (see :func:`predict_goal_box`).
    images : uint8 (N, H, W, 3), H and W >= 2C (photos or room views).
    index : image shown first; current_xy : its current view's top-left (default: centred);
    p, t, z : the first goal box.

    Returns
    -------
    ptzlab.viz.static_widget.SnapshotBox
        An ``ipywidgets.VBox``: sliders (image, current x / y, p, t, z) in two columns that wrap in a narrow
        notebook column, a line with the IoU, and the figure of :func:`draw_explorer` as a PNG
        ``ipywidgets.Image`` at its true aspect (shrunk to the column's width); a goal box that would leave
        the image is reported in words instead. ``.update()`` redraws and returns the
        :func:`predict_goal_box` result. Its display carries a static picture of the current view.

    Lesson 2 §5.
    """
    import ipywidgets as widgets
    from matplotlib.figure import Figure

    # lazy: heavy optional import (ipywidgets, through ptzlab.viz.static_widget)
    from ptzlab.viz.static_widget import SnapshotBox, fit_image, wrap_row

    c = _crop_size_of(encoder)
    imgs = _check_images(images, c)
    _, h, w, _ = imgs.shape
    if current_xy is None:
        current_xy = ((w - c) // 2, (h - c) // 2)
    style = {"description_width": "90px"}
    layout = widgets.Layout(width="330px")
    controls = {
        "index": widgets.IntSlider(
            value=index, min=0, max=len(imgs) - 1, description="image", style=style, layout=layout
        ),
        "x0": widgets.IntSlider(
            value=int(current_xy[0]),
            min=0,
            max=w - c,
            description="current x0",
            style=style,
            layout=layout,
        ),
        "y0": widgets.IntSlider(
            value=int(current_xy[1]),
            min=0,
            max=h - c,
            description="current y0",
            style=style,
            layout=layout,
        ),
        "p": widgets.FloatSlider(
            value=p,
            min=0.0,
            max=1.0,
            step=0.01,
            description="p (pan, x)",
            style=style,
            layout=layout,
        ),
        "t": widgets.FloatSlider(
            value=t,
            min=0.0,
            max=1.0,
            step=0.01,
            description="t (tilt, y)",
            style=style,
            layout=layout,
        ),
        "z": widgets.FloatSlider(
            value=z, min=0.3, max=1.0, step=0.01, description="z (zoom)", style=style, layout=layout
        ),
    }
    picture = widgets.Image(format="png")
    message = widgets.HTML()
    # drawn off pyplot (no inline auto-display) and shown as PNG bytes: no output capture involved,
    # so it behaves the same in JupyterLab, under nbconvert/nbval and in exported notebooks
    figure = Figure(figsize=(11, 3.9))

    def update(_change=None):
        vals = {k: v.value for k, v in controls.items()}
        image = imgs[vals["index"]]
        try:
            result = predict_goal_box(
                encoder, image, (vals["x0"], vals["y0"]), vals["p"], vals["t"], vals["z"]
            )
        except ValueError as exc:
            message.value = f"<span style='color:#b00'>{exc}</span>"
            return None
        message.value = (
            f"IoU between the true (green) and predicted (blue) box: <b>{result['iou']:.3f}</b>"
        )
        draw_explorer(result, image, figure)
        buffer = io.BytesIO()
        figure.savefig(buffer, format="png", dpi=80)
        fit_image(picture, buffer.getvalue())
        return result

    for control in controls.values():
        control.observe(update, names="value")
    box = SnapshotBox(
        [
            wrap_row(
                [
                    widgets.VBox(list(controls.values())[:3]),
                    widgets.VBox(list(controls.values())[3:]),
                ]
            ),
            message,
            picture,
        ]
    )
    box.update = update
    update()
    return box


@torch.no_grad()
def prediction_gallery(
    encoder,
    images,
    n: int = 8,
    seed: int = 0,
    overlap_prob: float = 1.0,
    cols: int = 4,
    title: str | None = None,
):
    """Random protocol pairs with the encoder's prediction drawn over each current view.

    Parameters
    ----------
    encoder : PTZ encoder with ``.crop_size`` = C.
    images : uint8 (N, H, W, 3), H and W >= 2C.
    n : number of pairs; seed : seed of the pair sampler (same seed, same pairs).
    overlap_prob : share of overlap pairs (1.0 = only pairs with a goal box to draw).
    cols : pairs per figure row (each pair takes two panels: current view, goal view).

    Returns
    -------
    matplotlib.figure.Figure
        per pair the current view drawn by :func:`ptzlab.viz.pairs.draw_ptz_boxes` (true box green,
        predicted blue, IoU; for a no-overlap pair the success circle and "success"/"miss"), then the
        goal view. The figure's
        ``ptz_results`` attribute holds a dict with ``true`` and ``pred`` float32 (n, 3) and ``iou``
        float (n,) (NaN for no-overlap pairs).

    Lesson 2 §4.
    """
    import matplotlib.pyplot as plt

    c = _crop_size_of(encoder)
    imgs = _check_images(images, c)
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1:
        raise ValueError(f"n must be a positive int, got {n!r}")
    if isinstance(cols, bool) or not isinstance(cols, numbers.Integral) or cols < 1:
        raise ValueError(f"cols must be a positive int, got {cols!r}")
    gen = torch.Generator().manual_seed(int(seed))
    x, y, boxes = sample_pairs(
        imgs, int(n), crop_size=c, overlap_prob=overlap_prob, generator=gen, return_boxes=True
    )
    device = next(iter(encoder.parameters()), torch.empty(0)).device
    was_training = encoder.training
    encoder.eval()
    try:
        pred = encoder(x.to(device)).to("cpu", torch.float32)
    finally:
        encoder.train(was_training)
    overlap = boxes["overlap"].cpu().numpy()
    iou = box_iou(y, pred).cpu().numpy().astype(np.float64)
    iou[~overlap] = np.nan
    views = views_to_uint8(x.reshape(n, 2, 3, c, c).reshape(2 * n, 3, c, c)).reshape(n, 2, c, c, 3)

    cols = min(int(cols), int(n))
    rows = -(-int(n) // cols)
    fig, axes = plt.subplots(rows, 2 * cols, figsize=(2.1 * 2 * cols, 2.9 * rows), squeeze=False)
    for k in range(rows * cols):
        ax_cur, ax_goal = axes[k // cols, 2 * (k % cols)], axes[k // cols, 2 * (k % cols) + 1]
        for ax in (ax_cur, ax_goal):
            ax.set_xticks([])
            ax.set_yticks([])
        if k >= n:
            ax_cur.axis("off")
            ax_goal.axis("off")
            continue
        draw_ptz_boxes(ax_cur, views[k, 0], y[k], pred[k])
        ax_goal.imshow(views[k, 1])
        ax_goal.set_title("goal", fontsize=9)
    fig.suptitle(title or "green = true goal box, blue (dashed) = predicted", fontsize=10)
    fig.tight_layout()
    fig.ptz_results = {"true": y.cpu().numpy(), "pred": pred.numpy(), "iou": iou}
    return fig
