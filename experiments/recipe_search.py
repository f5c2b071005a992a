"""Short training runs of recipe variants, scored on every domain (docs/results.md, "The training recipe").

    python experiments/recipe_search.py NAME [minutes=10] [threads=1] [n=8000] [data=all_noise] \
        [FIELD=VALUE ...] [out=DIR]

Trains one encoder for ``minutes`` on ``n`` images of ``data`` (``ptzlab.data.sets``, seed 0; 500 more of
seed 10,000 for the validation loss) through ``ptzlab.training.train.train_ptz``. The base settings are width 16,
batch 64, lr 1e-3 then 1e-4, stage 2 from 60 % of the budget, crop 64, fp32, no augmentation; each
``FIELD=VALUE`` overrides a ``ptzlab.training.train.TrainConfig`` field (``augment=1``, ``precision=bf16``,
``stem_pool=0``, ``batch_size=128``, ``stage1_fraction=0.75``, ``seed=1`` ...). The encoder is then scored
(2 passes x 600 pairs) on photos, held-out rooms, held-out images of ``data`` (seed 20,000, key ``in``)
and those in grey (``in_gray``): [Overlap-IoU, non-overlap success] per key. Prints one JSON line, appends
it to ``OUT/results.jsonl`` and saves the encoder as ``OUT/NAME.pt``. The shipped records of these runs
are ``assets/results/recipe_search.jsonl``; run the variants of one comparison side by side (one thread
each) so that they get the same machine speed.

    python experiments/recipe_search.py s10_none minutes=10
    python experiments/recipe_search.py s10_sat minutes=10 augment=1
"""

import json

import numpy as np
import torch
from _common import Run

from ptzlab import data as datasets
from ptzlab.ptz import evaluate_encoder, save_encoder
from ptzlab.training import TrainConfig, train_ptz

run = Run(__file__)
name = run.args[0]
opts = dict(run.opts)
torch.set_num_threads(int(opts.pop("threads", 1)))
n, data, minutes = (
    int(opts.pop("n", 8000)),
    opts.pop("data", "all_noise"),
    float(opts.pop("minutes", 10)),
)
# the base of every comparison in docs/results.md: fp32 and no augmentation (not TrainConfig's defaults)
cfg = dict(
    width=16,
    batch_size=64,
    lr=1e-3,
    stage2_lr=1e-4,
    stage1_fraction=0.6,
    crop_size=64,
    augment=False,
    precision="fp32",
)
fields = TrainConfig.__dataclass_fields__
for key, value in opts.items():
    if key not in fields:
        raise SystemExit(f"unknown TrainConfig field {key!r}")
    kind = type(fields[key].default)
    cfg[key] = (
        value in ("1", "true", "True")
        if kind is bool
        else (value if fields[key].default is None else kind(value))
    )

images = datasets.load(data, n, 128, seed=0, progress=False)
val = datasets.load(data, 500, 128, seed=10000, progress=False)
result = train_ptz(images, val, TrainConfig(**cfg), max_seconds=minutes * 60, progress=False)
out = {
    "name": name,
    "steps": result.steps,
    "sps": result.samples_per_second,
    "cfg": cfg,
    "n": n,
    "data": data,
    "minutes": minutes,
}
tests = {
    "photos": datasets.load("photos", 1000, 128, seed=0, progress=False),
    "rooms": datasets.load("rooms_test", 1000, 128, seed=0, progress=False),
    "in": datasets.load(data, 1000, 128, seed=20000, progress=False),
}
tests["in_gray"] = np.repeat(tests["in"].astype(np.float32).mean(-1, keepdims=True), 3, -1).astype(
    np.uint8
)
for key, test in tests.items():
    r = evaluate_encoder(result.model, test, passes=2, pairs_per_pass=600)
    out[key] = [round(r["overlap_iou"][0], 3), round(r["nonoverlap_success"][0], 3)]
run.say(json.dumps(out))
run.record(out)
save_encoder(result.model, run.out / f"{name}.pt")
