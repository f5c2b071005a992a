"""How many no-overlap test pairs are ambiguous from their pixels alone? (kept as run, outside the package)

    python experiments/nonoverlap_ambiguity.py [pairs=2000] [weights=assets/weights/ptz_all_noise.pt]

For each test domain (photos, rooms, held-out all-noise images; Table 1's images and crop size), draw
``pairs`` no-overlap pairs and ``pairs`` in-view overlap pairs (``ptzlab.crops.sample_pairs``). For every
pair, search the current view for the goal view by brute force, over the placements the protocol's
overlap pairs can have:

* in view: the goal resized to side s = z * C for z in {0.50, 0.55, ..., 1.00}, slid over every position
  inside the current view (``cv2.matchTemplate``, TM_SQDIFF);
* partial, at zoom 1: every integer shift that puts the goal's centre inside the current view, compared
  over the overlapping part only (25-100 % of the goal; zero-padded FFT cross-correlations).

The score is the smallest mean squared pixel difference (pixels in [0, 1]). A true in-view pair scores
near 0 (only resampling error). A no-overlap pair whose score is below the 95th percentile of the true
in-view pairs' scores is *pixel-ambiguous*: some overlap placement explains the goal as well as the truth
explains 95 % of real overlaps, so from the pixels no encoder can tell that the goal is elsewhere.

Prints, per domain, the ambiguous fraction and the encoder's non-overlap success on ambiguous and on
unambiguous pairs, and appends one JSON line per domain to /tmp/exp/ambiguity.jsonl.

Run on 2026-12-15 (2-core CPU, one thread, ~80 s) on the fifth session's all-noise encoder, pairs=2000:

    domain     ambiguous   success: all / ambiguous / rest   above-below / side-by-side / diagonal
    photos     10.4 %      0.847 / 0.507 / 0.887             0.82 / 0.81 / 0.91
    rooms      15.2 %      0.607 / 0.329 / 0.656             0.48 / 0.61 / 0.72 (21 % / 13 % / 12 % ambiguous)
    in-domain   1.8 %      0.936 / 0.886 / 0.937             0.94 / 0.94 / 0.93

(in-view placements alone: 7.2 %, 9.6 %, 0.5 % ambiguous). Success on near misses, best placement at
1-2x / 2-4x the threshold: photos 0.76 / 0.84, rooms 0.37 / 0.57, in-domain 0.96 / 0.94.

Run again in the eighth session (idle machine, ~2 min on one thread) on the seventh session's shipped
encoder without the stem pool, the same pairs (``python experiments/nonoverlap_ambiguity.py``):

    domain     ambiguous   success: all / ambiguous / rest   above-below / side-by-side / diagonal
    photos     10.4 %      0.849 / 0.364 / 0.906             0.81 / 0.81 / 0.92
    rooms      15.2 %      0.639 / 0.293 / 0.700             0.45 / 0.68 / 0.77
    in-domain   1.8 %      0.951 / 1.000 / 0.950             0.95 / 0.95 / 0.94

Eleventh session (one thread each, two runs side by side, the same pairs), the tenth session's
``all_noise_plus`` encoder and the eleventh's ``all_noise_tiled`` one (trained with tiled noise, images
that repeat a tile; ``weights=assets/weights/ptz_all_noise_plus.pt`` and ``..._tiled.pt``):

    domain     encoder   success: all / ambiguous / rest   above-below / side-by-side / diagonal
    photos     plus      0.891 / 0.569 / 0.929             0.86 / 0.87 / 0.94
    photos     tiled     0.896 / 0.589 / 0.931             0.86 / 0.87 / 0.95
    rooms      plus      0.678 / 0.391 / 0.729             0.49 / 0.74 / 0.80
    rooms      tiled     0.749 / 0.507 / 0.792             0.63 / 0.77 / 0.84
    in-domain  plus      0.934 / 0.857 / 0.935             0.94 / 0.94 / 0.93
    in-domain  tiled     0.931 / 0.886 / 0.931             0.93 / 0.94 / 0.93

Rooms near misses (best placement 1-2x / 2-4x the threshold): plus 0.54 / 0.64, tiled 0.61 / 0.74.

Twelfth session (idle machine, threads=2, the same pairs; the search now comes from ``ptzlab.matcher``,
the same computation), the training-seed-1 replicate of ``all_noise_tiled`` (35,646 steps,
``weights=/tmp/tiled_s1/w/ptz_all_noise_tiled.pt``, see assets/results/table1_trials.jsonl):

    photos     tiled s1  0.897 / 0.708 / 0.919             0.89 / 0.86 / 0.94
    rooms      tiled s1  0.735 / 0.510 / 0.775             0.77 / 0.59 / 0.84
    in-domain  tiled s1  0.905 / 0.800 / 0.907             0.90 / 0.91 / 0.91

Rooms near misses 0.60 / 0.71. The replicate keeps the gain where the first run had it (above-below 0.59
against plus's 0.49, ambiguous 0.51 against 0.39).
"""
import json
import sys

import cv2
import numpy as np
import torch

