"""Test-time BatchNorm statistics (AdaBN): re-estimated on the test domain's own pairs (kept as run).

    python experiments/test_time_batchnorm.py [weights=assets/weights/ptz_all_noise_tiled.pt]

Resets every BatchNorm layer's running mean and variance, re-estimates them (cumulative average) from
20 batches of 256 unlabeled protocol pairs of the test domain (a generator apart from the scored pairs),
and scores the encoder before and after on the same 2 x 1,000 pairs (photos and rooms, Table 1's images).
This adapts to the test domain without its labels; the paper does not, so it would be a separate row.

Run on 2026-12-15 (twelfth session, idle 2-core CPU, 2 threads, ~2 min) on the shipped all_noise_tiled
encoder:

    photos   before 0.869 / 0.877   after 0.851 / 0.797
    rooms    before 0.816 / 0.741   after 0.774 / 0.691

Worse on both domains, most on non-overlap success: the noise statistics the layers were trained with
suit these encoders better than the test domain's own. Not pursued.
"""
import copy
import sys

import torch

from ptzlab import datasets, load_encoder
from ptzlab.crops import sample_pairs
from ptzlab.metrics import evaluate_encoder

kv = dict(a.split("=", 1) for a in sys.argv[1:])
torch.set_num_threads(2)
enc = load_encoder(kv.get("weights", "assets/weights/ptz_all_noise_tiled.pt"))
for name in ("photos", "rooms_test"):
    im = datasets.load(name, 1000, 2 * enc.crop_size, seed=0, progress=False)
    base = evaluate_encoder(enc, im, passes=2, pairs_per_pass=1000, seed=1)
    ada = copy.deepcopy(enc)
    for m in ada.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.reset_running_stats()
            m.momentum = None  # cumulative average
    ada.train()
    with torch.no_grad():
        for k in range(20):  # unlabeled adaptation pairs, a different generator than the scored pairs
            x, _ = sample_pairs(im, 256, enc.crop_size, generator=torch.Generator().manual_seed(1000 + k))
            ada(x)
    ada.eval()
    r = evaluate_encoder(ada, im, passes=2, pairs_per_pass=1000, seed=1)
    print(name, "base", [round(v, 4) for v in (base["overlap_iou"][0], base["nonoverlap_success"][0])],
          "adabn", [round(v, 4) for v in (r["overlap_iou"][0], r["nonoverlap_success"][0])], flush=True)
