"""Pictures of PTZ crop pairs: where the two views come from, and a true vs predicted goal box.

* :func:`plot_crop_pairs` - for a few random pairs: the source image with the current box (red) and the
  goal box (green), then the current and goal views, titled with the label (p, t, z).
* :func:`draw_ptz_boxes` - on one current view, the true goal box (green) and a predicted one (blue),
  with their IoU in the title; for a no-overlap pair, the success circle around (0, 0) instead.
"""

from __future__ import annotations

import numpy as np
import torch

from ptzlab.ptz.crops import DEFAULT_OVERLAP_PROB, PairSampler, views_to_uint8
from ptzlab.ptz.metrics import box_iou, ptz_to_box, tolerance_px

__all__ = ["plot_crop_pairs", "draw_ptz_boxes", "CURRENT_COLOR", "GOAL_COLOR", "PRED_COLOR"]

CURRENT_COLOR = "red"
GOAL_COLOR = "limegreen"
PRED_COLOR = "deepskyblue"


def _as_hwc_uint8(view) -> np.ndarray:
    """A view as uint8 (H, W, 3): accepts uint8 (H, W, 3) or float (3, H, W) in [-1, 1]."""
    if isinstance(view, torch.Tensor):
        view = view.detach().cpu()
        if view.dtype != torch.uint8:
            return views_to_uint8(view)
        view = view.numpy()
    view = np.asarray(view)
    if view.dtype == np.uint8 and view.ndim == 3 and view.shape[-1] == 3:
        return view
    if np.issubdtype(view.dtype, np.floating) and view.ndim == 3 and view.shape[0] == 3:
        return views_to_uint8(view)
    raise ValueError(
        f"a view must be uint8 (H, W, 3) or float (3, H, W) in [-1, 1], got {view.dtype} {tuple(view.shape)}"
    )


def _rectangle(ax, box, color, linestyle="-", linewidth=2.0):
    from matplotlib.patches import Rectangle

    # boxes are in continuous pixel coordinates (pixel centres at k + 0.5); imshow puts centres at k
    x0, y0, x1, y1 = (float(v) for v in box)
    ax.add_patch(
        Rectangle(
            (x0 - 0.5, y0 - 0.5),
            x1 - x0,
            y1 - y0,
            fill=False,
            edgecolor=color,
            linewidth=linewidth,
            linestyle=linestyle,
        )
    )


def _ptz_text(ptz) -> str:
    p, t, z = (float(v) for v in ptz)
    return f"({p:.2f}, {t:.2f}, {z:.2f})"


def draw_ptz_boxes(ax, current_view, true_ptz, pred_ptz=None):
    """Draw a current view with the true goal box (green) and, optionally, a predicted box (blue).

    Parameters
    ----------
    ax : matplotlib Axes
    current_view : uint8 (C, C, 3), or float (3, C, C) in [-1, 1] (e.g. ``x[k, :3]``)
    true_ptz : sequence of 3 floats, (p, t, z); (0, 0, 0) means no overlap
    pred_ptz : sequence of 3 floats, optional

    Returns
    -------
    float or None
        The IoU of the two boxes for an overlap pair, whether the prediction succeeds (1.0 / 0.0) for a
        no-overlap pair, None without a prediction. The title says the same in words.

    Lesson 3 §4.
    """
    view = _as_hwc_uint8(current_view)
    c = view.shape[0]
    true_row = np.asarray(torch.as_tensor(true_ptz).detach().cpu(), dtype=np.float64).reshape(-1)
    if true_row.shape != (3,):
        raise ValueError(f"true_ptz must be three numbers (p, t, z), got shape {true_row.shape}")
    ax.imshow(view, interpolation="nearest")
    ax.set_xlim(-0.5, c - 0.5)
    ax.set_ylim(c - 0.5, -0.5)
    ax.set_xticks([])
    ax.set_yticks([])
    overlap = true_row[2] > 0
    if overlap:
        _rectangle(ax, ptz_to_box(true_row[None], c)[0], GOAL_COLOR)
    result, title = None, f"true {_ptz_text(true_row)}" if overlap else "no overlap"
    if pred_ptz is not None:
        pred_row = np.asarray(torch.as_tensor(pred_ptz).detach().cpu(), dtype=np.float64).reshape(
            -1
        )
        if pred_row.shape != (3,):
            raise ValueError(
                f"pred_ptz must be three numbers (p, t, z), got shape {pred_row.shape}"
            )
        _rectangle(ax, ptz_to_box(pred_row[None], c)[0], PRED_COLOR, linestyle="--")
        if overlap:
            result = float(box_iou(pred_row[None], true_row[None])[0])
            title = f"IoU {result:.2f}\ntrue {_ptz_text(true_row)}\npred {_ptz_text(pred_row)}"
        else:
            from matplotlib.patches import Circle

            tol = tolerance_px(c)
            ax.add_patch(Circle((-0.5, -0.5), tol, fill=False, edgecolor=GOAL_COLOR, linewidth=2.0))
            ax.plot(
                [pred_row[0] * c - 0.5],
                [pred_row[1] * c - 0.5],
                "o",
                color=PRED_COLOR,
                clip_on=False,
            )
            result = float(np.hypot(pred_row[0] * c, pred_row[1] * c) <= tol)
            title = f"no overlap: {'success' if result else 'miss'}\npred {_ptz_text(pred_row)}"
    ax.set_title(title, fontsize=8)
    return result


