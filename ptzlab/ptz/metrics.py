"""How well a PTZ encoder does: box IoU, Overlap-IoU, Non-overlap success, mean +/- std over passes.

A ``(p, t, z)`` row describes an axis-aligned square in the current view (C x C pixels): centre
``(p * C, t * C)``, side ``z * C`` (see :mod:`ptzlab.ptz.crops`). A target with ``z > 0`` is an overlap pair;
a target of ``(0, 0, 0)`` (``z == 0``) is a no-overlap pair.

* **Overlap-IoU** - mean IoU between the predicted and true squares over the overlap pairs.
* **Non-overlap success** - the fraction of no-overlap pairs whose predicted centre ``(p * C, t * C)``
  lies within ``tolerance_px(C) = 10 * C / 128`` pixels (Euclidean, inclusive) of ``(0, 0)``.

Both are fractions in [0, 1]; :func:`evaluate_encoder` reports each as ``[mean, std]`` over passes of
fresh random pairs, as the paper's Table 1 does.
"""

from __future__ import annotations

import numbers

import numpy as np
import torch

from ptzlab.base.progress import progress_bar, wanted
from ptzlab.base.runtime import budget
from ptzlab.ptz.crops import DEFAULT_MIN_ZOOM, DEFAULT_OVERLAP_PROB, PairSampler

__all__ = [
    "tolerance_px",
    "ptz_to_box",
    "box_iou",
    "overlap_iou",
    "nonoverlap_success",
    "mean_std",
    "evaluate_encoder",
]


def tolerance_px(crop_size: int) -> float:
    """Non-overlap success radius in pixels: 10 px at C = 128, scaled by C / 128 (5 px at C = 64).

    Lesson 2 §4.
    """
    if isinstance(crop_size, bool) or not isinstance(crop_size, numbers.Real) or not crop_size > 0:
        raise ValueError(f"crop_size must be a positive number, got {crop_size!r}")
    return 10.0 * float(crop_size) / 128.0


def _ptz_rows(values, name: str) -> torch.Tensor:
    """Any (N, 3) array-like or tensor -> float64 tensor (N, 3) on its device; (3,) becomes (1, 3)."""
    if isinstance(values, torch.Tensor):
        tensor = values.detach()
    else:  # via NumPy so that Python floats keep float64 precision
        try:
            tensor = torch.from_numpy(np.asarray(values, dtype=np.float64))
        except (TypeError, ValueError) as err:
            raise ValueError(f"{name} must be an (N, 3) array of numbers: {err}") from None
    if not (tensor.is_floating_point() or tensor.dtype in (torch.int32, torch.int64, torch.uint8)):
        raise ValueError(f"{name} must hold numbers, got dtype {tensor.dtype}")
    if tensor.ndim == 1 and tensor.shape[0] == 3:
        tensor = tensor[None]
    if tensor.ndim != 2 or tensor.shape[1] != 3:
        raise ValueError(
            f"{name} must have shape (N, 3) of (p, t, z) rows, got {tuple(tensor.shape)}"
        )
    return tensor.to(torch.float64)


def _like_input(result: torch.Tensor, *inputs):
    """Return a tensor when any input was a tensor, else a numpy array."""
    if any(isinstance(v, torch.Tensor) for v in inputs):
        return result
    return result.cpu().numpy()


def ptz_to_box(y, crop_size: int):
    """(p, t, z) rows to boxes in current-view pixels. Lesson 2 §1.

    Parameters
    ----------
    y : array-like or tensor (N, 3)
        ``(p, t, z)``; p, t, z are fractions of the crop side.
    crop_size : int or float
        C.

    Returns
    -------
    float64 (N, 4) ``(x0, y0, x1, y1)`` = centre ``(p C, t C)`` -/+ half the side ``z C``; a tensor if
    ``y`` was a tensor, else a numpy array.
    """
    tolerance_px(crop_size)  # validates crop_size
    rows = _ptz_rows(y, "y")
    cx, cy, half = rows[:, 0] * crop_size, rows[:, 1] * crop_size, rows[:, 2] * crop_size / 2
    return _like_input(torch.stack([cx - half, cy - half, cx + half, cy + half], dim=1), y)


