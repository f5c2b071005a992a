"""Where an encoder's Overlap-IoU is lost: failed matches or imprecise boxes? (docs/results.md)

    python experiments/error_anatomy.py [weights=assets/weights/ptz_all_noise.pt] [pairs=3000] [threads=2] [out=DIR]

For each test domain (photos, rooms, held-out all-noise images; Table 1's image sets and crop size) draw
``pairs`` overlap pairs by the protocol (``ptzlab.ptz.crops.sample_pairs``, overlap probability 1) and report

* the mean IoU, split into in-view pairs and partial ones (goal partly outside the current view);
* the IoU histogram;
* the share of *matched* pairs (IoU > 0.5) and their mean IoU: the precision of a found box;
* the centre error in pixels (median, mean, 90th percentile), the median zoom error, and the share of
  overlap pairs the encoder calls "no overlap";
* (second line) for in-view and partial pairs apart: the IoU with the true centre put in place of the
  predicted one, and with the true zoom, so which of the two loses the IoU; the median centre error of
  each; and the partial pairs' IoU by the share of the goal inside the current view (25-50 %, 50-75 %,
  75-100 %).

Mean IoU = matched share x matched IoU + the rest, so this says which of the two a better encoder must
raise. On the shipped encoders the partial goals lose on their centres, most where under half of the goal
lies in view. About 1 minute per encoder on two cores.
"""

import numpy as np
import torch
from _common import Run

from ptzlab import data as datasets
from ptzlab import load_encoder
from ptzlab.paper import EVAL_IMAGES
from ptzlab.ptz import box_iou, sample_pairs, tolerance_px

run = Run(__file__)
kv = run.opts
weights = kv.get("weights", "assets/weights/ptz_all_noise.pt")
pairs = int(kv.get("pairs", 3000))
torch.set_num_threads(int(kv.get("threads", 2)))
model = load_encoder(weights)
C = model.crop_size
BINS = [0.0, 0.1, 0.3, 0.5, 0.7, 0.8, 0.9, 0.95, 1.0001]

for domain, name, seed in [
    ("photos", "photos", 0),
    ("rooms", "rooms_test", 0),
    ("in-domain", "all_noise", 20000),
]:
    images = datasets.load(name, EVAL_IMAGES, 2 * C, seed=seed, progress=False)
    x, y = sample_pairs(
        images, pairs, C, overlap_prob=1.0, generator=torch.Generator().manual_seed(1)
    )
    pred = model.predict(x)
    iou = np.asarray(box_iou(pred.numpy(), y.numpy()))
    in_view = (
        y[:, 2] < 1.0
    ).numpy()  # the protocol's partial pairs are its z = 1 ones (as in nonoverlap_ambiguity)
    centre_err = ((pred[:, :2] - y[:, :2]) * C).norm(dim=1).numpy()
    matched = iou > 0.5
    row = {
        "domain": domain,
        "weights": weights,
        "pairs": pairs,
        "mean_iou": float(iou.mean()),
        "in_view_iou": float(iou[in_view].mean()),
        "partial_iou": float(iou[~in_view].mean()),
        "histogram": {
            f"{lo:g}-{hi:.2g}": float(f)
            for lo, hi, f in zip(BINS[:-1], BINS[1:], np.histogram(iou, bins=BINS)[0] / len(iou))
        },
        "matched_share": float(matched.mean()),
        "matched_iou": float(iou[matched].mean()),
        "centre_err_px": [
            float(np.median(centre_err)),
            float(centre_err.mean()),
            float(np.percentile(centre_err, 90)),
        ],
        "median_zoom_err": float(np.median(np.abs((pred[:, 2] - y[:, 2]).numpy()))),
        "called_no_overlap": float(
            ((pred[:, :2] * C).norm(dim=1) <= tolerance_px(C)).float().mean()
        ),
    }
    run.say(
        f"{domain:10s} mean IoU {row['mean_iou']:.3f}  in-view / partial {row['in_view_iou']:.3f} / "
        f"{row['partial_iou']:.3f}  matched {100 * row['matched_share']:.1f} % at {row['matched_iou']:.3f}  "
        f"centre err px {' / '.join(f'{v:.2f}' for v in row['centre_err_px'])}  "
        f"'no overlap' {100 * row['called_no_overlap']:.1f} %"
    )
    overlap_share = (
        (1 - (y[:, 0] - 0.5).abs()) * (1 - (y[:, 1] - 0.5).abs())
    ).numpy()  # z = 1 goals
    oracle = {}
    for part, mask in (("in_view", in_view), ("partial", ~in_view)):
        p, t = pred[torch.from_numpy(mask)], y[torch.from_numpy(mask)]
        true_centre, true_z = p.clone(), p.clone()
        true_centre[:, :2], true_z[:, 2] = t[:, :2], t[:, 2]
        oracle[part] = {
            "iou_true_centre": float(np.mean(box_iou(true_centre.numpy(), t.numpy()))),
            "iou_true_z": float(np.mean(box_iou(true_z.numpy(), t.numpy()))),
            "median_centre_err_px": float(np.median(centre_err[mask])),
        }
    shares = [(0.25, 0.5), (0.5, 0.75), (0.75, 1.0001)]
    oracle["partial_iou_by_share"] = {
        f"{lo:g}-{hi:.2g}": float(
            iou[~in_view & (overlap_share >= lo) & (overlap_share < hi)].mean()
        )
        for lo, hi in shares
    }
    row["oracle"] = oracle
    run.say(
        f"{'':10s} in-view: true centre {oracle['in_view']['iou_true_centre']:.3f}, true z "
        f"{oracle['in_view']['iou_true_z']:.3f}, centre err {oracle['in_view']['median_centre_err_px']:.2f} px;  "
        f"partial: true centre {oracle['partial']['iou_true_centre']:.3f}, true z "
        f"{oracle['partial']['iou_true_z']:.3f}, centre err {oracle['partial']['median_centre_err_px']:.2f} px, "
        f"IoU at goal share 25-50 / 50-75 / 75-100 %: "
        f"{' / '.join(f'{v:.3f}' for v in oracle['partial_iou_by_share'].values())}"
    )
    run.record(row)
