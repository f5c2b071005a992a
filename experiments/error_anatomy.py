"""Where an encoder's Overlap-IoU is lost: failed matches or imprecise boxes? (kept as run, outside the package)

    python experiments/error_anatomy.py [weights=assets/weights/ptz_all_noise.pt] [pairs=3000] [threads=2]

For each test domain (photos, rooms, held-out all-noise images; Table 1's image sets and crop size) draw
``pairs`` overlap pairs by the protocol (``ptzlab.crops.sample_pairs``, overlap probability 1) and report

* the mean IoU, split into in-view pairs and partial ones (goal partly outside the current view);
* the IoU histogram;
* the share of *matched* pairs (IoU > 0.5) and their mean IoU: the precision of a found box;
* the centre error in pixels (median, mean, 90th percentile), the median zoom error, and the share of
  overlap pairs the encoder calls "no overlap" (predicted centre within the success radius of (0, 0));
* (second line, ``oracle``) for in-view and partial pairs apart: the IoU with the true centre put in place
  of the predicted one (``true centre``), and with the true zoom (``true z``), so which of the two loses
  the IoU; the median centre error of each; and the partial pairs' IoU by the share of the goal inside the
  current view (25-50 %, 50-75 %, 75-100 %).

Mean IoU = matched share x matched IoU + the rest, so this says which of the two a better encoder must
raise. Run on 2026-12-15 (2-core CPU, idle but for two training jobs) on the fifth session's shipped
all-noise encoder, pairs=3000:

    domain     mean IoU   in-view / partial   matched (IoU > 0.5)   centre err px med / mean / p90   "no overlap"
    photos     0.849      0.861 / 0.837       94.7 % at 0.884       1.71 / 3.71 / 7.4                 1.6 %
    rooms      0.775      0.783 / 0.767       85.1 % at 0.860       2.22 / 6.07 / 17.2                1.3 %
    in-domain  0.891      0.929 / 0.853       96.5 % at 0.920       1.09 / 3.09 / 4.5                 1.8 %

On photos the encoder finds 95 % of the goals; what keeps it under 0.90 is the precision of the found
boxes (0.884; a 1.7 px median centre error on a 64 px view), which is what a finer last feature map
(``stem_pool=False``: 4 x 4 instead of 2 x 2) or a wider network might buy. Rooms lose on both counts.

The same run, the same day, on the seventh session's all-noise encoder without the stem's max-pool
(41,326 steps; beside a training job):

    photos     0.861      0.886 / 0.838       95.2 % at 0.892       1.51 / 3.62 / 7.2                 1.0 %
    rooms      0.790      0.831 / 0.750       85.5 % at 0.875       1.88 / 5.86 / 16.8                1.4 %
    in-domain  0.899      0.942 / 0.857       96.0 % at 0.931       0.90 / 2.97 / 4.3                 1.8 %

Tighter boxes where the goal lies wholly in view (photos 0.886 against 0.861, rooms 0.831 against 0.783);
partial goals gained nothing (0.838 / 0.750 against 0.837 / 0.767).

In the eighth session (idle machine, the same pairs), with the ``oracle`` line, on that shipped encoder
and on a width-32 pooled candidate (``/tmp/cand_w32p/w/ptz_all_noise.pt``, 35,015 steps; not adopted):

    python experiments/error_anatomy.py
    python experiments/error_anatomy.py weights=/tmp/cand_w32p/w/ptz_all_noise.pt

    shipped    partial IoU   with true centre / true z   centre err px   IoU at goal share 25-50 / 50-75 / 75-100 %
    photos     0.838         0.965 / 0.845                2.63            0.727 / 0.870 / 0.925
    rooms      0.750         0.937 / 0.767                3.79            0.592 / 0.788 / 0.892
    in-domain  0.857         0.957 / 0.868                1.77            0.712 / 0.904 / 0.960
    width 32   photos 0.805 (0.913 / 0.828, 2.53 px; 0.639 / 0.860 / 0.918), in-domain 0.845 (0.952 / 0.855)

(in-view pairs, shipped: photos 0.886, with true centre 0.909, with true z 0.918, centre error 0.82 px.)
The partial goals' IoU is lost on their centres, not their zoom, and most where under half of the goal
lies in the current view; even on held-out noise, its own training distribution, the encoder is at 0.71
there. Twice the width (pooled) did not help them.
"""
import json
import sys

import numpy as np
import torch

from ptzlab import datasets, load_encoder
from ptzlab.crops import sample_pairs
from ptzlab.metrics import box_iou, tolerance_px
from ptzlab.table1 import EVAL_IMAGES

