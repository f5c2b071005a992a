"""Fine-tune a shipped encoder with more stage-2 training, at a fixed learning rate and zoom range
(docs/results.md: "A finer last feature map", "More stage 2 on the shipped file", "Training the encoder
on smaller zooms").

    python experiments/finetune.py [weights=assets/weights/ptz_all_noise.pt] [minutes=10] [lr=1e-4] \
        [min_zoom=0.5] [threads=1] [out=DIR]

Starts from ``weights`` (train mode) and trains on Table 1's 8,000 all-noise images
(``datasets.load('all_noise', 8000, 128, seed=0)``) with the recipe's augmentation, batch 64, overlap 2/3
(the curriculum's stage 2), Adam at ``lr``, L1 loss, for ``minutes`` of training, with in-view goals from
``min_zoom`` (0.5 is the protocol; 0.25 trains for far goals). Saves the encoder (float32) to
``OUT/finetuned.pt`` and scores it before and after on held-out noise, photos and rooms (2 passes x 600
pairs) and, for ``min_zoom`` below 0.5, also at that zoom range. Score the saved file with
``experiments/far_goals.py OUT/finetuned.pt`` for its far-goal answers and an L = 1 policy on it.
Neither more steps nor a lower learning rate raised the shipped encoders' test-domain scores.
"""

import time

import torch
from _common import Run

from ptzlab import data as datasets
from ptzlab import load_encoder
from ptzlab.ptz import PairSampler, augment_pairs, evaluate_encoder, save_encoder
from ptzlab.training import ptz_loss

run = Run(__file__)
torch.set_num_threads(run.get("threads", 1, int))
weights = run.get("weights", "assets/weights/ptz_all_noise.pt")
minutes, lr, min_zoom = (
    run.get("minutes", 10.0, float),
    run.get("lr", 1e-4, float),
    run.get("min_zoom", 0.5, float),
)
tests = {
    "in-domain": datasets.load("all_noise", 1000, 128, seed=20_000, progress=False),
    "photos": datasets.load("photos", 1000, 128, seed=0, progress=False),
    "rooms": datasets.load("rooms_test", 1000, 128, seed=0, progress=False),
}


def score(model, label: str) -> None:
    for name, images in tests.items():
        for mz in sorted({0.5, min_zoom}, reverse=True):
            r = evaluate_encoder(model, images, passes=2, pairs_per_pass=600, min_zoom=mz)
            iou, ok = r["overlap_iou"][0], r["nonoverlap_success"][0]
            run.say(f"{label:6s} {name:9s} z >= {mz}: Overlap-IoU {iou:.3f}  non-overlap {ok:.3f}")
            run.record(
                {
                    "model": label,
                    "domain": name,
                    "min_zoom": mz,
                    "overlap_iou": iou,
                    "nonoverlap_success": ok,
                }
            )


encoder = load_encoder(weights)
score(encoder, "before")
encoder.train()
images = datasets.load("all_noise", 8000, 128, seed=0, progress=False)
sampler = PairSampler(images, encoder.crop_size)
optimizer = torch.optim.Adam(encoder.parameters(), lr=lr)
generator = torch.Generator().manual_seed(0)
step, spent, losses = 0, 0.0, []
while spent < 60 * minutes:
    t0 = time.perf_counter()
    x, y = sampler.sample(64, 2 / 3, generator, min_zoom=min_zoom)
    loss = ptz_loss(encoder(augment_pairs(x, generator)), y)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    losses.append(float(loss.detach()))
    step += 1
    spent += time.perf_counter() - t0
    if step % 2000 == 0:
        run.say(f"step {step}, {spent / 60:.1f} min, loss {sum(losses[-2000:]) / 2000:.4f}")
encoder.eval()
save_encoder(
    encoder,
    run.out / "finetuned.pt",
    train_data="all_noise",
    min_zoom=min_zoom,
    steps=step,
    train_seconds=round(spent, 1),
    finetuned_from=str(weights),
)
run.say(f"{step} steps in {spent / 60:.1f} min, saved {run.out / 'finetuned.pt'}")
score(encoder, "after")
