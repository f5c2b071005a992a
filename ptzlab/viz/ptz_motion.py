"""Why PTZ is the right representation for navigation: moving forward looks like a zoom, turning like a pan.

For the world's pinhole camera (horizontal field of view ``fov``, focal length ``S / (2 tan(fov/2))``
pixels, looking level):

* **Turning** by an angle ``a`` (counter-clockwise = left) moves the new view's centre to the column of the
  direction ``a`` in the old view: the goal view is, to first order, the old view panned, i.e. a crop of
  the same size whose centre sits at ``p = (1 - tan(a) / tan(fov/2)) / 2`` of the width, ``t = 1/2``,
  ``z = 1``.
* **Moving forward** by ``d`` metres towards a wall ``D`` metres ahead magnifies it ``D / (D - d)`` times
  about the image centre (the focus of expansion): the goal view is the centre crop of side
  ``z = (D - d) / D``, ``p = t = 1/2``.

These are exactly the (pan, tilt, zoom) labels of :mod:`ptzlab.ptz.crops`, so a network that regresses PTZ from
two views measures the agent's motion. :func:`expected_ptz` computes the label from two poses,
:func:`crop_ptz` cuts that box out of the first view so it can be compared with the second, and
:func:`plot_ptz_motion` shows the three side by side.
"""

from __future__ import annotations

import numpy as np

from ptzlab.viz.layout_checks import check_pose, check_walls
from ptzlab.world.render import ray_distances


def turn_ptz(angle: float, fov_deg: float = 90.0) -> np.ndarray:
    """PTZ label of the view after turning by ``angle`` radians (positive = left), seen in the current view.

    Returns
    -------
    numpy.ndarray
        float64 (3,) ``(p, t, z)``: ``p = (1 - tan(angle) / tan(fov/2)) / 2``, ``t = 0.5``, ``z = 1``.

    Lesson 4 §5.
    """
    if not (0 < fov_deg < 180):
        raise ValueError(f"fov_deg must lie in (0, 180), got {fov_deg!r}")
    if not abs(angle) < np.radians(fov_deg) / 2:
        raise ValueError(
            f"a turn of {np.degrees(angle):.1f} deg leaves the {fov_deg:.0f} deg view: the goal "
            f"centre would not be in the current view"
        )
    return np.array([(1 - np.tan(angle) / np.tan(np.radians(fov_deg) / 2)) / 2, 0.5, 1.0])


def forward_ptz(depth: float, step: float) -> np.ndarray:
    """PTZ label of the view after moving ``step`` metres towards a wall ``depth`` metres ahead.

    Returns
    -------
    numpy.ndarray
        float64 (3,) ``(0.5, 0.5, (depth - step) / depth)``.

    Lesson 4 §5.
    """
    if not (np.isfinite(depth) and depth > 0):
        raise ValueError(f"depth must be a positive number of metres, got {depth!r}")
    if not (0 <= step < depth):
        raise ValueError(f"step must lie in [0, depth={depth:.3f}) metres, got {step!r}")
    return np.array([0.5, 0.5, (depth - step) / depth])


def expected_ptz(layout, before, after, fov_deg: float = 90.0) -> np.ndarray:
    """The geometric PTZ label relating the views at two poses that differ by a pure turn or a pure step.

    Parameters
    ----------
    layout : Layout-like
        ``walls`` (M, 4), used for the depth straight ahead of ``before``.
    before, after : array-like of 3 floats
        ``(x, y, heading)`` poses; ``after`` is a turn in place, or a move along ``before``'s heading.
    fov_deg : float
        The camera's horizontal field of view (90 in :mod:`ptzlab.world`).

    Returns
    -------
    numpy.ndarray
        float64 (3,) ``(p, t, z)`` of the ``after`` view inside the ``before`` view; ``(0.5, 0.5, 1)`` when
        the poses are equal (e.g. a blocked step).

    Raises
    ------
    ValueError
        The poses differ by both a turn and a move, or by a move that is not straight ahead.

    Lesson 4 §5.
    """
    x0, y0, h0 = check_pose(before)
    x1, y1, h1 = check_pose(after)
    turn = float(np.angle(np.exp(1j * (h1 - h0))))
    move = np.array([x1 - x0, y1 - y0])
    ahead = float(move @ [np.cos(h0), np.sin(h0)])
    sideways = float(move @ [-np.sin(h0), np.cos(h0)])
    moved, turned = np.hypot(*move) > 1e-6, abs(turn) > 1e-6
    if moved and turned:
        raise ValueError(
            "the poses differ by both a turn and a move; expected_ptz handles one at a time"
        )
    if moved and (abs(sideways) > 1e-6 or ahead < 0):
        raise ValueError(
            f"the move is not straight ahead (ahead {ahead:.3f} m, sideways {sideways:.3f} m)"
        )
    if turned:
        return turn_ptz(turn, fov_deg)
    if moved:
        depth = float(ray_distances(check_walls(layout.walls), (x0, y0), [h0])[0])
        return forward_ptz(depth, ahead)
    return np.array([0.5, 0.5, 1.0])