from ptzlab import datasets, load_encoder
from ptzlab.crops import sample_pairs
from ptzlab.matcher import best_in_view_placement, best_partial_placement, views_as_float
from ptzlab.metrics import nonoverlap_success
from ptzlab.table1 import EVAL_IMAGES

kv = dict(a.split("=", 1) for a in sys.argv[1:])
pairs = int(kv.get("pairs", 2000))
weights = kv.get("weights", "assets/weights/ptz_all_noise.pt")
torch.set_num_threads(int(kv.get("threads", 1)))
cv2.setNumThreads(1)
model = load_encoder(weights)
C = model.crop_size
ZOOMS = np.round(np.arange(0.5, 1.0001, 0.05), 2)
SIDES = [int(round(z * C)) for z in ZOOMS]


def best_match_mse(current: np.ndarray, goal: np.ndarray) -> float:
    """Smallest per-pixel MSE of ``goal`` (C x C x 3 float32 in [0, 1]) resized to z*C, over z and in-view
    positions inside ``current`` (C x C x 3)."""
    return best_in_view_placement(current, goal, SIDES)[3]


def best_partial_mse(current: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Smallest per-pixel MSE over the overlap region, over every integer shift that puts the goal's
    centre strictly inside the current view at zoom 1. current, goal: float32 (N, C, C, 3) in [0, 1] ->
    float64 (N,)."""
    return best_partial_placement(current, goal, max_shift=C // 2 - 1)[2]


def in_view_scores(current: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """:func:`best_match_mse` of each pair, float64 (N,)."""
    return np.array([best_match_mse(c, g) for c, g in zip(current, goal)])


def predict(x: torch.Tensor) -> torch.Tensor:
    with torch.no_grad():
        return torch.cat([model(x[i:i + 500]) for i in range(0, len(x), 500)])


domains = {"photos": ("photos", 0), "rooms": ("rooms_test", 0), "in_domain": ("all_noise", 20_000)}
for label, (name, seed) in domains.items():
    images = datasets.load(name, EVAL_IMAGES, 2 * C, seed=seed, progress=False)
    g = torch.Generator().manual_seed(123)
    x_no, y_no, boxes = sample_pairs(images, pairs, C, overlap_prob=0.0, generator=g, return_boxes=True)
    # how the two quadrants sit: side by side, one above the other, or diagonal
    dx = (boxes["current"][:, 0] - boxes["goal"][:, 0]).abs() > 0
    dy = (boxes["current"][:, 1] - boxes["goal"][:, 1]).abs() > 0
    relation = {"side_by_side": dx & ~dy, "above_below": ~dx & dy, "diagonal": dx & dy}
    x_ov, y_ov = sample_pairs(images, 3 * pairs, C, overlap_prob=1.0, generator=g)
    in_view = y_ov[:, 2] < 1.0  # z < 1: the goal lies wholly inside the current view
    x_ov = x_ov[in_view][:pairs]
    s_ov = in_view_scores(*views_as_float(x_ov))
    threshold = float(np.quantile(s_ov, 0.95))
    current, goal = views_as_float(x_no)
    s_in_view = in_view_scores(current, goal)
    s_no = np.minimum(s_in_view, best_partial_mse(current, goal))  # best over both kinds of placement
    ambiguous = torch.from_numpy(s_no <= threshold)
    p = predict(x_no)

    def success(sel=None):
        """Table 1's non-overlap success on the no-overlap pairs selected by the bool mask ``sel``."""
        return None if sel is not None and not bool(sel.any()) else (
            nonoverlap_success(p, y_no, C) if sel is None else nonoverlap_success(p[sel], y_no[sel], C))
    rec = {
        "domain": label, "weights": weights, "pairs": pairs, "crop_size": C,
        "true_pair_mse_p50_p95": [float(np.median(s_ov)), threshold],
        "nonoverlap_mse_p5_p50": [float(np.quantile(s_no, 0.05)), float(np.median(s_no))],
        "ambiguous_fraction_in_view_only": float((s_in_view <= threshold).mean()),
        "ambiguous_fraction": float(ambiguous.double().mean()),
        "success_all": success(),
        "success_ambiguous": success(ambiguous),
        "success_unambiguous": success(~ambiguous),
        "success_by_quadrant_relation": {k: success(sel) for k, sel in relation.items()},
        "ambiguous_fraction_by_quadrant_relation": {k: float(ambiguous[sel].double().mean())
                                                    for k, sel in relation.items()},
        # success by how well the best in-view placement explains the goal, in multiples of the threshold
        "success_by_mse_over_threshold": {
            f"{lo}-{hi}": [success(sel), float(sel.double().mean())]
            for lo, hi in ((0, 1), (1, 2), (2, 4), (4, 8), (8, 16), (16, "inf"))
            for sel in [torch.from_numpy((s_no > lo * threshold) & (s_no <= float(hi) * threshold))]},
    }
    print(json.dumps(rec), flush=True)
    with open("/tmp/exp/ambiguity.jsonl", "a") as f:
        f.write(json.dumps(rec) + "\n")
