"""A learning-free PTZ baseline: find the goal view inside the current view by brute-force template matching.

:class:`TemplateMatcher` answers the PTZ question the way a classical vision pipeline would, with no
training at all, and behaves like an encoder (``module(x)`` maps (N, 6, C, C) in [-1, 1] to (N, 3)
``(p, t, z)``; ``module.crop_size`` is C), so ``ptzlab.ptz.metrics.evaluate_encoder`` and Table 1's
evaluation score it on the same pairs as the networks. For each pair it tries every placement that the
protocol's overlap pairs can have (``docs/protocol.md``, "Crop pairs") and keeps the one whose pixels differ
least from the goal (mean squared difference, pixels in [0, 1]):

* **in view** - the goal shrunk to side s (every integer side from ``min_zoom * C`` to C, ``cv2.resize``
  with area averaging) slid over every integer position inside the current view
  (:func:`best_in_view_placement`, ``cv2.matchTemplate``), refined to sub-pixel position and side by a
  parabola through the best score and its neighbours;
* **partial** - the goal at zoom 1 shifted by every integer (dx, dy) that keeps its centre inside the
  current view, compared over the overlapping part only (:func:`best_partial_placement`, all shifts at
  once by zero-padded FFT cross-correlation).

If even the best placement differs by more than ``threshold``, the answer is "no overlap", (0, 0, 0).
:meth:`TemplateMatcher.calibrate` picks the threshold on pairs of training noise (never on a test
domain), as an encoder learns its answers from noise.

What it is for: a reference that says how much of Table 1's task the pixels alone settle. It is exact
where the goal's pixels appear unchanged (noise, photos) and fails where many placements look alike
(textureless walls, repeated textures) - the cases ``experiments/nonoverlap_ambiguity.py`` counts. About
20 ms per pair on one core at C = 64, some twenty times an encoder's time (about 1 ms, width 16).
"""

from __future__ import annotations

import numbers

import cv2
import numpy as np
import torch

from ptzlab.base.progress import progress_bar, wanted
from ptzlab.ptz.crops import (
    DEFAULT_MIN_ZOOM,
    check_min_zoom,
    sample_pairs,
    thread_pool,
    views_to_uint8,
)
from ptzlab.ptz.metrics import nonoverlap_success, overlap_iou

#: Pairs :meth:`TemplateMatcher.calibrate` searches between two updates of its progress bar.
CALIBRATE_CHUNK = 64


def _parabola_offset(left: float, mid: float, right: float) -> float:
    """Sub-sample offset in [-0.5, 0.5] of the minimum of the parabola through three equally spaced values."""
    curvature = left - 2.0 * mid + right
    if not np.isfinite(curvature) or curvature <= 0:
        return 0.0
    return float(np.clip(0.5 * (left - right) / curvature, -0.5, 0.5))


def best_in_view_placement(
    current: np.ndarray, goal: np.ndarray, sides
) -> tuple[float, float, float, float]:
    """Best in-view placement of ``goal`` inside ``current``. Lesson 2 §4.

    Parameters
    ----------
    current, goal : float32 (C, C, 3), pixels in [0, 1]
    sides : increasing integer goal sides in pixels to try (each in [1, C])

    Returns
    -------
    (x0, y0, side, mse) : the goal box's top-left corner and side in current-view pixels (continuous,
    sub-pixel refined) and the per-pixel mean squared difference of the best placement (float).
    """
    c = current.shape[0]
    sides = [int(s) for s in sides]
    best_scores, best = [], None  # best: (score, score map, x, y) of the best side so far
    for s in sides:
        template = goal if s == c else cv2.resize(goal, (s, s), interpolation=cv2.INTER_AREA)
        sq = cv2.matchTemplate(current, template, cv2.TM_SQDIFF) / (s * s * 3)
        _, _, (x, y), _ = cv2.minMaxLoc(sq)  # minMaxLoc: (min, max, min_loc (x, y), max_loc)
        best_scores.append(float(sq[y, x]))
        if best is None or best_scores[-1] < best[0]:
            best = (best_scores[-1], sq, x, y)
    k = int(np.argmin(best_scores))
    (_, sq, x, y), s = best, float(sides[k])
    dx = _parabola_offset(sq[y, x - 1], sq[y, x], sq[y, x + 1]) if 0 < x < sq.shape[1] - 1 else 0.0
    dy = _parabola_offset(sq[y - 1, x], sq[y, x], sq[y + 1, x]) if 0 < y < sq.shape[0] - 1 else 0.0
    ds = 0.0
    if 0 < k < len(sides) - 1 and sides[k + 1] - sides[k] == sides[k] - sides[k - 1]:
        ds = _parabola_offset(best_scores[k - 1], best_scores[k], best_scores[k + 1]) * (
            sides[k + 1] - sides[k]
        )
    return x + dx - ds / 2, y + dy - ds / 2, s + ds, best_scores[k]


