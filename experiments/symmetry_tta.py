"""How many symmetric views to pool, and from how many "no overlap" votes (docs/results.md, "Asking eight
times").

    python experiments/symmetry_tta.py [weights=assets/weights/ptz_all_noise.pt] [threads=2] [out=DIR]

``ptzlab.ptz.tta.SymmetryTTA`` asks an encoder about a pair and its flipped and rotated copies and pools the
answers (module doc there). This script chooses its two settings on **held-out training noise** (the
validation images of the all-noise row, seed 10,000: never a test domain), then reports the chosen rule on
Table 1's test pairs (photos, rooms, held-out noise of seed 20,000; 5 passes x 1,000 pairs, the same
pairs as ``python -m ptzlab table1``), next to the encoder alone.

Each pair's eight answers are computed once (``transform_views``); the sweep re-pools them with
``pool_answers`` for every (views, votes) setting, so every line of a table scores the same pairs. More
views help, and 2, 3 and 4 votes of 8 score alike; 3, the count ``ptzlab.ptz.tta`` derives from the metrics,
stays. A few minutes on two cores.
"""

from __future__ import annotations

import torch
from _common import Run

from ptzlab import data as datasets
from ptzlab.paper import DOMAINS, ROWS
from ptzlab.ptz import (
    DEFAULT_OVERLAP_PROB,
    VIEW_SETS,
    PairSampler,
    load_encoder,
    nonoverlap_success,
    overlap_iou,
    pool_answers,
    tolerance_px,
    transform_views,
)

PASSES, PAIRS, BATCH = (
    5,
    1000,
    256,
)  # Table 1's evaluation (ptzlab.ptz.metrics.evaluate_encoder's batching)


def pairs_and_answers(model, images, seed: int = 1):
    """Table 1's pairs of ``images`` and the encoder's answers on all 8 symmetric copies.

    Returns a list (one per pass) of (y (N, 3), raw (N, 8, 3)) float32 CPU tensors.
    """
    sampler = PairSampler(images, model.crop_size)
    out = []
    with torch.no_grad():
        for k in range(PASSES):
            generator = torch.Generator().manual_seed(seed + k)
            ys, raws, left = [], [], PAIRS
            while left:
                count = min(BATCH, left)
                x, y = sampler.sample(count, DEFAULT_OVERLAP_PROB, generator)
                raws.append(
                    torch.stack([model(transform_views(x, s)).float() for s in range(8)], dim=1)
                )
                ys.append(y)
                left -= count
            out.append((torch.cat(ys), torch.cat(raws)))
    return out


def score(passes, views: int, votes: int, c: int) -> tuple[float, float]:
    """Mean over passes of (Overlap-IoU, Non-overlap success) of the answers pooled over ``views``."""
    sym = VIEW_SETS[views]
    ious, succ = [], []
    for y, raw in passes:
        pred = pool_answers(raw[:, list(sym)], sym, tolerance_px(c) / c, votes)
        ious.append(overlap_iou(pred, y))
        succ.append(nonoverlap_success(pred, y, c))
    return sum(ious) / len(ious), sum(succ) / len(succ)


def main(run):
    opts = run.opts
    torch.set_num_threads(int(opts.get("threads", 2)))
    model = load_encoder(opts.get("weights", "assets/weights/ptz_all_noise.pt"))
    c = model.crop_size
    size = 2 * c

    val = pairs_and_answers(
        model, datasets.load(ROWS["all_noise"].data, 500, size, seed=10_000, progress=False)
    )
    run.say("held-out training noise (validation images, seed 10,000): IoU / non-overlap success")
    run.say("views  " + "  ".join(f"votes>={v}" for v in range(1, 9)))
    best = None
    for views in sorted(VIEW_SETS):
        cells = []
        for votes in range(1, views + 1):
            iou, ok = score(val, views, votes, c)
            cells.append(f"{iou:.3f}/{ok:.3f}")
            if best is None or iou + ok > best[0]:
                best = (iou + ok, views, votes)
        run.say(f"{views:5d}  " + "  ".join(f"{cell:>11s}" for cell in cells))
    run.say(
        f"largest IoU + success on validation: {best[1]} views, no overlap from {best[2]} votes "
        f"(ptzlab.ptz.tta's default: 8 views, share 0.3 -> 3 votes)"
    )

    run.say("\nTable 1's test pairs: encoder alone -> 8 views pooled, no overlap from 3 votes")
    sets = dict(DOMAINS)
    sets["in_domain"] = ROWS["all_noise"].data
    for domain, name in sets.items():
        seed = 20_000 if domain == "in_domain" else 0
        passes = pairs_and_answers(
            model, datasets.load(name, 1000, size, seed=seed, progress=False)
        )
        plain, pooled = score(passes, 1, 1, c), score(passes, 8, 3, c)
        run.say(
            f"{domain:10s} IoU {plain[0]:.3f} -> {pooled[0]:.3f}   non-overlap {plain[1]:.3f} -> {pooled[1]:.3f}",
            flush=True,
        )


if __name__ == "__main__":
    main(Run(__file__))
