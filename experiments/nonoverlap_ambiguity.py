"""How many no-overlap test pairs are ambiguous from their pixels alone? (docs/results.md)

    python experiments/nonoverlap_ambiguity.py [pairs=2000] [weights=assets/weights/ptz_all_noise.pt] [threads=1] [out=DIR]

For each test domain (photos, rooms, held-out all-noise images; Table 1's images and crop size), draw
``pairs`` no-overlap pairs and ``pairs`` in-view overlap pairs (``ptzlab.ptz.crops.sample_pairs``). For every
pair, search the current view for the goal view by brute force (``ptzlab.ptz.matcher``), over the placements
the protocol's overlap pairs can have:

* in view: the goal resized to side s = z * C for z in {0.50, 0.55, ..., 1.00}, slid over every position
  inside the current view;
* partial, at zoom 1: every integer shift that puts the goal's centre inside the current view, compared
  over the overlapping part only (25-100 % of the goal).

The score is the smallest mean squared pixel difference (pixels in [0, 1]). A true in-view pair scores
near 0 (only resampling error). A no-overlap pair whose score is below the 95th percentile of the true
in-view pairs' scores is *pixel-ambiguous*: some overlap placement explains the goal as well as the truth
explains 95 % of real overlaps, so from the pixels no encoder can tell that the goal is elsewhere.

Prints, per domain, the ambiguous fraction, the encoder's non-overlap success on ambiguous and on
unambiguous pairs, by quadrant layout (one above the other, side by side, diagonal) and on near misses,
and records one JSON line per domain. About 2 minutes on one thread.
"""

import cv2
import numpy as np
import torch
from _common import Run

from ptzlab import data as datasets
from ptzlab import load_encoder
from ptzlab.paper import EVAL_IMAGES
from ptzlab.ptz import (
    best_in_view_placement,
    best_partial_placement,
    nonoverlap_success,
    sample_pairs,
    views_as_float,
)

run = Run(__file__)
kv = run.opts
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
        return torch.cat([model(x[i : i + 500]) for i in range(0, len(x), 500)])


domains = {"photos": ("photos", 0), "rooms": ("rooms_test", 0), "in_domain": ("all_noise", 20_000)}
for label, (name, seed) in domains.items():
    images = datasets.load(name, EVAL_IMAGES, 2 * C, seed=seed, progress=False)
    g = torch.Generator().manual_seed(123)
    x_no, y_no, boxes = sample_pairs(
        images, pairs, C, overlap_prob=0.0, generator=g, return_boxes=True
    )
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
    s_no = np.minimum(
        s_in_view, best_partial_mse(current, goal)
    )  # best over both kinds of placement
    ambiguous = torch.from_numpy(s_no <= threshold)
    p = predict(x_no)

    def success(sel=None):
        """Table 1's non-overlap success on the no-overlap pairs selected by the bool mask ``sel``."""
        return (
            None
            if sel is not None and not bool(sel.any())
            else (
                nonoverlap_success(p, y_no, C)
                if sel is None
                else nonoverlap_success(p[sel], y_no[sel], C)
            )
        )

    rec = {
        "domain": label,
        "weights": weights,
        "pairs": pairs,
        "crop_size": C,
        "true_pair_mse_p50_p95": [float(np.median(s_ov)), threshold],
        "nonoverlap_mse_p5_p50": [float(np.quantile(s_no, 0.05)), float(np.median(s_no))],
        "ambiguous_fraction_in_view_only": float((s_in_view <= threshold).mean()),
        "ambiguous_fraction": float(ambiguous.double().mean()),
        "success_all": success(),
        "success_ambiguous": success(ambiguous),
        "success_unambiguous": success(~ambiguous),
        "success_by_quadrant_relation": {k: success(sel) for k, sel in relation.items()},
        "ambiguous_fraction_by_quadrant_relation": {
            k: float(ambiguous[sel].double().mean()) for k, sel in relation.items()
        },
        # success by how well the best in-view placement explains the goal, in multiples of the threshold
        "success_by_mse_over_threshold": {
            f"{lo}-{hi}": [success(sel), float(sel.double().mean())]
            for lo, hi in ((0, 1), (1, 2), (2, 4), (4, 8), (8, 16), (16, "inf"))
            for sel in [torch.from_numpy((s_no > lo * threshold) & (s_no <= float(hi) * threshold))]
        },
    }
    run.record(rec)
