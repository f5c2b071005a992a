"""Short PTZ recipe experiments behind ptzlab.table1.RECIPE (kept as run, outside the package).

    python experiments/recipe_search.py NAME [minutes=10] [aug=none|sat|std] [init=PATH] [threads=1] \
        [n=8000] [data=all_noise] [TrainConfig field=value ...]

Trains one width-16 encoder for ``minutes`` (TrainConfig fields override the Table 1 recipe of the first
session; ``init`` fine-tunes a checkpoint), evaluates it (2 passes x 600 pairs) on photos, rooms, held-out
in-domain images and those in greyscale, prints one JSON line and appends it to /tmp/exp/results.jsonl.
``aug=sat`` is the desaturation transform below (what ptzlab.augment.augment_pairs now does by default, in
a different random-draw order); ``aug=std`` is augment_pairs as it stood when these ran (the same plus blur
with probability 0.3). The records of the 2026-12-14 runs (two at a time, one thread each, idle 2-core
CPU) are in assets/results/recipe_search.jsonl:

    python experiments/recipe_search.py s10_none minutes=10
    python experiments/recipe_search.py s10_sat aug=sat minutes=10
    python experiments/recipe_search.py s10_pkgaug aug=std minutes=10
    python experiments/recipe_search.py s10_sat_cos aug=sat lr_schedule=cosine minutes=10
    python experiments/recipe_search.py s15_sat_w16 aug=sat minutes=15
    python experiments/recipe_search.py s15_sat_w32 aug=sat width=32 minutes=15
    python experiments/recipe_search.py ft_sat init=<first session's ptz_all_noise.pt> aug=sat minutes=5 lr=0.0001 stage1_fraction=0.01

and, in the fourth session (the package's augment_pairs; bf16 autocast against fp32, same budget, side by side):

    python experiments/recipe_search.py s10_pkg_fp32 minutes=10 augment=1
    python experiments/recipe_search.py s10_pkg_bf16 minutes=10 augment=1 precision=bf16

bf16 made 6,672 steps to fp32's 4,904 (1.36x) and scored photos 0.698 / 0.739 against 0.676 / 0.694,
in-domain 0.722 / 0.843 against 0.691 / 0.826: the extra steps, no loss from the arithmetic.
Then two leads for the recipe, side by side (not adopted: one run each, and this pair ran faster per
process than the pair above, 1,080 and 925 samples/s against 711, so compare within the pair only):

    python experiments/recipe_search.py s10_bf16_b128 minutes=10 augment=1 precision=bf16 batch_size=128
    python experiments/recipe_search.py s10_bf16_switch40 minutes=10 augment=1 precision=bf16 stage1_fraction=0.4

batch 128: 5,061 steps, photos 0.729 / 0.739, rooms 0.646 / 0.496, in-domain 0.734 / 0.878; stage 2 from
40 % of the budget: 8,673 steps, photos 0.718 / 0.680, rooms 0.647 / 0.478, in-domain 0.728 / 0.914.

In the fifth session (fused augmentation), batch 64 against 128 in one side-by-side pair, 10 minutes each:

    python experiments/recipe_search.py s10_fused_b64 minutes=10 augment=1 precision=bf16
    python experiments/recipe_search.py s10_fused_b128 minutes=10 augment=1 precision=bf16 batch_size=128

batch 64: 9,670 steps, photos 0.742 / 0.743, rooms 0.675 / 0.527, in-domain 0.760 / 0.845; batch 128:
5,502 steps, photos 0.721 / 0.764, rooms 0.648 / 0.538, in-domain 0.745 / 0.885. Higher non-overlap, lower
IoU, as in the fourth session's pair: no clear gain, so the recipe keeps batch 64.

In the sixth session, an exponential moving average of the weights (``TrainConfig.ema_decay``), two decays
side by side, 10 minutes each; each run also scores its own last iterate (the ``raw_`` keys), so the
comparison within a run is exact:

    python experiments/recipe_search.py s10_fused_ema0.999 minutes=10 augment=1 precision=bf16 ema_decay=0.999
    python experiments/recipe_search.py s10_fused_ema0.9995 minutes=10 augment=1 precision=bf16 ema_decay=0.9995

decay 0.999 (8,735 steps): photos 0.721 / 0.740 against the iterate's 0.714 / 0.756, rooms 0.663 / 0.522
against 0.657 / 0.517, in-domain 0.759 / 0.817 against 0.748 / 0.872; decay 0.9995 (8,663 steps): photos
0.716 / 0.665 against 0.728 / 0.745, in-domain 0.758 / 0.679 against 0.756 / 0.863. The average gains at
most a point of IoU and loses non-overlap success, the more so the longer it reaches back (0.9995 still
weighs the overlap-only stage-1 weights by 0.9995^3500 = 17 %): not adopted, ema_decay stays 0.

In the seventh session, does the shipped all-noise encoder (79,213 steps, the last 32,892 at lr 1e-4) gain
from a learning-rate decay at the end? Ten more minutes of stage 2 from its weights at lr 1e-5 against the
same at lr 1e-4 (the control: extra steps without the decay), side by side, and the file as it is
(``minutes=0`` scores ``init`` without training):

    python experiments/recipe_search.py ft_base0 init=assets/weights/ptz_all_noise.pt minutes=0
    python experiments/recipe_search.py ft_tail1e-5 init=assets/weights/ptz_all_noise.pt minutes=10 augment=1 precision=bf16 stage1_fraction=0.01 lr=1e-5 stage2_lr=1e-5
    python experiments/recipe_search.py ft_cont1e-4 init=assets/weights/ptz_all_noise.pt minutes=10 augment=1 precision=bf16 stage1_fraction=0.01 lr=1e-4 stage2_lr=1e-4

shipped: photos 0.850 / 0.847, rooms 0.770 / 0.599, in-domain 0.892 / 0.918; + 8,005 steps at 1e-5: photos
0.847 / 0.846, rooms 0.773 / 0.608, in-domain 0.892 / 0.930; + 7,963 steps at 1e-4: photos 0.846 / 0.841,
rooms 0.773 / 0.584, in-domain 0.890 / 0.931. Neither the decay nor more steps moves photos or in-domain
IoU: at width 16 the recipe has converged, so the next lever is the network (``python -m ptzlab table1
--set ...``; ``experiments/error_anatomy.py``), not the schedule.

In the eighth session, the same question for the seventh session's shipped encoder without the stem pool
(41,326 steps, half the pooled file's): twenty more minutes of stage 2 at lr 1e-4 on both threads, and the
file as it is, scored on the same pairs:

    python experiments/recipe_search.py ft8_base0 init=assets/weights/ptz_all_noise.pt minutes=0 threads=2
    python experiments/recipe_search.py ft8_cont1e-4 init=assets/weights/ptz_all_noise.pt minutes=20 threads=2 augment=1 precision=bf16 stage1_fraction=0.01 lr=1e-4 stage2_lr=1e-4

shipped: photos 0.863 / 0.833, rooms 0.781 / 0.680, in-domain 0.902 / 0.958; + 14,310 steps: photos
0.865 / 0.803, rooms 0.782 / 0.617, in-domain 0.907 / 0.969. More stage 2 fits the held-out noise a little
better but the test domains' IoU does not move and their non-overlap success falls (3 and 6 points): more
steps of the same recipe are not the lever for this encoder either.

In the tenth session, the training data: the paper's all-noise mix against ``all_noise_plus`` (the same
four slots plus dead leaves and spectral noise, 1/6 of the images each), the shipped row's recipe (no stem
pool), side by side, one thread each, 12 minutes:

    python experiments/recipe_search.py s12_all_noise minutes=12 threads=1 data=all_noise augment=1 precision=bf16 stem_pool=0
    python experiments/recipe_search.py s12_all_noise_plus minutes=12 threads=1 data=all_noise_plus augment=1 precision=bf16 stem_pool=0

all_noise (5,466 steps): photos 0.722 / 0.653, rooms 0.670 / 0.418; all_noise_plus (5,417 steps): photos
0.705 / 0.792, rooms 0.658 / 0.658 (the ``in`` keys score each run's own held-out data, so they do not
compare). A point and a half of IoU for 14 and 24 points of non-overlap success: it led to the 55-minute
``all_noise_plus`` row of Table 1.

In the eleventh session, ``all_noise_tiled`` (``all_noise_plus`` with ``ptzlab.noise.tiled`` added, 1/7 of
the images each) against ``all_noise_plus``, the same way:

    python experiments/recipe_search.py s12b_all_noise_tiled minutes=12 threads=1 data=all_noise_tiled augment=1 precision=bf16 stem_pool=0
    python experiments/recipe_search.py s12b_all_noise_plus minutes=12 threads=1 data=all_noise_plus augment=1 precision=bf16 stem_pool=0

all_noise_tiled (6,958 steps): photos 0.729 / 0.788, rooms 0.688 / 0.638; all_noise_plus (6,923 steps):
photos 0.741 / 0.741, rooms 0.690 / 0.618. Within the run-to-run spread of these screens (the tenth
session's all_noise_plus run gave 0.705 / 0.792 and 0.658 / 0.658); the 55-minute row decides. A second
pair at training seed 1 (``s12c_all_noise_tiled_seed1`` / ``s12c_all_noise_plus_seed1``, the same commands
with ``seed=1``; 5,556 and 5,585 steps) went the other way on non-overlap: photos 0.716 / 0.754 against
0.705 / 0.808, rooms 0.673 / 0.587 against 0.680 / 0.605. At 12 minutes the two mixes are not told apart.

Then the encoder's head (``ptzlab.models.PTZEncoder(head=...)``): the Linear reading layer4's whole 4 x 4
map (``flatten``) instead of its average (``pool``, the paper's), on ``all_noise_plus``, side by side:

    python experiments/recipe_search.py s12h_flatten minutes=12 threads=1 data=all_noise_plus augment=1 precision=bf16 stem_pool=0 head=flatten
    python experiments/recipe_search.py s12h_pool minutes=12 threads=1 data=all_noise_plus augment=1 precision=bf16 stem_pool=0 head=pool

flatten (6,747 steps): photos 0.733 / 0.756, rooms 0.695 / 0.634, held-out 0.751 / 0.765; pool (6,697
steps): photos 0.747 / 0.760, rooms 0.694 / 0.587, held-out 0.750 / 0.705. The box is no better placed
(IoU equal or lower): the average pool is not what limits it. Not pursued.

In the twelfth session, after the tiled row's seed-1 replicate made less IoU with fewer steps: does a
longer stage 1 (overlap pairs only, lr 1e-3) raise the IoU? Stage 2 from 75 % of the budget against the
recipe's 60 %, on ``all_noise_tiled``, side by side:

    python experiments/recipe_search.py s12s_switch75 minutes=12 threads=1 data=all_noise_tiled augment=1 precision=bf16 stem_pool=0 stage1_fraction=0.75
    python experiments/recipe_search.py s12s_switch60 minutes=12 threads=1 data=all_noise_tiled augment=1 precision=bf16 stem_pool=0 stage1_fraction=0.6

switch 75 % (5,731 steps): photos 0.710 / 0.775, rooms 0.683 / 0.587, held-out 0.706 / 0.620; switch 60 %
(5,783 steps): photos 0.717 / 0.753, rooms 0.674 / 0.609, held-out 0.705 / 0.636. No IoU gain; the
recipe keeps 60 %.
"""
import sys, json, time, numpy as np, torch
import ptzlab.train as T, ptzlab.augment as A
from ptzlab import datasets
from ptzlab.models import load_encoder
from ptzlab.metrics import evaluate_encoder
name = sys.argv[1]; kv = dict(a.split("=", 1) for a in sys.argv[2:])
torch.set_num_threads(int(kv.pop("threads", 1)))
init = kv.pop("init", None); aug = kv.pop("aug", "none"); n = int(kv.pop("n", 8000)); data = kv.pop("data", "all_noise")
minutes = float(kv.pop("minutes", 5))
cfg = dict(width=16, batch_size=64, lr=1e-3, stage2_lr=1e-4, stage1_fraction=0.6, crop_size=64)
for k, v in kv.items():
    cfg[k] = type(T.TrainConfig.__dataclass_fields__[k].default)(v) if not isinstance(T.TrainConfig.__dataclass_fields__[k].default, bool) else v == "1"
