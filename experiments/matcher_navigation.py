"""Does finding the goal by brute force navigate? Template matching in place of the PTZ encoder (kept as run).

    python experiments/matcher_navigation.py [threads=2] [min_zooms=0.5,0.25]

For each smallest zoom searched (0.5 is the protocol's; 0.25 also finds goals seen at a quarter of the
view's side), a ``ptzlab.matcher.TemplateMatcher`` with its no-overlap threshold calibrated on all-noise
training pairs (seed 0) answers (p, t, z) for Figure 4's 150 episodes (``navigation.make_episodes()``):

1. facing the goal from k = 5..1 forward steps short of it: the share of "no overlap" answers, and the
   mean z of the others next to the geometric z of a perfect encoder (``ptzlab.ptz_geometry``);
2. navigation success of ``PTZRule`` on its answers (``EncoderRulePolicy``), against the same rules on a
   perfect encoder's answers restricted to the same zoom range (``OraclePTZPolicy``);
3. (min zoom 0.5 only) the shipped ``2k_ptz_lstm_1`` policy's learnt head fed the matcher's answers
   instead of its all-noise encoder's.

Goal views in navigation are not crops: they are rendered from the goal pose, so near walls and the
floor change with the viewpoint. This asks how far an exact pixel search gets on them.

Run on 2026-12-15 (twelfth session, idle 2-core CPU, threads=2, 171 s and 111 s):

    min zoom   "no overlap" facing the goal, 5 / 4 / 3 / 2 / 1 steps short   rules    perfect encoder, rules
    0.5        0.91 / 0.87 / 0.86 / 0.83 / 0.68                             0.060    0.327
    0.25       0.83 / 0.79 / 0.79 / 0.73 / 0.65                             0.073    0.713

(mean z of the other answers 0.51 / 0.53 / 0.55 / 0.58 / 0.70 at min zoom 0.5, geometric 0.42 / 0.47 /
0.53 / 0.61 / 0.74.) 2k_ptz_lstm_1's head on the matcher: 0.140 [0.09, 0.20], against 0.33 [0.26, 0.41]
on its own all-noise encoder (Figure 4). The all-noise encoder answers "no overlap" for 0.55 / 0.38 /
0.23 / 0.10 / 0.02 of the same views (``experiments/far_goals.py``): a goal seen from another place is
no pixel copy of the current view, and the threshold that separates noise crops rejects it; the encoder,
trained on the same noise, still answers. Template matching is the better crop finder (99 IoU) and the
worse navigator.
"""
import sys
import time

import cv2
import numpy as np
import torch

from ptzlab import datasets
from ptzlab.matcher import TemplateMatcher
from ptzlab.navigation import FORWARD_STEPS, evaluate, make_episodes, render_poses
from ptzlab.policy import load_policy, views_to_input
from ptzlab.ptz_geometry import EncoderRulePolicy, OraclePTZPolicy
from ptzlab.table1 import NUM_IMAGES

kv = dict(a.split("=", 1) for a in sys.argv[1:])
threads = int(kv.get("threads", 2))
min_zooms = [float(v) for v in kv.get("min_zooms", "0.5,0.25").split(",")]
torch.set_num_threads(1)
cv2.setNumThreads(1)
C = 64
episodes = make_episodes()
rooms = np.array([e.room for e in episodes])
goals = np.array([e.goal for e in episodes])
starts = np.array([e.start for e in episodes])
goal_views = render_poses(rooms, goals, C)
perfect = OraclePTZPolicy(episodes)
noise = datasets.load("all_noise", NUM_IMAGES, 2 * C, seed=0, progress=False)


def summary(policy) -> str:
    s = evaluate(policy, episodes).summary()
    return f"{s['success']:.3f} [{s['ci95'][0]:.2f}, {s['ci95'][1]:.2f}]"


for min_zoom in min_zooms:
    t0 = time.perf_counter()
    matcher = TemplateMatcher(C, min_zoom=min_zoom, workers=threads)
    threshold = matcher.calibrate(noise, pairs=3000, seed=0)
    print(f"min zoom {min_zoom}: threshold {threshold:.5f} (calibrated on noise pairs)", flush=True)
    for k in range(FORWARD_STEPS):
        frac = k / FORWARD_STEPS
        pose = np.c_[starts[:, :2] * (1 - frac) + goals[:, :2] * frac, goals[:, 2]]
        x = torch.cat([views_to_input(render_poses(rooms, pose, C), C), views_to_input(goal_views, C)], 1)
        y = matcher(x).numpy()
        none = np.hypot(y[:, 0], y[:, 1]) * C < 5
        z = y[~none, 2].mean() if (~none).any() else float("nan")
        print(f"  {FORWARD_STEPS - k} steps short, facing it: 'no overlap' {none.mean():.2f}, z {z:.2f} "
              f"(geometric {perfect.ptz(pose)[:, 2].mean():.2f})", flush=True)
    print(f"  rules on the matcher: {summary(EncoderRulePolicy(matcher))}; on a perfect encoder with goals "
          f"z >= {min_zoom}: {summary(OraclePTZPolicy(episodes, min_zoom))}", flush=True)
    if min_zoom == 0.5:
        head = load_policy("assets/weights/policies/2k_ptz_lstm_1.pt", encoder=matcher)
        head.sampling, head.sampling_seed = True, 0
        print(f"  2k_ptz_lstm_1's head on the matcher: {summary(head)}", flush=True)
    print(f"  ({time.perf_counter() - t0:.0f} s)", flush=True)
