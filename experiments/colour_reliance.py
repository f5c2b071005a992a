"""How much of an encoder's matching is colour: Overlap-IoU / non-overlap on photos, rooms and held-out
all-noise images, each in colour, in greyscale and contrast-stretched (2 passes x 600 pairs).

    python experiments/colour_reliance.py            # the shipped assets/weights/ptz_all_noise.pt
    git show a7bd94e~1:assets/weights/ptz_all_noise.pt > /tmp/old.pt   # the first session's encoder
    PTZ=/tmp/old.pt python experiments/colour_reliance.py

On the first session's encoder (no augmentation) it printed noise 0.845 / 0.934 but noise gray
0.579 / 0.007, photos 0.652 / 0.174, photos gray 0.563 / 0.015: the encoder matched colours.
"""
import os
import numpy as np, torch, time
from ptzlab import datasets
from ptzlab.models import load_encoder
from ptzlab.metrics import evaluate_encoder
torch.set_num_threads(2)
enc = load_encoder(os.environ.get("PTZ", "assets/weights/ptz_all_noise.pt"))
ph = datasets.load("photos", 1000, 128, seed=0, progress=False)
rm = datasets.load("rooms_test", 1000, 128, seed=0, progress=False)
nz = datasets.load("all_noise", 1000, 128, seed=20000, progress=False)
def gray(x): g = x.astype(np.float32).mean(-1, keepdims=True); return np.repeat(g,3,-1).astype(np.uint8)
def stretch(x):
    f = x.astype(np.float32); lo = f.min(axis=(1,2,3),keepdims=True); hi=f.max(axis=(1,2,3),keepdims=True)
    return ((f-lo)/(hi-lo+1e-6)*255).astype(np.uint8)
def ev(name, imgs, m=enc):
    r = evaluate_encoder(m, imgs, passes=2, pairs_per_pass=600)
    print(f"{name:28s} iou {r['overlap_iou'][0]:.3f} non {r['nonoverlap_success'][0]:.3f}", flush=True)
for nm, im in [("photos",ph),("rooms",rm),("noise",nz)]:
    ev(nm, im); ev(nm+" gray", gray(im)); ev(nm+" stretch", stretch(im))
# stats
for nm, im in [("photos",ph),("rooms",rm),("noise",nz)]:
    f = im.astype(np.float32)
    sat = (f.max(-1)-f.min(-1)).mean()
    print(nm, "mean", f.mean().round(1), "std per img", f.std(axis=(1,2,3)).mean().round(1), "sat", sat.round(1))