def ptz_box(ptz, size: int) -> np.ndarray:
    """``(x0, y0, x1, y1)`` in pixels of the box a ``(p, t, z)`` label marks in an S x S view (float64 (4,)):
    :func:`ptzlab.ptz.metrics.ptz_to_box` of one label, whose zoom must be positive. Lesson 4 §5."""
    # lazy: torch (through ptzlab.ptz.metrics); ptzlab.viz.ptz_motion stays torch-free to import
    from ptzlab.ptz.metrics import ptz_to_box

    row = np.asarray(ptz, dtype=float).reshape(1, 3)
    if not row[0, 2] > 0:
        raise ValueError(f"zoom z must be positive, got {float(row[0, 2])}")
    return ptz_to_box(row, size)[0]


def crop_ptz(image: np.ndarray, ptz):
    """Cut the box a PTZ label marks out of ``image`` and resize it to the image's size (bilinear).

    Parameters
    ----------
    image : numpy.ndarray
        uint8 (S, S, 3) view.
    ptz : array-like of 3 floats
        ``(p, t, z)``: box centre at ``(p S, t S)`` pixels, side ``z S``.

    Returns
    -------
    crop : numpy.ndarray
        uint8 (S, S, 3); pixels whose source lies outside the image are 0.
    valid : numpy.ndarray
        bool (S, S): where the source pixel lay inside the image.

    Lesson 4 §5.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3 or img.shape[0] != img.shape[1]:
        raise ValueError(
            f"image must be a square uint8 (S, S, 3) view, got {img.dtype} {img.shape}"
        )
    s = img.shape[0]
    x0, y0, x1, y1 = ptz_box(ptz, s)
    centres = (np.arange(s) + 0.5) / s
    xs = x0 + centres * (x1 - x0) - 0.5  # source pixel coordinates (pixel centres at integers)
    ys = y0 + centres * (y1 - y0) - 0.5
    valid = ((ys >= -0.5) & (ys <= s - 0.5))[:, None] & ((xs >= -0.5) & (xs <= s - 0.5))[None, :]
    xs, ys = np.clip(xs, 0, s - 1), np.clip(ys, 0, s - 1)
    xi, yi = np.minimum(xs.astype(int), s - 2), np.minimum(ys.astype(int), s - 2)
    fx, fy = (xs - xi)[None, :, None], (ys - yi)[:, None, None]
    f = img.astype(np.float64)
    top = f[yi][:, xi] * (1 - fx) + f[yi][:, xi + 1] * fx
    bottom = f[yi + 1][:, xi] * (1 - fx) + f[yi + 1][:, xi + 1] * fx
    crop = np.rint(top * (1 - fy) + bottom * fy).astype(np.uint8)
    crop[~valid] = 0
    return crop, valid


def ptz_match(before: np.ndarray, after: np.ndarray, ptz) -> dict:
    """How well the PTZ crop of ``before`` predicts ``after`` (both uint8 (S, S, 3)).

    Returns
    -------
    dict
        ``'crop_error'``: mean absolute difference (0-255 scale) between the crop and ``after`` over the
        crop's valid pixels; ``'raw_error'``: the same between ``before`` and ``after`` unchanged, over the
        same pixels. A crop error well below the raw error means the PTZ box explains the motion.

    Lesson 4 §5.
    """
    crop, valid = crop_ptz(before, ptz)
    after = np.asarray(after)
    if after.shape != crop.shape or after.dtype != np.uint8:
        raise ValueError(
            f"after must be uint8 {crop.shape} like before, got {after.dtype} {after.shape}"
        )
    if not valid.any():
        raise ValueError("the PTZ box lies wholly outside the view")
    diff_crop = np.abs(crop.astype(float) - after)[valid].mean()
    diff_raw = np.abs(np.asarray(before, float) - after)[valid].mean()
    return {"crop_error": float(diff_crop), "raw_error": float(diff_raw)}


def plot_ptz_motion(before: np.ndarray, after: np.ndarray, ptz, title: str = "", axes=None):
    """Three panels: the current view with the PTZ box, the view after the action, and the box's crop.

    Parameters
    ----------
    before, after : numpy.ndarray
        uint8 (S, S, 3) views before and after one action.
    ptz : array-like of 3 floats
        The label ``(p, t, z)`` (e.g. from :func:`expected_ptz`).
    title : str
        Prefix of the first panel's title (e.g. the action's name).
    axes : sequence of 3 matplotlib Axes or None
        None makes a new 1 x 3 figure.

    Returns
    -------
    list of matplotlib.axes.Axes

    Lesson 4 §5.
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    if axes is None:
        _, axes = plt.subplots(1, 3, figsize=(9, 3.2))
    axes = list(np.ravel(axes))
    if len(axes) != 3:
        raise ValueError(f"axes must hold 3 Axes, got {len(axes)}")
    s = np.asarray(before).shape[0]
    crop, _ = crop_ptz(before, ptz)
    match = ptz_match(before, after, ptz)
    p, t, z = np.asarray(ptz, dtype=float)
    x0, y0, x1, y1 = ptz_box(ptz, s)
    axes[0].imshow(before)
    axes[0].add_patch(
        Rectangle(
            (x0 - 0.5, y0 - 0.5), x1 - x0, y1 - y0, fill=False, color="yellow", lw=2, gid="ptz_box"
        )
    )
    axes[0].set_title(
        f"{title} current view\nbox p={p:.2f} t={t:.2f} z={z:.2f}".strip(), fontsize=9
    )
    axes[1].imshow(after)
    axes[1].set_title("view after the action", fontsize=9)
    axes[2].imshow(crop)
    axes[2].set_title(
        f"crop of the box, resized\nerror {match['crop_error']:.0f} vs {match['raw_error']:.0f} "
        f"unmoved",
        fontsize=9,
    )
    for ax in axes:
        ax.set_xlim(-0.5, s - 0.5)
        ax.set_ylim(s - 0.5, -0.5)
        ax.set_xticks([])
        ax.set_yticks([])
    return axes


