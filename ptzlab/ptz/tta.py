"""Test-time augmentation: a PTZ encoder's answer pooled over the eight symmetries of the square.

The crop protocol has no preferred direction: flip or rotate *both* views of a pair together (any of the
eight symmetries of the square, the dihedral group D4) and the result is another pair of the protocol,
whose goal centre has moved with the pixels while its zoom stayed. In the label's coordinates
(``ptzlab.ptz.crops``: pixel column ``j`` covers ``[j, j + 1] / C``) a horizontal flip maps ``p -> 1 - p``,
a vertical flip ``t -> 1 - t`` and a transpose swaps ``p`` and ``t``. The no-overlap label ``(0, 0, 0)``
is the one answer that does not move with the pixels, so each view's "no overlap" is read in its own
frame, before its box is mapped back.

:class:`SymmetryTTA` asks the encoder about all ``views`` transformed copies of a batch and pools:

1. a view says *no overlap* when its predicted centre lies within the Non-overlap success radius of
   ``(0, 0)`` (:func:`ptzlab.ptz.metrics.tolerance_px`, the metric's own rule);
2. when at least ``nonoverlap_share`` of the views say so, the answer is the mean of those views' raw
   answers (a point inside the radius: still "no overlap");
3. otherwise it is the coordinate-wise median of the boxes of the views that found the goal, mapped back.

Why ``nonoverlap_share = 0.3`` (3 of 8 views). Table 1 reports two means: Overlap-IoU over the overlap
pairs and Non-overlap success over the others, which are half as many (protocol mix 2/3 : 1/3). Calling
a pair "no overlap" gains 2 (one no-overlap pair weighs twice an overlap pair) with probability ``q``
that it is one, and loses about 0.9 (an overlap pair's IoU) otherwise, so it pays from ``q > 0.9 / 2.9
~ 0.31``; read as a vote share, 3 of 8. Checked on held-out training noise, not on the test domains
(``experiments/symmetry_tta.py``).

Cost: ``views`` forward passes per batch. ``views=1`` returns the encoder's own answers.
"""

from __future__ import annotations

import math
import numbers

import torch
from torch import nn

from ptzlab.ptz.metrics import tolerance_px

__all__ = ["SymmetryTTA", "pool_answers", "transform_views", "unmap_ptz", "VIEW_SETS"]

# symmetry k in 0..7: bit 0 flips left-right, bit 1 flips top-bottom, bit 2 transposes (applied first)
VIEW_SETS = {1: (0,), 2: (0, 1), 4: (0, 1, 2, 3), 8: tuple(range(8))}


def transform_views(x: torch.Tensor, k: int) -> torch.Tensor:
    """Symmetry ``k`` (0..7) of a batch of square views, applied to every channel alike.
    Lesson 2 §4.

    x : (..., C, C) tensor (e.g. the (B, 6, C, C) pair input); returns the same shape (a new tensor, or
    ``x`` itself for k = 0). Transpose first (bit 2), then flip left-right (bit 0) and top-bottom (bit 1).
    """
    if k & 4:
        x = x.transpose(-1, -2)
    if k & 1:
        x = x.flip(-1)
    if k & 2:
        x = x.flip(-2)
    return x


def unmap_ptz(y: torch.Tensor, k: int) -> torch.Tensor:
    """Map ``(p, t, z)`` rows predicted on views transformed by symmetry ``k`` back to the original frame.
    Lesson 2 §4.

    y : (B, 3) float tensor (overlap answers; ``(0, 0, 0)`` has no image, see the module doc); returns (B, 3).
    """
    p, t, z = y[:, 0], y[:, 1], y[:, 2]
    if k & 2:
        t = 1 - t
    if k & 1:
        p = 1 - p
    if k & 4:
        p, t = t, p
    return torch.stack([p, t, z], dim=1)


