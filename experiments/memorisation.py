"""Does the shipped all-noise encoder remember its 8,000 training images? Its score on pairs cut from them
against held-out images of the same distribution (outside the package).

    python experiments/memorisation.py [threads=2]

Run on 2026-12-15 (sixth session, idle 2-core machine) on the fifth session's encoder (79,213 steps over
8,000 images, i.e. ~630 pairs per image), 2 passes x 600 pairs each:

    training images (the first 1,000)   Overlap-IoU 0.896   non-overlap 0.962
    held-out images (seed 20000)        Overlap-IoU 0.892   non-overlap 0.918

IoU is the same; non-overlap success is 4 points higher on images it has seen, so some of its "no overlap"
answers come from knowing the image. That led to the 32,000-image retrain recorded in
assets/results/table1_trials.jsonl (not adopted; see assets/weights/README.md).
"""
import sys

import torch

from ptzlab import datasets
from ptzlab.metrics import evaluate_encoder
from ptzlab.models import load_encoder
from ptzlab.runtime import assets_dir
from ptzlab.table1 import NUM_IMAGES

kv = dict(a.split("=", 1) for a in sys.argv[1:])
torch.set_num_threads(int(kv.get("threads", 2)))
model = load_encoder(assets_dir() / "weights" / "ptz_all_noise.pt")
seen = datasets.load("all_noise", NUM_IMAGES, 128, seed=0, progress=False)[:1000]  # table1's training images
held_out = datasets.load("all_noise", 1000, 128, seed=20000, progress=False)  # table1's in-domain test images
for name, images in [("training images", seen), ("held-out images", held_out)]:
    r = evaluate_encoder(model, images, passes=2, pairs_per_pass=600)
    print(f"{name:16s} Overlap-IoU {r['overlap_iou'][0]:.3f}   non-overlap {r['nonoverlap_success'][0]:.3f}")