def box_iou(a, b):
    """IoU of the squares described by two sets of (p, t, z) rows (independent of C). Lesson 2 §4.

    Parameters
    ----------
    a, b : array-like or tensor (N, 3)

    Returns
    -------
    float64 (N,) in [0, 1]. A negative zoom counts as side 0; two empty squares have IoU 0.
    A tensor if either input was one, else a numpy array.
    """
    ra, rb = _ptz_rows(a, "a"), _ptz_rows(b, "b")
    if ra.shape != rb.shape:
        raise ValueError(
            f"a and b must have the same shape, got {tuple(ra.shape)} and {tuple(rb.shape)}"
        )
    rb = rb.to(ra.device)
    sa, sb = ra[:, 2].clamp(min=0), rb[:, 2].clamp(min=0)
    overlap_w = (
        torch.minimum(ra[:, 0] + sa / 2, rb[:, 0] + sb / 2)
        - torch.maximum(ra[:, 0] - sa / 2, rb[:, 0] - sb / 2)
    ).clamp(min=0)
    overlap_h = (
        torch.minimum(ra[:, 1] + sa / 2, rb[:, 1] + sb / 2)
        - torch.maximum(ra[:, 1] - sa / 2, rb[:, 1] - sb / 2)
    ).clamp(min=0)
    inter = overlap_w * overlap_h
    union = sa * sa + sb * sb - inter
    iou = torch.where(union > 0, inter / union.clamp(min=1e-300), torch.zeros_like(union))
    return _like_input(iou.clamp(0.0, 1.0), a, b)


def overlap_iou(pred, target) -> float:
    """Mean IoU between predicted and true squares over the pairs whose target zoom is > 0.
    Lesson 2 §4.

    Parameters
    ----------
    pred, target : array-like or tensor (N, 3) of (p, t, z)

    Returns
    -------
    float in [0, 1]; NaN when no target is an overlap pair.
    """
    rp, rt = _ptz_rows(pred, "pred"), _ptz_rows(target, "target")
    if rp.shape != rt.shape:
        raise ValueError(
            f"pred and target must have the same shape, got {tuple(rp.shape)} and {tuple(rt.shape)}"
        )
    rp = rp.to(rt.device)
    keep = rt[:, 2] > 0
    if not bool(keep.any()):
        return float("nan")
    return float(box_iou(rp[keep], rt[keep]).mean())


def nonoverlap_success(pred, target, crop_size: int) -> float:
    """Fraction of no-overlap pairs (target zoom 0, i.e. (0, 0, 0)) with a predicted centre near (0, 0).
    Lesson 2 §4.

    Parameters
    ----------
    pred, target : array-like or tensor (N, 3) of (p, t, z)
    crop_size : int
        C; the tolerance is ``tolerance_px(C) = 10 * C / 128`` pixels, Euclidean, inclusive.

    Returns
    -------
    float in [0, 1]; NaN when no target is a no-overlap pair.
    """
    tol = tolerance_px(crop_size)
    rp, rt = _ptz_rows(pred, "pred"), _ptz_rows(target, "target")
    if rp.shape != rt.shape:
        raise ValueError(
            f"pred and target must have the same shape, got {tuple(rp.shape)} and {tuple(rt.shape)}"
        )
    rp = rp.to(rt.device)
    keep = rt[:, 2] <= 0
    if not bool(keep.any()):
        return float("nan")
    distance = torch.hypot(rp[keep, 0] * crop_size, rp[keep, 1] * crop_size)
    return float((distance <= tol).double().mean())


def mean_std(values) -> list[float]:
    """``[mean, std]`` of a sequence of numbers, as plain floats. Lesson 2 §4.

    The std is the sample standard deviation (``ddof=1``), 0.0 for a single value. NaN entries are
    ignored; an empty sequence (or all NaN) gives ``[nan, nan]``.
    """
    arr = np.asarray(list(values), dtype=np.float64).ravel()
    arr = arr[~np.isnan(arr)]
    if arr.size == 0:
        return [float("nan"), float("nan")]
    std = float(arr.std(ddof=1)) if arr.size > 1 else 0.0
    return [float(arr.mean()), std]


def _model_device(model) -> torch.device | None:
    for tensor in list(model.parameters()) + list(model.buffers()):
        return tensor.device
    return None