class SymmetryTTA(nn.Module):
    """A PTZ encoder pooled over ``views`` symmetries of the square (see the module doc).
    Lesson 2 §4.

    Parameters
    ----------
    encoder : nn.Module
        Maps (B, 6, C, C) float32 in [-1, 1] to (B, 3) ``(p, t, z)``.
    views : {1, 2, 4, 8}
        1 = the encoder alone, 2 = with its left-right mirror, 4 = both flips, 8 = all of D4.
    nonoverlap_share : float in (0, 1]
        Share of the views that must say "no overlap" for the pooled answer to be "no overlap" (the mean of
        those views' answers, inside the success radius of ``(0, 0)``).

    ``forward(x)``: x (B, 6, C, C) float32 -> (B, 3) float32. ``crop_size`` and ``config`` are the
    encoder's (when it has them), so the wrapper goes wherever an encoder goes (``evaluate_encoder`` ...).
    """

    def __init__(self, encoder: nn.Module, views: int = 8, nonoverlap_share: float = 0.3):
        super().__init__()
        if isinstance(views, bool) or views not in VIEW_SETS:
            raise ValueError(f"views must be one of {sorted(VIEW_SETS)}, got {views!r}")
        if (
            isinstance(nonoverlap_share, bool)
            or not isinstance(nonoverlap_share, numbers.Real)
            or not 0.0 < float(nonoverlap_share) <= 1.0
        ):
            raise ValueError(
                f"nonoverlap_share must be a number in (0, 1], got {nonoverlap_share!r}"
            )
        self.encoder = encoder
        self.symmetries = VIEW_SETS[views]
        self.nonoverlap_share = float(nonoverlap_share)
        self.votes_needed = max(1, math.ceil(self.nonoverlap_share * len(self.symmetries) - 1e-9))

    @property
    def views(self) -> int:
        return len(self.symmetries)

    @property
    def crop_size(self):
        return getattr(self.encoder, "crop_size", None)

    @property
    def config(self) -> dict:
        return {
            **getattr(self.encoder, "config", {}),
            "tta_views": self.views,
            "tta_nonoverlap_share": self.nonoverlap_share,
        }

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4 or x.shape[1] != 6 or x.shape[-1] != x.shape[-2]:
            raise ValueError(
                f"expected a (B, 6, C, C) pair batch of square views, got {tuple(x.shape)}"
            )
        raw = torch.stack(
            [
                self.encoder(transform_views(x, k)).float().reshape(len(x), 3)
                for k in self.symmetries
            ],
            dim=1,
        )
        return pool_answers(
            raw, self.symmetries, tolerance_px(x.shape[-1]) / x.shape[-1], self.votes_needed
        )


def pool_answers(raw: torch.Tensor, symmetries, radius: float, votes_needed: int) -> torch.Tensor:
    """Pool the answers of symmetric views into one (the rule of the module doc). Lesson 2 §4.

    raw : (B, V, 3) float ``(p, t, z)``, view ``v`` answered on the pair transformed by ``symmetries[v]``
    (in that view's frame); radius : the "no overlap" radius as a fraction of C; votes_needed : int >= 1.
    Returns (B, 3) float in the original frame.
    """
    says_none = torch.hypot(raw[..., 0], raw[..., 1]) <= radius  # (B, V)
    boxes = torch.stack([unmap_ptz(raw[:, v], k) for v, k in enumerate(symmetries)], dim=1)
    found = ~says_none
    found = torch.where(found.any(1, keepdim=True), found, torch.ones_like(found))
    pooled = torch.where(found[..., None], boxes, torch.full_like(boxes, float("nan")))
    pooled = torch.nanquantile(
        pooled, 0.5, dim=1
    )  # (B, 3): median over the views that found the goal
    votes = says_none.sum(1, keepdim=True)  # (B, 1)
    none_answer = (raw * says_none[..., None]).sum(1) / votes.clamp(
        min=1
    )  # mean of the "none" views
    return torch.where(votes >= votes_needed, none_answer, pooled)