def encoder_ptz(encoder, before, after) -> np.ndarray:
    """Ask a PTZ encoder for the label relating two views (what a trained network says about a motion).

    Parameters
    ----------
    encoder : torch.nn.Module
        A PTZ encoder (``ptzlab.load_encoder``) with ``.crop_size`` C: (N, 6, C, C) in [-1, 1] -> (N, 3).
    before, after : numpy.ndarray
        uint8 (S, S, 3) or (N, S, S, 3) views; resized to C x C (area averaging) when S != C.

    Returns
    -------
    numpy.ndarray
        float32 (3,) or (N, 3) predicted ``(p, t, z)`` in [0, 1].

    Lesson 4 §5.
    """
    import cv2
    import torch

    # lazy: heavy import (torch, through ptzlab.ptz.crops); ptzlab.viz.ptz_motion stays torch-free to import
    from ptzlab.ptz.crops import pair_input

    single = np.asarray(before).ndim == 3
    views = []
    for name, v in (("before", before), ("after", after)):
        v = np.asarray(v)
        v = v[None] if v.ndim == 3 else v
        if v.dtype != np.uint8 or v.ndim != 4 or v.shape[-1] != 3 or v.shape[1] != v.shape[2]:
            raise ValueError(
                f"{name} must be uint8 (S, S, 3) or (N, S, S, 3) views, got {v.dtype} {v.shape}"
            )
        views.append(v)
    if views[0].shape != views[1].shape:
        raise ValueError(
            f"before and after must have the same shape, got {views[0].shape} and {views[1].shape}"
        )
    c = int(getattr(encoder, "crop_size", views[0].shape[1]))
    if views[0].shape[1] != c:
        views = [
            np.stack([cv2.resize(img, (c, c), interpolation=cv2.INTER_AREA) for img in v])
            for v in views
        ]
    device = next(encoder.parameters()).device
    with torch.no_grad():
        out = encoder(pair_input(views[0], views[1]).to(device)).float().cpu().numpy()
    return out[0] if single else out
