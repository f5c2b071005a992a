"""How much of an encoder's matching is colour (docs/results.md, "Desaturation").

    python experiments/colour_reliance.py [weights=assets/weights/ptz_all_noise.pt] [threads=2] [out=DIR]

Scores the encoder (Overlap-IoU / non-overlap success, 2 passes x 600 pairs) on photos, held-out rooms and
held-out all-noise images, each in colour, in greyscale and contrast-stretched, and prints each set's mean,
per-image std and saturation. An encoder trained on the paper's noise without the desaturation
augmentation scores far lower on grey noise than on colour noise: it matches colours. The shipped
encoders, trained with it, score alike on both.
"""

import numpy as np
import torch
from _common import Run

from ptzlab import data as datasets
from ptzlab import load_encoder
from ptzlab.ptz import evaluate_encoder

run = Run(__file__)
torch.set_num_threads(run.get("threads", 2, int))
encoder = load_encoder(run.get("weights", "assets/weights/ptz_all_noise.pt"))
sets = {
    "photos": datasets.load("photos", 1000, 128, seed=0, progress=False),
    "rooms": datasets.load("rooms_test", 1000, 128, seed=0, progress=False),
    "noise": datasets.load("all_noise", 1000, 128, seed=20000, progress=False),
}


def grey(x):
    return np.repeat(x.astype(np.float32).mean(-1, keepdims=True), 3, -1).astype(np.uint8)


def stretch(x):
    f = x.astype(np.float32)
    lo, hi = f.min(axis=(1, 2, 3), keepdims=True), f.max(axis=(1, 2, 3), keepdims=True)
    return ((f - lo) / (hi - lo + 1e-6) * 255).astype(np.uint8)


for name, images in sets.items():
    for variant, transform in (("", lambda x: x), (" grey", grey), (" stretch", stretch)):
        r = evaluate_encoder(encoder, transform(images), passes=2, pairs_per_pass=600)
        iou, ok = r["overlap_iou"][0], r["nonoverlap_success"][0]
        run.say(f"{name + variant:16s} iou {iou:.3f} non-overlap {ok:.3f}")
        run.record({"set": name + variant, "overlap_iou": iou, "nonoverlap_success": ok})
for name, images in sets.items():
    f = images.astype(np.float32)
    run.say(
        f"{name}: mean {f.mean():.1f}, std per image {f.std(axis=(1, 2, 3)).mean():.1f}, "
        f"saturation {(f.max(-1) - f.min(-1)).mean():.1f}"
    )