kv = dict(a.split("=", 1) for a in sys.argv[1:])
weights = kv.get("weights", "assets/weights/ptz_all_noise.pt")
pairs = int(kv.get("pairs", 3000))
torch.set_num_threads(int(kv.get("threads", 2)))
model = load_encoder(weights)
C = model.crop_size
BINS = [0.0, 0.1, 0.3, 0.5, 0.7, 0.8, 0.9, 0.95, 1.0001]

for domain, name, seed in [("photos", "photos", 0), ("rooms", "rooms_test", 0), ("in-domain", "all_noise", 20000)]:
    images = datasets.load(name, EVAL_IMAGES, 2 * C, seed=seed, progress=False)
    x, y = sample_pairs(images, pairs, C, overlap_prob=1.0, generator=torch.Generator().manual_seed(1))
    pred = model.predict(x)
    iou = np.asarray(box_iou(pred.numpy(), y.numpy()))
    in_view = (y[:, 2] < 1.0).numpy()  # the protocol's partial pairs are its z = 1 ones (as in nonoverlap_ambiguity)
    centre_err = ((pred[:, :2] - y[:, :2]) * C).norm(dim=1).numpy()
    matched = iou > 0.5
    row = {
        "domain": domain, "weights": weights, "pairs": pairs, "mean_iou": float(iou.mean()),
        "in_view_iou": float(iou[in_view].mean()), "partial_iou": float(iou[~in_view].mean()),
        "histogram": {f"{lo:g}-{hi:.2g}": float(f) for lo, hi, f in
                      zip(BINS[:-1], BINS[1:], np.histogram(iou, bins=BINS)[0] / len(iou))},
        "matched_share": float(matched.mean()), "matched_iou": float(iou[matched].mean()),
        "centre_err_px": [float(np.median(centre_err)), float(centre_err.mean()), float(np.percentile(centre_err, 90))],
        "median_zoom_err": float(np.median(np.abs((pred[:, 2] - y[:, 2]).numpy()))),
        "called_no_overlap": float(((pred[:, :2] * C).norm(dim=1) <= tolerance_px(C)).float().mean()),
    }
    print(f"{domain:10s} mean IoU {row['mean_iou']:.3f}  in-view / partial {row['in_view_iou']:.3f} / "
          f"{row['partial_iou']:.3f}  matched {100 * row['matched_share']:.1f} % at {row['matched_iou']:.3f}  "
          f"centre err px {' / '.join(f'{v:.2f}' for v in row['centre_err_px'])}  "
          f"'no overlap' {100 * row['called_no_overlap']:.1f} %", flush=True)
    overlap_share = ((1 - (y[:, 0] - 0.5).abs()) * (1 - (y[:, 1] - 0.5).abs())).numpy()  # z = 1 goals
    oracle = {}
    for part, mask in (("in_view", in_view), ("partial", ~in_view)):
        p, t = pred[torch.from_numpy(mask)], y[torch.from_numpy(mask)]
        true_centre, true_z = p.clone(), p.clone()
        true_centre[:, :2], true_z[:, 2] = t[:, :2], t[:, 2]
        oracle[part] = {"iou_true_centre": float(np.mean(box_iou(true_centre.numpy(), t.numpy()))),
                        "iou_true_z": float(np.mean(box_iou(true_z.numpy(), t.numpy()))),
                        "median_centre_err_px": float(np.median(centre_err[mask]))}
    shares = [(0.25, 0.5), (0.5, 0.75), (0.75, 1.0001)]
    oracle["partial_iou_by_share"] = {f"{lo:g}-{hi:.2g}": float(iou[~in_view & (overlap_share >= lo)
                                                                    & (overlap_share < hi)].mean())
                                      for lo, hi in shares}
    row["oracle"] = oracle
    print(f"{'':10s} in-view: true centre {oracle['in_view']['iou_true_centre']:.3f}, true z "
          f"{oracle['in_view']['iou_true_z']:.3f}, centre err {oracle['in_view']['median_centre_err_px']:.2f} px;  "
          f"partial: true centre {oracle['partial']['iou_true_centre']:.3f}, true z "
          f"{oracle['partial']['iou_true_z']:.3f}, centre err {oracle['partial']['median_centre_err_px']:.2f} px, "
          f"IoU at goal share 25-50 / 50-75 / 75-100 %: "
          f"{' / '.join(f'{v:.3f}' for v in oracle['partial_iou_by_share'].values())}", flush=True)
    print(json.dumps(row))