def best_partial_placement(
    current: np.ndarray, goal: np.ndarray, max_shift: int | None = None, chunk: int = 250
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best zoom-1 placement of each goal, compared over the part that overlaps the current view.
    Lesson 2 §4.

    For a shift (dx, dy) goal pixel (row u, column v) lands on current pixel (u + dy, v + dx); the squared
    difference over the overlap is sum(cur^2) + sum(goal^2) - 2 sum(cur * goal), each sum a
    cross-correlation, computed for all shifts at once with zero-padded FFTs.

    Parameters
    ----------
    current, goal : float32 (N, C, C, 3), pixels in [0, 1]
    max_shift : largest |dx|, |dy| tried; default C // 2 (the goal's centre inside the current view, the
        protocol's partial pairs: 25-100 % of the goal overlaps)
    chunk : pairs per FFT batch (memory)

    Returns
    -------
    (dx, dy, mse) : int64 (N,), int64 (N,), float64 (N,) - the best shift and its per-pixel mean squared
    difference over the overlap.
    """
    n, c = len(current), current.shape[1]
    max_shift = c // 2 if max_shift is None else int(max_shift)
    if not 0 <= max_shift < c:
        raise ValueError(f"max_shift must be in [0, C) = [0, {c}), got {max_shift}")
    size = 2 * c
    shifts = np.arange(-max_shift, max_shift + 1)
    index = shifts % size
    counts = (c - np.abs(shifts))[:, None] * (c - np.abs(shifts))[None, :] * 3
    ones = np.zeros((size, size))
    ones[:c, :c] = 1
    f_ones = np.fft.rfft2(ones)[None, None]

    def corr(fa, fb):  # corr(a, b)[s] = sum_u b[u] a[u + s], summed over channels
        return np.fft.irfft2(fa * np.conj(fb), s=(size, size)).sum(axis=1)

    best_dx, best_dy, best_mse = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n)
    for start in range(0, n, chunk):
        stop = min(start + chunk, n)
        cur = np.zeros((stop - start, 3, size, size))
        g = np.zeros_like(cur)
        cur[:, :, :c, :c] = current[start:stop].transpose(0, 3, 1, 2)
        g[:, :, :c, :c] = goal[start:stop].transpose(0, 3, 1, 2)
        sq = (
            corr(np.fft.rfft2(cur**2), f_ones)
            + corr(f_ones, np.fft.rfft2(g**2))
            - 2 * corr(np.fft.rfft2(cur), np.fft.rfft2(g))
        )
        mse = np.maximum(sq[:, index][:, :, index], 0) / counts  # (n, dy, dx)
        flat = mse.reshape(len(cur), -1).argmin(axis=1)
        iy, ix = np.unravel_index(flat, mse.shape[1:])
        best_dy[start:stop], best_dx[start:stop] = shifts[iy], shifts[ix]
        best_mse[start:stop] = mse.reshape(len(cur), -1)[np.arange(len(cur)), flat]
    return best_dx, best_dy, best_mse


def views_as_float(x: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (N, 6, C, C) in [-1, 1] -> (current, goal), each float32 (N, C, C, 3) in [0, 1] (uint8 levels).

    Lesson 2 §4.
    """
    return (
        views_to_uint8(x[:, :3]).astype(np.float32) / 255,
        views_to_uint8(x[:, 3:]).astype(np.float32) / 255,
    )


class TemplateMatcher(torch.nn.Module):
    """Brute-force template matching with the PTZ encoder's interface (see the module docstring).
    Lesson 2 §4.

    Parameters
    ----------
    crop_size : int >= 8, the view side C
    threshold : float >= 0 or None
        Largest best-placement mean squared difference still answered as an overlap; None until
        :meth:`calibrate` sets it (answering before is an error).
    min_zoom : float in (0, 1], smallest in-view zoom searched (0.5, the protocol's)
    workers : int >= 1, threads a batch is split over (OpenCV and NumPy's FFT release the GIL); the
        answers do not depend on it
    """

    def __init__(
        self,
        crop_size: int,
        threshold: float | None = None,
        min_zoom: float = DEFAULT_MIN_ZOOM,
        workers: int = 1,
    ):
        super().__init__()
        if (
            isinstance(crop_size, bool)
            or not isinstance(crop_size, numbers.Integral)
            or crop_size < 8
        ):
            raise ValueError(f"crop_size must be an integer >= 8, got {crop_size!r}")
        if isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        self.workers = int(workers)
        self.crop_size = int(crop_size)
        self.min_zoom = check_min_zoom(min_zoom)
        self.threshold = None if threshold is None else self._check_threshold(threshold)
        first = max(1, int(np.ceil(self.min_zoom * self.crop_size)))
        self.sides = list(range(first, self.crop_size + 1))

    @staticmethod
    def _check_threshold(threshold) -> float:
        if (
            isinstance(threshold, bool)
            or not isinstance(threshold, numbers.Real)
            or not threshold >= 0
        ):
            raise ValueError(f"threshold must be a number >= 0, got {threshold!r}")
        return float(threshold)

    def _check_input(self, x) -> torch.Tensor:
        x = torch.as_tensor(x)
        c = self.crop_size
        if x.ndim != 4 or x.shape[1] != 6 or x.shape[2] != c or x.shape[3] != c:
            raise ValueError(
                f"TemplateMatcher(crop_size={c}) expects pairs of shape (N, 6, {c}, {c}), "
                f"got {tuple(x.shape)}"
            )
        return x

    def search(self, x) -> dict:
        """The best placement of each pair, before the no-overlap decision.

        Parameters
        ----------
        x : float (N, 6, C, C) in [-1, 1], current view (channels 0-2) then goal view (3-5)

        Returns
        -------
        dict of numpy arrays: ``box`` float64 (N, 3) (p, t, z) of the best placement, ``mse`` float64 (N,)
        its mean squared pixel difference, ``partial`` bool (N,) whether it was a zoom-1 shifted placement.
        """
        x = self._check_input(x)
        if self.workers > 1 and len(x) > 1:
            # the crop kernel's process-wide pool (fork-safe)
            chunks = torch.tensor_split(x, min(self.workers, len(x)))
            parts = list(thread_pool(self.workers).map(self._search, chunks))
            return {k: np.concatenate([part[k] for part in parts]) for k in parts[0]}
        return self._search(x)

    def _search(self, x: torch.Tensor) -> dict:
        current, goal = views_as_float(x)
        c = float(self.crop_size)
        box, mse = np.zeros((len(x), 3)), np.zeros(len(x))
        for i, (cur, g) in enumerate(zip(current, goal)):
            x0, y0, side, mse[i] = best_in_view_placement(cur, g, self.sides)
            box[i] = ((x0 + side / 2) / c, (y0 + side / 2) / c, side / c)
        dx, dy, partial_mse = best_partial_placement(current, goal)
        partial = partial_mse < mse
        box[partial] = np.stack([0.5 + dx / c, 0.5 + dy / c, np.ones(len(x))], axis=1)[partial]
        return {"box": box, "mse": np.minimum(mse, partial_mse), "partial": partial}

    def decide(self, found: dict) -> torch.Tensor:
        """(N, 3) float32 answers from :meth:`search`'s result: its box, or (0, 0, 0) above the threshold."""
        if self.threshold is None:
            raise RuntimeError(
                "TemplateMatcher has no threshold: call calibrate(images) or pass threshold="
            )
        box = np.where((found["mse"] <= self.threshold)[:, None], found["box"], 0.0)
        return torch.from_numpy(box.astype(np.float32))

    def forward(self, x) -> torch.Tensor:
        """(N, 6, C, C) in [-1, 1] -> (N, 3) float32 (p, t, z); (0, 0, 0) means "no overlap"."""
        return self.decide(self.search(x))

    def calibrate(
        self, images, pairs: int = 1500, seed: int = 0, progress: bool | None = None
    ) -> float:
        """Set (and return) the threshold that maximises the mean of Overlap-IoU and Non-overlap success.

        Parameters
        ----------
        images : uint8 (N, H, W, 3), H, W >= 2C - training images (noise), never a test domain
        pairs : int >= 10, protocol pairs drawn from them (overlap share 2/3)
        seed : int, seeds the pair generator
        progress : bool or None, a text bar over the pairs searched (None: in a notebook kernel only,
            ``ptzlab.base.progress.wanted``)
        """
        if isinstance(pairs, bool) or not isinstance(pairs, numbers.Integral) or pairs < 10:
            raise ValueError(f"pairs must be an integer >= 10, got {pairs!r}")
        x, y = sample_pairs(
            images,
            int(pairs),
            self.crop_size,
            generator=torch.Generator().manual_seed(seed),
            min_zoom=self.min_zoom,
        )
        parts = []
        with progress_bar(
            total=len(x), desc="calibrate the matcher", unit="pair", disable=not wanted(progress)
        ) as bar:
            for chunk in torch.split(x, CALIBRATE_CHUNK):
                parts.append(self.search(chunk))
                bar.update(len(chunk))
        found = {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}
        candidates = np.unique(np.concatenate([[0.0], found["mse"]]))
        best, best_score = 0.0, -1.0
        for t in candidates[:: max(1, len(candidates) // 400)]:
            self.threshold = float(t)
            pred = self.decide(found)
            score = 0.5 * (overlap_iou(pred, y) + nonoverlap_success(pred, y, self.crop_size))
            if score > best_score:
                best, best_score = float(t), score
        self.threshold = best
        return best

    def extra_repr(self) -> str:
        return (
            f"crop_size={self.crop_size}, threshold={self.threshold}, min_zoom={self.min_zoom}, "
            f"workers={self.workers}"
        )