def plot_crop_pairs(
    images,
    n: int = 4,
    crop_size: int | None = None,
    seed: int = 0,
    pred=None,
    overlap_prob: float = DEFAULT_OVERLAP_PROB,
):
    """A figure of ``n`` random crop pairs, one row each: source with boxes | current view | goal view.

    Parameters
    ----------
    images : uint8 (N, H, W, 3), H, W >= 2C (numpy or torch)
    n : int >= 1
        Number of pairs (rows).
    crop_size : int, optional
        C; default ``min(H, W) // 2``.
    seed : int
        The pairs are ``PairSampler(images, C).sample(n, overlap_prob, torch.Generator().manual_seed(seed))``,
        so the same call always shows the same pairs.
    pred : torch.nn.Module, callable or array (n, 3), optional
        An encoder (called on the pairs' (n, 6, C, C) input under ``torch.no_grad``) or its predictions;
        adds a fourth column drawing true (green) and predicted (blue) boxes with :func:`draw_ptz_boxes`.
    overlap_prob : float in [0, 1]

    Returns
    -------
    matplotlib.figure.Figure

    Lesson 2 §1.
    """
    import matplotlib.pyplot as plt

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    sampler = PairSampler(images, crop_size)
    x, y, boxes = sampler.sample(
        n, overlap_prob, torch.Generator().manual_seed(int(seed)), return_boxes=True
    )
    predictions = None
    if pred is not None:
        if callable(pred):
            was_training = getattr(pred, "training", False)
            if hasattr(pred, "eval"):
                pred.eval()
            try:
                with torch.no_grad():
                    predictions = pred(x).detach().float().cpu().numpy()
            finally:
                if hasattr(pred, "train"):
                    pred.train(was_training)
        else:
            predictions = np.asarray(torch.as_tensor(pred).detach().cpu(), dtype=np.float64)
        if predictions.shape != (n, 3):
            raise ValueError(
                f"pred must give (n, 3) = ({n}, 3) predictions, got shape {predictions.shape}"
            )

    columns = 3 if predictions is None else 4
    fig, axes = plt.subplots(n, columns, figsize=(2.6 * columns, 2.6 * n + 0.3), squeeze=False)
    source = sampler.images
    x_cpu, y_cpu = x.cpu(), y.cpu()
    for k in range(n):
        index = int(boxes["index"][k])
        ax = axes[k, 0]
        ax.imshow(source[index].cpu().numpy(), interpolation="nearest")
        _rectangle(ax, boxes["current"][k].cpu(), CURRENT_COLOR)
        _rectangle(ax, boxes["goal"][k].cpu(), GOAL_COLOR, linestyle="--")
        kind = "overlap" if bool(boxes["overlap"][k]) else "no overlap"
        ax.set_title(f"image {index}: {kind}", fontsize=8)
        axes[k, 1].imshow(views_to_uint8(x_cpu[k, :3]), interpolation="nearest")
        axes[k, 1].set_title(f"current  (p, t, z) = {_ptz_text(y_cpu[k])}", fontsize=8)
        axes[k, 2].imshow(views_to_uint8(x_cpu[k, 3:]), interpolation="nearest")
        axes[k, 2].set_title("goal (resized to C x C)", fontsize=8)
        for a in axes[k, :3]:
            a.set_xticks([])
            a.set_yticks([])
        if predictions is not None:
            draw_ptz_boxes(axes[k, 3], x_cpu[k, :3], y_cpu[k], predictions[k])
    fig.suptitle("PTZ crop pairs: current view (red), goal view (green)", fontsize=10)
    fig.tight_layout()
    return fig
