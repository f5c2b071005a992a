"""Train a PTZ encoder on rendered motion pairs (``ptzlab.data.pair_sets``) and score it on held-out pairs.

``python -m ptzlab.training.motion --data noise_rooms --minutes 35 --init all_noise --out ptz_noise_rooms.pt``
trains with the package's loop (``ptzlab.training.train.train_ptz``: L1, Adam, the curriculum - overlap pairs first,
then no-overlap pairs mixed in - checkpointed and resumable) on pairs of the training set, validates on
``noise_rooms_val`` (noise rooms training never saw), and records its settings and its validation scores in
the encoder file. :func:`pair_scores` is the validation measure used to choose the settings.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from ptzlab.base import data_paths
from ptzlab.base.runtime import cache_dir
from ptzlab.data import sets as datasets
from ptzlab.data.motion_pairs import MotionPairs, MotionPairSampler, render_start_pairs
from ptzlab.data.pair_sets import DEFAULT_AWAY_SHARE, load_pairs, pair_set_layouts
from ptzlab.ptz.crops import PairSampler, pairs_to_input
from ptzlab.ptz.metrics import box_iou, tolerance_px
from ptzlab.ptz.models import save_encoder
from ptzlab.training.config import recipe_with
from ptzlab.training.train import encoder_meta, train_ptz

TRAIN_PAIRS = 20_000
VAL_PAIRS = 2_000

# The Table 1 rows trained on motion pairs (``python -m ptzlab table1 --rows noise_rooms``): row -> pair set.
MOTION_ROWS = {"noise_rooms": "noise_rooms", "rooms_motion": "rooms_motion"}
# Their settings, chosen on noise_rooms_val (docs/results.md, "Noise that moves"): start from the shipped
# all-noise encoder, a quarter of every batch all-noise crop pairs, half of stage 2's pairs no-overlap pairs
MOTION_SETTINGS = {
    "init": "all_noise",
    "crop_share": 0.25,
    "nonoverlap_share": 0.5,
    "away_share": DEFAULT_AWAY_SHARE,
    "train_pairs": TRAIN_PAIRS,
}
# recipe entries of those rows (ptzlab.paper.table1.RowSpec.recipe): the all-noise row's stem (so that it can
# start there), a short stage 1 (the starting encoder has been through the curriculum) and stage 2 at 3e-4
MOTION_RECIPE = (("stem_pool", False), ("stage1_fraction", 0.3), ("stage2_lr", 3e-4))
MOTION_MINUTES = 38.0


@torch.no_grad()
def predict_pairs(encoder, pairs: MotionPairs, batch: int = 256) -> np.ndarray:
    """float64 (N, 3): the encoder's (p, t, z) on every pair. Lesson 3 §4."""
    encoder.eval()
    c = int(encoder.crop_size)
    out = []
    for i in range(0, len(pairs), batch):
        x = pairs_to_input(pairs.current[i : i + batch], pairs.goal[i : i + batch], c)
        out.append(encoder(x).float())
    return torch.cat(out).double().numpy()


def pair_scores(encoder, pairs: MotionPairs) -> dict:
    """Overlap-IoU on the overlap pairs, "no overlap" success (predicted centre within ``tolerance_px`` of
    (0, 0)) on the no-overlap pairs, and how often it says "no overlap" for an overlap pair (None: no such pairs).
    Lesson 3 §4."""
    pred = predict_pairs(encoder, pairs)
    overlap = pairs.overlap
    near_origin = np.hypot(pred[:, 0], pred[:, 1]) * encoder.crop_size <= tolerance_px(
        encoder.crop_size
    )
    iou = box_iou(pred, pairs.ptz.astype(np.float64))

    def mean(values):
        return round(float(values.mean()), 4) if len(values) else None

    return {
        "overlap_iou": mean(iou[overlap]),
        "nonoverlap_success": mean(near_origin[~overlap]),
        "says_no_overlap_in_view": mean(near_origin[overlap]),
        "overlap_pairs": int(overlap.sum()),
        "nonoverlap_pairs": int((~overlap).sum()),
    }


def validation_scores(encoder, seed: int = 0, per_room: int = 40) -> dict:
    """:func:`pair_scores` in the held-out noise rooms (``noise_rooms_val``) on motion pairs, on start-facing
    goal pairs (the goal 5 steps ahead) and on goals behind the start (``ptzlab.data.motion_pairs.start_pairs``).
    Lesson 3 §4."""
    layouts, _ = pair_set_layouts("noise_rooms_val")
    facing, behind = render_start_pairs(layouts, per_room, int(encoder.crop_size), seed + 3)
    val = load_pairs("noise_rooms_val", VAL_PAIRS, int(encoder.crop_size), seed + 1)
    return {
        "motion": pair_scores(encoder, val),
        "start_facing": pair_scores(encoder, facing),
        "behind": pair_scores(encoder, behind),
    }