def _check_counts(passes, batch_size, seed, pairs_per_pass) -> int:
    """ValueError unless the counts are integers (passes, batch_size >= 1); ``pairs_per_pass`` (default 1000,
    100 under the test flag) checked and returned."""
    for name, value in (("passes", passes), ("batch_size", batch_size), ("seed", seed)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ValueError(f"{name} must be an integer, got {value!r}")
    if passes < 1 or batch_size < 1:
        raise ValueError(
            f"passes and batch_size must be >= 1, got passes={passes}, batch_size={batch_size}"
        )
    if pairs_per_pass is None:
        pairs_per_pass = budget(1000, 100)
    if (
        isinstance(pairs_per_pass, bool)
        or not isinstance(pairs_per_pass, numbers.Integral)
        or pairs_per_pass < 1
    ):
        raise ValueError(f"pairs_per_pass must be an integer >= 1, got {pairs_per_pass!r}")
    return pairs_per_pass


@torch.no_grad()
def _answers(
    model,
    sampler: PairSampler,
    pairs: int,
    batch_size: int,
    overlap_prob: float,
    generator,
    min_zoom: float,
    bar=None,
):
    """The model's answers float (pairs, 3) and the truth (pairs, 3) on ``pairs`` fresh pairs drawn in batches
    (``bar``, a progress bar or None, advances by each batch's pairs)."""
    preds, targets = [], []
    remaining = pairs
    while remaining > 0:
        count = min(batch_size, remaining)
        x, y = sampler.sample(count, overlap_prob, generator, min_zoom=min_zoom)
        preds.append(model(x).float().reshape(count, 3))
        targets.append(y)
        remaining -= count
        if bar is not None:
            bar.update(count)
    return torch.cat(preds), torch.cat(targets)


def _pairs_bar(passes: int, pairs_per_pass: int, progress):
    """The progress bar of :func:`evaluate_encoder`: every pair of every pass (disabled unless ``wanted``)."""
    desc = f"evaluate {passes} pass{'es' if passes > 1 else ''}"
    return progress_bar(
        total=int(passes) * int(pairs_per_pass),
        desc=desc,
        unit="pair",
        disable=not wanted(progress),
    )


def evaluate_encoder(
    model,
    images,
    crop_size: int | None = None,
    passes: int = 5,
    pairs_per_pass: int | None = None,
    seed: int = 0,
    device=None,
    batch_size: int = 256,
    overlap_prob: float = DEFAULT_OVERLAP_PROB,
    progress: bool | None = None,
    min_zoom: float = DEFAULT_MIN_ZOOM,
) -> dict:
    """Table-1 metrics of a PTZ encoder on a set of test images. Lesson 2 §4.

    Parameters
    ----------
    model : torch.nn.Module
        Maps (B, 6, C, C) float32 in [-1, 1] to (B, 3) ``(p, t, z)``. Run in eval mode under
        ``torch.no_grad``; its train/eval mode is restored afterwards.
    images : uint8 (N, H, W, 3), H, W >= 2C (numpy or torch)
    crop_size : int, optional
        C; default ``model.crop_size`` (a mismatch with it is an error), else ``min(H, W) // 2``.
    passes : int >= 1
        Independent passes of fresh random pairs (pass k uses a generator seeded ``seed + k``).
    pairs_per_pass : int, optional
        Default 1000 (100 under the test flag).
    seed : int
    device : torch.device or str, optional
        Where to run; default the model's device.
    batch_size : int
        Pairs per forward pass.
    overlap_prob : float
        Fraction of overlap pairs (2/3, the protocol's mix).
    progress : bool or None
        Show a text progress bar over the pairs of all passes (None: in a notebook kernel only,
        :func:`ptzlab.base.progress.wanted`).
    min_zoom : float in (0, 1]
        Smallest zoom of in-view test pairs (0.5: the protocol and Table 1; lower asks about far goals).

    Returns
    -------
    dict
        ``{'overlap_iou': [mean, std], 'nonoverlap_success': [mean, std], 'passes': passes,
        'pairs_per_pass': pairs_per_pass, 'crop_size': C, 'per_pass': {...lists of floats...}}``;
        fractions in [0, 1], std over passes (see :func:`mean_std`).
    """
    pairs_per_pass = _check_counts(passes, batch_size, seed, pairs_per_pass)
    model_c = getattr(model, "crop_size", None)
    if crop_size is None:
        crop_size = model_c
    elif model_c is not None and int(model_c) != int(crop_size):
        raise ValueError(f"crop_size {crop_size} does not match the model's crop_size {model_c}")
    if device is None:
        device = _model_device(model) or torch.device("cpu")
    device = torch.device(device)
    sampler = PairSampler(images, crop_size, device=device)
    c = sampler.crop_size

    was_training = model.training
    model.eval()
    ious, successes = [], []
    bar = _pairs_bar(passes, pairs_per_pass, progress)
    try:
        for k in range(passes):
            generator = torch.Generator().manual_seed(int(seed) + k)
            pred, target = _answers(
                model,
                sampler,
                int(pairs_per_pass),
                batch_size,
                overlap_prob,
                generator,
                min_zoom,
                bar,
            )
            ious.append(overlap_iou(pred, target))
            successes.append(nonoverlap_success(pred, target, c))
    finally:
        bar.close()
        model.train(was_training)
    return {
        "overlap_iou": mean_std(ious),
        "nonoverlap_success": mean_std(successes),
        "passes": int(passes),
        "pairs_per_pass": int(pairs_per_pass),
        "crop_size": int(c),
        "per_pass": {
            "overlap_iou": [float(v) for v in ious],
            "nonoverlap_success": [float(v) for v in successes],
        },
    }
