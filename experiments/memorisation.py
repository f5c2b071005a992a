"""Does an all-noise encoder remember its 8,000 training images? (docs/results.md, "More images")

    python experiments/memorisation.py [weights=assets/weights/ptz_all_noise.pt] [threads=2] [out=DIR]

Scores the encoder (2 passes x 600 pairs) on pairs cut from the first 1,000 of Table 1's all-noise training
images (seed 0) and from held-out images of the same distribution (seed 20,000, Table 1's in-domain set).
A higher non-overlap success on the training images than on the held-out ones, at the same IoU, means part
of its "no overlap" answers come from knowing the image.
"""

import torch
from _common import Run

from ptzlab import data as datasets
from ptzlab import load_encoder
from ptzlab.paper import NUM_IMAGES
from ptzlab.ptz import evaluate_encoder

run = Run(__file__)
torch.set_num_threads(run.get("threads", 2, int))
model = load_encoder(run.get("weights", "assets/weights/ptz_all_noise.pt"))
seen = datasets.load("all_noise", NUM_IMAGES, 128, seed=0, progress=False)[:1000]
held_out = datasets.load("all_noise", 1000, 128, seed=20000, progress=False)
for name, images in [("training images", seen), ("held-out images", held_out)]:
    r = evaluate_encoder(model, images, passes=2, pairs_per_pass=600)
    run.say(
        f"{name:16s} Overlap-IoU {r['overlap_iou'][0]:.3f}   non-overlap {r['nonoverlap_success'][0]:.3f}"
    )
    run.record(
        {
            "images": name,
            "overlap_iou": r["overlap_iou"][0],
            "nonoverlap_success": r["nonoverlap_success"][0],
        }
    )