if init:
    orig = T.PTZEncoder
    def make(*a, **k):
        m = load_encoder(init); m.train(); return m
    T.PTZEncoder = make
def sat_aug(x, g, smax=1.0):
    b, _, h, w = x.shape
    v = x.reshape(b, 2, 3, h, w)
    perm = torch.argsort(torch.rand((b, 3), generator=g), dim=1)
    v = torch.gather(v, 2, perm.view(b, 1, 3, 1, 1).expand(b, 2, 3, h, w))
    s = torch.rand((b,), generator=g) * smax
    s = torch.where(torch.rand((b,), generator=g) < 0.25, torch.zeros_like(s), s)
    gray = v.mean(dim=2, keepdim=True)
    v = gray + s.view(b, 1, 1, 1, 1) * (v - gray)
    c = 0.5 + torch.rand((b,), generator=g)
    off = 0.25 * (2 * torch.rand((b,), generator=g) - 1)
    mean = v.mean(dim=(1, 2, 3, 4), keepdim=True)
    v = (v - mean) * c.view(b, 1, 1, 1, 1) + mean + off.view(b, 1, 1, 1, 1)
    return v.reshape(b, 6, h, w).clamp(-1, 1)
if aug == "sat":
    A.augment_pairs = sat_aug; cfg["augment"] = True
