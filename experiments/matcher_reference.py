"""Table 1's task without learning: brute-force template matching on Table 1's test pairs (kept as run).

    python experiments/matcher_reference.py [threads=2] [calibration_pairs=3000] [passes=5]

``ptzlab.matcher.TemplateMatcher`` searches every placement the protocol allows (in view at every integer
side from C/2 to C, sub-pixel refined; partial at zoom 1, every shift) and answers "no overlap" when even
the best placement's mean squared pixel difference exceeds a threshold. The threshold is calibrated on
pairs of the all-noise training images (seed 0, never a test domain). The matcher is then scored by
``ptzlab.table1.evaluate_row`` exactly as the encoders are: the same test images, pairs and passes
(photos, rooms, held-out all-noise images, and those in grey). Pairs are split over ``threads`` worker
threads (``TemplateMatcher(workers=...)``). Prints one JSON line and writes it to
/tmp/exp/matcher_reference.json (copied to assets/results/matcher_reference.json).

Run on 2026-12-15 (twelfth session, idle 2-core CPU, threads=2; 37 s to calibrate, 204 s to score
20,000 pairs): threshold 0.0097 (mean squared difference, pixels in [0, 1]).

    domain            Overlap-IoU    non-overlap success   (the shipped all_noise_tiled encoder)
    photos            99.1 +- 0.0    76.2 +- 2.2           (87.2 / 87.6)
    rooms             98.4 +- 0.4    83.1 +- 1.0           (82.2 / 74.8)
    held-out noise    99.1 +- 0.2    98.7 +- 0.6
    the same, grey    99.3 +- 0.0    67.2 +- 3.6

Where the goal's pixels reappear unchanged, the search finds them: overlap boxes are all but exact.
Its no-overlap answers are what a threshold can give: photos' smooth skies and walls (and grey noise)
match somewhere closely enough, so it calls them overlaps more often than the encoder does; rooms'
repeated textures it tells apart better than the encoder. ``experiments/matcher_navigation.py`` asks
whether this precision helps a robot.
"""
import json
import os
import sys
import time

import cv2
import torch

from ptzlab import datasets
from ptzlab.matcher import TemplateMatcher
from ptzlab.runtime import machine_description
from ptzlab.table1 import EVAL_IMAGES, NUM_IMAGES, evaluate_row

kv = dict(a.split("=", 1) for a in sys.argv[1:])
threads = int(kv.get("threads", 2))
torch.set_num_threads(1)
cv2.setNumThreads(1)
C = 64
matcher = TemplateMatcher(C, workers=threads)
t0 = time.perf_counter()
train_images = datasets.load("all_noise", NUM_IMAGES, 2 * C, seed=0, progress=False)
threshold = matcher.calibrate(train_images, pairs=int(kv.get("calibration_pairs", 3000)), seed=0)
calibrate_s = time.perf_counter() - t0
t0 = time.perf_counter()
scores = evaluate_row(matcher, "all_noise", "classroom", EVAL_IMAGES, seed=0, passes=int(kv.get("passes", 5)))
out = {"matcher": repr(matcher), "threshold": threshold, "calibrated_on": "all_noise training images, seed 0",
       "calibrate_seconds": round(calibrate_s, 1), "evaluate_seconds": round(time.perf_counter() - t0, 1),
       "threads": threads, "machine": machine_description(), "scores": scores}
print(json.dumps(out), flush=True)
for domain, s in scores.items():
    if isinstance(s, dict):
        print(f"{domain:15s} Overlap-IoU {100 * s['overlap_iou'][0]:.1f} ± {100 * s['overlap_iou'][1]:.1f}   "
              f"non-overlap success {100 * s['nonoverlap_success'][0]:.1f} ± {100 * s['nonoverlap_success'][1]:.1f}")
os.makedirs("/tmp/exp", exist_ok=True)
with open("/tmp/exp/matcher_reference.json", "w") as f:
    json.dump(out, f)
