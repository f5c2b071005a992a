"""Table 1's task without learning: brute-force template matching on Table 1's test pairs (docs/results.md).

    python experiments/matcher_reference.py [threads=2] [calibration_pairs=3000] [passes=5] [out=DIR]

``ptzlab.ptz.matcher.TemplateMatcher`` searches every placement the protocol allows (in view at every integer
side from C/2 to C, sub-pixel refined; partial at zoom 1, every shift) and answers "no overlap" when even
the best placement's mean squared pixel difference exceeds a threshold, calibrated on pairs of the
all-noise training images (seed 0, never a test domain). The matcher is then scored by
``ptzlab.paper.table1.evaluate_row`` exactly as the encoders are: the same test images, pairs and passes (photos,
rooms, held-out all-noise images, and those in grey). Pairs are split over ``threads`` worker threads.
Prints the scores and writes them, with the threshold, to ``OUT/matcher_reference.json`` (the shipped copy
is ``assets/results/matcher_reference.json``). About 4 minutes on two cores.

Where the goal's pixels reappear unchanged the search finds them: its overlap boxes are all but exact,
so the encoders' missing IoU is the network's imprecision, not ambiguity in the task.
"""

import json
import time

import cv2
import torch
from _common import Run

from ptzlab import data as datasets
from ptzlab.base import machine_description
from ptzlab.paper import EVAL_IMAGES, NUM_IMAGES, evaluate_row
from ptzlab.ptz import CLASSROOM, TemplateMatcher

run = Run(__file__)
kv = run.opts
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
scores = evaluate_row(
    matcher, "all_noise", CLASSROOM, EVAL_IMAGES, seed=0, passes=int(kv.get("passes", 5))
)
out = {
    "matcher": repr(matcher),
    "threshold": threshold,
    "calibrated_on": "all_noise training images, seed 0",
    "calibrate_seconds": round(calibrate_s, 1),
    "evaluate_seconds": round(time.perf_counter() - t0, 1),
    "threads": threads,
    "machine": machine_description(),
    "scores": scores,
}
for domain, s in scores.items():
    if isinstance(s, dict):
        run.say(
            f"{domain:15s} Overlap-IoU {100 * s['overlap_iou'][0]:.1f} ± {100 * s['overlap_iou'][1]:.1f}   "
            f"non-overlap success {100 * s['nonoverlap_success'][0]:.1f} ± {100 * s['nonoverlap_success'][1]:.1f}"
        )
with open(run.out / "matcher_reference.json", "w") as f:
    json.dump(out, f)
