"""Training throughput of the Table 1 recipe with an 8,000- and a 32,000-image all-noise pool, in one
process (2 threads, 60 s per run, both pools twice, alternating; outside the package).

    python experiments/image_pool_speed.py

Run on 2026-12-15 (sixth session, idle 2-core machine, right after the 32,000-image retrain), samples/s:

    pass 0:  8,000 images 1,556   32,000 images 1,391
    pass 1:  8,000 images 1,387   32,000 images 1,479

The spread between passes is as large as the spread between pools: the pool size does not set the speed.
"""
import torch

import ptzlab.train as T
from ptzlab import datasets
from ptzlab.table1 import RECIPE

torch.set_num_threads(2)
val = datasets.load("all_noise", 500, 128, seed=10000, progress=False)
pools = {n: datasets.load("all_noise", n, 128, seed=0, progress=False) for n in (8000, 32000)}
for rep in range(2):
    for n, images in pools.items():
        r = T.train_ptz(images, val, max_seconds=60, progress=False, **RECIPE)
        print(f"pass {rep}: {n:,} images {r.steps} steps, {r.samples_per_second:,.0f} samples/s", flush=True)