def motion_source(pairs: MotionPairs, crop_share: float, nonoverlap_share: float | None, seed: int):
    """The training pair source: motion pairs, with ``crop_share`` of each batch all-noise crop pairs.
    Lesson 3 §4."""
    crops = None
    if crop_share > 0:
        crops = PairSampler(
            datasets.load("all_noise", 8000, 2 * pairs.crop_size, seed=seed, progress=False),
            pairs.crop_size,
        )
    return MotionPairSampler(
        pairs, crops=crops, crop_share=crop_share, nonoverlap_share=nonoverlap_share
    )


def train_motion_encoder(
    data: str,
    minutes: float,
    out,
    init: str | None = "all_noise",
    crop_share: float = 0.0,
    nonoverlap_share: float | None = None,
    away_share: float = DEFAULT_AWAY_SHARE,
    seed: int = 0,
    train_pairs: int = TRAIN_PAIRS,
    checkpoint=None,
    progress: bool = True,
    recipe: dict | None = None,
    **meta,
):
    """Train on pair set ``data`` for ``minutes`` and save the encoder (float16) to ``out``; returns its
    validation scores (:func:`validation_scores`). Lesson 3 §4.

    ``recipe`` is the whole recipe (``ptzlab.paper.table1.row_recipe``; default the motion rows'); ``meta`` entries
    are recorded in the file too."""
    recipe = dict(recipe) if recipe is not None else recipe_with(dict(MOTION_RECIPE))
    pairs = load_pairs(data, train_pairs, 64, seed, away_share)
    val = load_pairs("noise_rooms_val", VAL_PAIRS, 64, seed + 1, away_share)
    init_path = None if init in (None, "none") else data_paths.find(f"weights/ptz_{init}.pt")
    checkpoint = (
        Path(checkpoint) if checkpoint else cache_dir() / "motion" / f"{Path(out).stem}.state"
    )
    result = train_ptz(
        motion_source(pairs, crop_share, nonoverlap_share, seed),
        val,
        data=data,
        crop_size=64,
        max_seconds=60.0 * minutes,
        seed=seed,
        checkpoint=checkpoint,
        checkpoint_every_seconds=60.0,
        init_weights=init_path,
        progress=progress,
        eval_every=100,
        val_pairs=512,
        **recipe,
    )
    scores = validation_scores(result.model, seed)
    hist = {k: result.history[k] for k in ("step", "loss", "stage")}
    save_encoder(
        result.model,
        out,
        half=True,
        **encoder_meta(
            result,
            table1_row=Path(out).stem.removeprefix("ptz_"),
            preset="classroom",
            init=init or "none",
            crop_share=crop_share,
            nonoverlap_share=nonoverlap_share,
            away_share=away_share,
            train_pairs=train_pairs,
            budget_minutes=minutes,
            validation=scores,
            validation_set="noise_rooms_val",
            **meta,
            **{k: v for k, v in recipe.items() if k not in ("width", "precision", "stem_pool")},
        ),
        history=hist,
    )
    return scores


def main(argv=None) -> int:
    """``python -m ptzlab.training.motion --data noise_rooms --minutes M --out PATH [--set KEY=VALUE]``:
    trains one encoder on motion pairs, prints its settings and validation scores as JSON; returns 0.
    Lesson 3 §4."""
    p = argparse.ArgumentParser(
        prog="python -m ptzlab.training.motion", description=__doc__.splitlines()[0]
    )
    p.add_argument("--data", default="noise_rooms", choices=("noise_rooms", "rooms_motion"))
    p.add_argument("--minutes", type=float, required=True)
    p.add_argument("--out", required=True)
    p.add_argument(
        "--init", default="all_noise", help="encoder row to start from (assets/weights), or 'none'"
    )
    p.add_argument("--crop-share", type=float, default=0.0)
    p.add_argument("--nonoverlap-share", type=float, default=None)
    p.add_argument("--away-share", type=float, default=DEFAULT_AWAY_SHARE)
    p.add_argument("--train-pairs", type=int, default=TRAIN_PAIRS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--checkpoint", default=None)
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a recipe entry (ptzlab.training.config.recipe_with), e.g. stage1_fraction=0.3",
    )
    args = p.parse_args(argv)
    scores = train_motion_encoder(
        args.data,
        args.minutes,
        args.out,
        args.init,
        args.crop_share,
        args.nonoverlap_share,
        args.away_share,
        args.seed,
        args.train_pairs,
        args.checkpoint,
        progress=False,
        recipe=recipe_with({"stem_pool": False, **dict(item.split("=", 1) for item in args.set)}),
    )
    print(json.dumps({"out": args.out, **vars(args), "validation": scores}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
