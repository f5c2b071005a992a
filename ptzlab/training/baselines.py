"""Baselines of lesson 3: what a PTZ encoder that learned nothing scores.

:func:`constant_guess_loss` is the training-loss floor of the best constant prediction: a training curve
must get below it to show that anything was learned (notebook 03, exercise 3.1).
"""

from __future__ import annotations

import torch

from ptzlab.ptz.crops import PairSampler


def constant_guess_loss(
    overlap_prob: float, crop_size: int = 64, count: int = 20000, seed: int = 0
) -> float:
    """The L1 loss of the best *constant* prediction under the crop-pair protocol. Lesson 3 §1.

    A network that has not learned to match the two views can at best output one fixed ``(p, t, z)``;
    under L1 the best one is the per-coordinate median of the labels. Its loss is the floor that a
    training curve must get below to show that anything was learned. No-overlap pairs (label (0, 0, 0))
    pull the median towards 0 and raise this floor.

    Parameters
    ----------
    overlap_prob : float in [0, 1]
        Share of overlap pairs (1 = curriculum stage 1; 2/3 = the default mix).
    crop_size : int
        C (the labels are fractions of C, so this matters only through integer positions).
    count : int
        Labels drawn (geometry only, no pixels), seeded by ``seed``.

    Returns
    -------
    float
        mean absolute error over the three coordinates, as :func:`ptzlab.training.train.ptz_loss` computes it.
    """
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ValueError(f"count must be a positive int, got {count!r}")
    sampler = PairSampler(
        torch.zeros(1, 2 * crop_size, 2 * crop_size, 3, dtype=torch.uint8), crop_size
    )
    labels = sampler.draw_boxes(count, overlap_prob, torch.Generator().manual_seed(int(seed)))[
        "label"
    ]
    best = labels.median(dim=0).values
    return float((labels - best).abs().mean())
