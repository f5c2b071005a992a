"""Photometric augmentation of PTZ crop pairs: colour permutation, desaturation, brightness/contrast, blur.

Noise images differ from photographs in colour statistics, contrast and sharpness, not in geometry; these
label-preserving changes widen the training distribution so that an encoder trained on noise transfers.
Desaturation matters most: the paper's noise draws an independent field per RGB channel, so colour alone
identifies a region, and an encoder trained on it without this augmentation matches colours (one trained
68 minutes on all-noise scored 0.845 Overlap-IoU on colour noise but 0.579 on the same noise in grayscale;
``experiments/colour_reliance.py``, ``docs/results.md``).
Photographs carry their structure in luminance; mixing each pair towards its grey image by a random factor
makes the encoder match structure.
Each pair gets one random transform applied identically to its current and goal view (the same camera
sees both), so the (p, t, z) label stays exact.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def uniform_on(shape, generator, device):
    """Uniform [0, 1) numbers drawn on the generator's device (CPU by default), moved to ``device``.

    Lesson 2 §4.
    """
    where = generator.device if generator is not None else torch.device("cpu")
    return torch.rand(shape, generator=generator, device=where).to(device)


def box_blur(x: torch.Tensor, passes: int = 1) -> torch.Tensor:
    """Blur every channel with ``passes`` 3x3 box filters (2 passes ~ a Gaussian of sigma 1.15).
    Lesson 2 §4.

    x float (B, K, H, W) -> same shape; borders average only the pixels inside the image. Pooling is far
    cheaper on a CPU than a grouped convolution.
    """
    if passes < 1:
        raise ValueError(f"passes must be >= 1, got {passes}")
    for _ in range(passes):
        x = F.avg_pool2d(x, 3, stride=1, padding=1, count_include_pad=False)
    return x


def augment_pairs(
    x: torch.Tensor,
    generator: torch.Generator | None = None,
    p_gray: float = 0.25,
    saturation: tuple[float, float] = (0.0, 1.0),
    contrast: tuple[float, float] = (0.5, 1.5),
    brightness: float = 0.25,
    p_blur: float = 0.0,
    max_blur_passes: int = 2,
) -> torch.Tensor:
    """Random photometric changes, the same for both views of a pair. Lesson 2 §4.

    Parameters
    ----------
    x : float (B, 6, C, C) in [-1, 1]
        Pairs from :func:`ptzlab.ptz.crops.sample_pairs` (current view = channels 0-2, goal = 3-5).
    generator : torch.Generator, optional
        Any device (CPU is fine for GPU tensors); makes the augmentation reproducible.
    p_gray : float in [0, 1]
        Probability of converting a pair to grayscale.
    saturation : (lo, hi), 0 <= lo <= hi
        The other pairs keep a saturation factor uniform in this range (0 = grey, 1 = unchanged colours):
        each view becomes ``grey + s * (view - grey)``.
    contrast : (lo, hi)
        Contrast factor range around each view's mean.
    brightness : float
        Brightness offset range (+/-, in input units).
    p_blur : float in [0, 1]
        Probability of blurring a pair with 1 to ``max_blur_passes`` 3x3 box filters (one count per batch).
        Off by default: in a 10-minute all-noise run blur at 0.3 scored below no blur on photos
        (0.675 / 0.691 vs 0.705 / 0.751 Overlap-IoU / non-overlap; ``experiments/recipe_search.py``).

    Returns
    -------
    float (B, 6, C, C) in [-1, 1]: a new tensor; the channel order within each view is randomly permuted.
    """
    if x.dim() != 4 or x.shape[1] != 6:
        raise ValueError(f"augment_pairs expects (B, 6, C, C) pairs, got shape {tuple(x.shape)}")
    for name, p in (("p_gray", p_gray), ("p_blur", p_blur)):
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"{name} must be in [0, 1], got {p}")
    if not 0.0 <= saturation[0] <= saturation[1]:
        raise ValueError(f"saturation must be a range 0 <= lo <= hi, got {saturation}")
    b, _, h, w = x.shape
    dev = x.device
    # the random draws, in a fixed order: channel permutation, saturation, grey flag, contrast, brightness
    perm = torch.argsort(uniform_on((b, 3), generator, dev), dim=1)
    sat = saturation[0] + (saturation[1] - saturation[0]) * uniform_on((b,), generator, dev)
    sat = torch.where(uniform_on((b,), generator, dev) < p_gray, torch.zeros_like(sat), sat)
    c = contrast[0] + (contrast[1] - contrast[0]) * uniform_on((b,), generator, dev)
    off = brightness * (2 * uniform_on((b,), generator, dev) - 1)
    # Permutation, desaturation (grey + s * (v - grey), grey = channel mean), contrast c around the pair's
    # mean m and the brightness offset are all affine in the colour vector, so each pair gets ONE map
    # v -> A v + d, with A = c * (s P + (1 - s) / 3 * ones) and d = (1 - c) m + off (m, the mean over both
    # views and all channels, is the same before and after desaturation). One batched 3x3 matmul over the
    # pixels applies it: 8x faster than the op-by-op composition on one CPU thread, 12x on two
    # (ptzlab.bench.augment).
    permute = F.one_hot(perm, 3).to(x.dtype)  # (B, 3, 3): row i picks input channel perm[i]
    mix = sat.view(b, 1, 1) * permute + ((1 - sat) / 3).view(b, 1, 1)
    matrix = (c.view(b, 1, 1) * mix).to(x.dtype)
    shift = ((1 - c) * x.mean(dim=(1, 2, 3)) + off).to(x.dtype)
    out = torch.matmul(matrix.view(b, 1, 3, 3), x.reshape(b, 2, 3, h * w))
    out = out.reshape(b, 6, h, w).add_(shift.view(b, 1, 1, 1))
    if p_blur > 0:
        which = torch.nonzero(uniform_on((b,), generator, dev) < p_blur).flatten()
        passes = (
            1 + int(uniform_on((1,), generator, dev) * max_blur_passes)
            if max_blur_passes > 1
            else 1
        )
        if len(which):
            out[which] = box_blur(out[which], min(passes, max_blur_passes))
    return out.clamp_(-1.0, 1.0)
