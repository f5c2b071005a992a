"""Fine-tune the shipped all-noise encoder on smaller zooms (z ~ U(0.25, 1)), to see whether a PTZ encoder
that has already learnt matching can learn far goals, and whether that helps the navigator.

    python experiments/finetune_wide_zoom.py MINUTES OUT.pt

Starts from ``assets/weights/ptz_all_noise.pt`` (train mode), trains on the same 8,000 all-noise images as
Table 1 (``datasets.load('all_noise', 8000, 128, seed=0)``) with the recipe's augmentation, batch 64,
overlap 2/3 (the curriculum's stage 2), Adam at the stage-2 lr 1e-4, L1 loss, one torch thread, for
MINUTES of training, then saves the encoder (float32) to OUT.pt. It is not a shipped weight: Figure 4's
``all_noise_wide_zoom`` row is the from-scratch run of ``python -m ptzlab table1``. Score it with
``python experiments/far_goals.py`` after copying it to ``assets/weights/ptz_<name>.pt`` with a policy, or
with the evaluation at the end of this script (Overlap-IoU on held-out noise and rooms at both zoom ranges).

Run on 2026-12-14 (2-core CPU, one thread, beside other jobs): ``python experiments/finetune_wide_zoom.py 40
/tmp/s3/ft/ptz_all_noise_ft_wide.pt``, 23.7k steps (training loss 0.066 -> 0.050). Its own evaluation: rooms
IoU 0.750 (z >= 0.5) / 0.671 (z >= 0.25), non-overlap 0.476; noise 0.848 / 0.784, non-overlap 0.936.
``python experiments/far_goals.py /tmp/s3/ft/ptz_all_noise_ft_wide.pt``: rooms 0.747 / 0.670, noise
0.850 / 0.790 (the shipped encoder: 0.743 / 0.658, 0.846 / 0.763); facing the goal 1.5 m ahead it answers
"no overlap" 37 % of the time (shipped 45 %) and otherwise z 0.68 where the geometric zoom is 0.42; a new
L = 1 head on it navigates at 0.287 (shipped 0.26). Not shipped.
"""
import sys
import time

import torch

from ptzlab import datasets
from ptzlab.augment import augment_pairs
from ptzlab.crops import PairSampler
from ptzlab.metrics import evaluate_encoder
from ptzlab.models import load_encoder, save_encoder
from ptzlab.train import ptz_loss

torch.set_num_threads(1)
minutes, out = float(sys.argv[1]), sys.argv[2]
encoder = load_encoder("assets/weights/ptz_all_noise.pt").train().to(memory_format=torch.channels_last)
images = datasets.load("all_noise", 8000, 128, seed=0, progress=False)
sampler = PairSampler(images, 64)
optimizer = torch.optim.Adam(encoder.parameters(), lr=1e-4)
generator = torch.Generator().manual_seed(0)
step, spent, losses = 0, 0.0, []
while spent < 60 * minutes:
    t0 = time.perf_counter()
    x, y = sampler.sample(64, 2 / 3, generator, min_zoom=0.25)
    loss = ptz_loss(encoder(augment_pairs(x, generator).contiguous(memory_format=torch.channels_last)), y)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    losses.append(float(loss.detach()))
    step += 1
    spent += time.perf_counter() - t0
    if step % 2000 == 0:
        print(f"step {step}, {spent / 60:.1f} min, loss {sum(losses[-2000:]) / 2000:.4f}", flush=True)
encoder.eval()
save_encoder(encoder, out, train_data="all_noise", min_zoom=0.25, steps=step, train_seconds=round(spent, 1),
             finetuned_from="assets/weights/ptz_all_noise.pt")
tests = {"rooms": datasets.load("rooms_test", 500, 128, seed=0, progress=False),
         "noise": datasets.load("all_noise", 500, 128, seed=20_000, progress=False)}
for name, test in tests.items():
    for mz in (0.5, 0.25):
        res = evaluate_encoder(encoder, test, passes=2, min_zoom=mz)
        print(f"{name} z >= {mz}: IoU {res['overlap_iou'][0]:.3f}, non-overlap {res['nonoverlap_success'][0]:.3f}")