elif aug == "std":
    cfg["augment"] = True
imgs = datasets.load(data, n, 128, seed=0, progress=False)
val = datasets.load(data, 500, 128, seed=10000, progress=False)
t0 = time.time()
if minutes > 0:
    res = T.train_ptz(imgs, val, T.TrainConfig(**cfg), max_seconds=minutes * 60, progress=False)
    m, steps, sps, raw = res.model, res.steps, res.samples_per_second, res.raw_model
else:  # minutes=0: score the init checkpoint as it is (the baseline of a fine-tuning comparison)
    m, steps, sps, raw = load_encoder(init), 0, 0.0, None
out = {"name": name, "steps": steps, "sps": sps, "cfg": cfg, "aug": aug, "init": init, "n": n, "minutes": minutes}
ph = datasets.load("photos", 1000, 128, seed=0, progress=False)
rm = datasets.load("rooms_test", 1000, 128, seed=0, progress=False)
nz = datasets.load(data, 1000, 128, seed=20000, progress=False)
gray = lambda x: np.repeat(x.astype(np.float32).mean(-1, keepdims=True), 3, -1).astype(np.uint8)
# with ema_decay > 0, m is the weight average and the same run's last iterate is scored too ("raw_" keys)
for prefix, model in [("", m)] + ([("raw_", raw)] if raw is not None else []):
    for nm, im in [("photos", ph), ("rooms", rm), ("in", nz), ("in_gray", gray(nz))]:
        r = evaluate_encoder(model, im, passes=2, pairs_per_pass=600)
        out[prefix + nm] = [round(r["overlap_iou"][0], 3), round(r["nonoverlap_success"][0], 3)]
print(json.dumps(out), flush=True)
__import__("os").makedirs("/tmp/exp", exist_ok=True); open("/tmp/exp/results.jsonl", "a").write(json.dumps(out) + "\n")
torch.save(m.state_dict(), f"/tmp/exp/{name}.pt")
