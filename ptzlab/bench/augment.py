"""``python -m ptzlab bench augment``: the pair augmentation against its op-by-op composition.

Both sides draw the same random numbers and compute the same transform (colour permutation, desaturation,
contrast, brightness; no blur, as in the Table 1 recipe) on the same batch in this process.
:func:`ptzlab.ptz.augment.augment_pairs` folds the four steps into one affine colour map per pair (a batched
3x3 matmul); the baseline, :func:`reference_augment_pairs`, applies them one after another (a gather for
the permutation, then three broadcast passes), the straightforward way to write it, which takes about a
fifth of every Table 1 training step on a 2-core CPU.

Extra options after the name: ``--crop-size C`` (default 64), ``--batch-size B`` (default 64),
``--threads T`` (torch intra-op threads).
"""

from __future__ import annotations

import argparse

import torch

from ptzlab.base.inputs import int_in, thread_count
from ptzlab.base.runtime import budget, machine_description
from ptzlab.bench import rate
from ptzlab.ptz.augment import augment_pairs, uniform_on


def reference_augment_pairs(
    x: torch.Tensor,
    generator: torch.Generator | None = None,
    p_gray: float = 0.25,
    saturation=(0.0, 1.0),
    contrast=(0.5, 1.5),
    brightness: float = 0.25,
) -> torch.Tensor:
    """The op-by-op augmentation (no blur): float (B, 6, C, C) in [-1, 1] -> same shape, in [-1, 1].

    Same random draws in the same order as :func:`ptzlab.ptz.augment.augment_pairs`, so under the same
    generator state both give the same pairs up to float rounding.
    """
    b, _, h, w = x.shape
    dev = x.device
    v = x.reshape(b, 2, 3, h, w)
    perm = torch.argsort(uniform_on((b, 3), generator, dev), dim=1)
    v = torch.gather(v, 2, perm.view(b, 1, 3, 1, 1).expand(b, 2, 3, h, w))
    sat = saturation[0] + (saturation[1] - saturation[0]) * uniform_on((b,), generator, dev)
    sat = torch.where(uniform_on((b,), generator, dev) < p_gray, torch.zeros_like(sat), sat)
    grey = v.mean(dim=2, keepdim=True)
    v = grey + sat.view(b, 1, 1, 1, 1) * (v - grey)
    c = contrast[0] + (contrast[1] - contrast[0]) * uniform_on((b,), generator, dev)
    off = brightness * (2 * uniform_on((b,), generator, dev) - 1)
    mean = v.mean(dim=(1, 2, 3, 4), keepdim=True)
    v = (v - mean) * c.view(b, 1, 1, 1, 1) + mean + off.view(b, 1, 1, 1, 1)
    return v.reshape(b, 6, h, w).clamp(-1.0, 1.0)


def run(args) -> list[dict]:
    """Time both; returns one record ``augment`` (pairs/s, baseline = the op-by-op composition)."""
    parser = argparse.ArgumentParser(prog="python -m ptzlab bench augment")
    parser.add_argument("--crop-size", type=int_in(8, 1024), default=64)
    parser.add_argument("--batch-size", type=int_in(1, 65536), default=64)
    parser.add_argument(
        "--threads",
        type=thread_count,
        default=None,
        help="torch intra-op threads (default: torch's)",
    )
    opts = parser.parse_args(getattr(args, "extra", []) or [])
    seconds = args.seconds if getattr(args, "seconds", None) is not None else budget(3.0, 0.2)
    if opts.threads is not None:
        torch.set_num_threads(opts.threads)
    c, batch = opts.crop_size, opts.batch_size
    x = torch.rand((batch, 6, c, c), generator=torch.Generator().manual_seed(0)) * 2 - 1
    generator = torch.Generator().manual_seed(1)
    fused = rate(lambda: augment_pairs(x, generator), batch, seconds)
    baseline = rate(lambda: reference_augment_pairs(x, generator), batch, seconds)
    return [
        {
            "name": "augment",
            "value": fused,
            "unit": "pairs/s",
            "baseline": baseline,
            "ratio": fused / baseline,
            "crop_size": c,
            "batch_size": batch,
            "threads": torch.get_num_threads(),
            "machine": machine_description(),
        }
    ]
