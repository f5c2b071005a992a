"""Test-time BatchNorm statistics (AdaBN), re-estimated on the test domain's own pairs (docs/results.md).

    python experiments/adabn.py [weights=assets/weights/ptz_all_noise_tiled.pt] [batches=20] [threads=2] [out=DIR]

Resets every BatchNorm layer's running mean and variance, re-estimates them (cumulative average) from
``batches`` batches of 256 unlabeled protocol pairs of the test domain (a generator apart from the scored
pairs), and scores the encoder before and after on the same 2 x 1,000 pairs of photos and held-out rooms
(Table 1's images). This adapts to the test domain without its labels, which the paper does not do. On the
shipped encoders it lowers both domains: the noise statistics suit them better than the test domain's own.
"""

import copy

import torch
from _common import Run

from ptzlab import data as datasets
from ptzlab import load_encoder
from ptzlab.ptz import evaluate_encoder, sample_pairs

run = Run(__file__)
torch.set_num_threads(run.get("threads", 2, int))
encoder = load_encoder(run.get("weights", "assets/weights/ptz_all_noise_tiled.pt"))
for name in ("photos", "rooms_test"):
    images = datasets.load(name, 1000, 2 * encoder.crop_size, seed=0, progress=False)
    base = evaluate_encoder(encoder, images, passes=2, pairs_per_pass=1000, seed=1)
    adapted = copy.deepcopy(encoder)
    for m in adapted.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.reset_running_stats()
            m.momentum = None  # cumulative average
    adapted.train()
    with torch.no_grad():
        for k in range(run.get("batches", 20, int)):
            x, _ = sample_pairs(
                images, 256, encoder.crop_size, generator=torch.Generator().manual_seed(1000 + k)
            )
            adapted(x)
    adapted.eval()
    after = evaluate_encoder(adapted, images, passes=2, pairs_per_pass=1000, seed=1)
    scores = {
        label: [round(r["overlap_iou"][0], 4), round(r["nonoverlap_success"][0], 4)]
        for label, r in (("before", base), ("after", after))
    }
    run.say(
        f"{name:10s} before {scores['before']}  after AdaBN {scores['after']}  (Overlap-IoU, non-overlap)"
    )
    run.record({"domain": name, **scores})
