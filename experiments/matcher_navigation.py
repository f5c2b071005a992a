"""Does finding the goal by brute force navigate? Template matching in place of the PTZ encoder (docs/results.md,
"Exact matching does not navigate").

    python experiments/matcher_navigation.py [threads=2] [min_zooms=0.5,0.25] [out=DIR]

For each smallest zoom searched (0.5 is the protocol's; 0.25 also finds goals seen at a quarter of the
view's side), a ``ptzlab.ptz.matcher.TemplateMatcher`` with its no-overlap threshold calibrated on all-noise
training pairs (seed 0) answers (p, t, z) for Figure 4's 150 episodes (``navigation.make_episodes()``):

1. facing the goal from k = 5..1 forward steps short of it: the share of "no overlap" answers, and the
   mean z of the others next to the geometric z of a perfect encoder (``ptzlab.world.ptz_geometry``);
2. navigation success of ``PTZRule`` on its answers (``EncoderRulePolicy``), against the same rules on a
   perfect encoder's answers restricted to the same zoom range (``OraclePTZPolicy``);
3. (min zoom 0.5 only) the shipped ``2k_ptz_lstm_1`` policy's learnt head fed the matcher's answers
   instead of its all-noise encoder's.

Goal views in navigation are not crops: they are rendered from the goal pose, so near walls and the floor
change with the viewpoint. The matcher's threshold rejects most of them as "no overlap", so the better
crop finder is the worse navigator. About 2-3 minutes per zoom on two cores.
"""

import time

import cv2
import numpy as np
import torch
from _common import Run

from ptzlab import data as datasets
from ptzlab.navigation import (
    FORWARD_STEPS,
    EncoderRulePolicy,
    OraclePTZPolicy,
    evaluate,
    load_policy,
    make_episodes,
    render_poses,
)
from ptzlab.paper import NUM_IMAGES
from ptzlab.ptz import TemplateMatcher, views_to_input

run = Run(__file__)
kv = run.opts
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
    run.say(f"min zoom {min_zoom}: threshold {threshold:.5f} (calibrated on noise pairs)")
    for k in range(FORWARD_STEPS):
        frac = k / FORWARD_STEPS
        pose = np.c_[starts[:, :2] * (1 - frac) + goals[:, :2] * frac, goals[:, 2]]
        x = torch.cat(
            [views_to_input(render_poses(rooms, pose, C), C), views_to_input(goal_views, C)], 1
        )
        y = matcher(x).numpy()
        none = np.hypot(y[:, 0], y[:, 1]) * C < 5
        z = y[~none, 2].mean() if (~none).any() else float("nan")
        run.say(
            f"  {FORWARD_STEPS - k} steps short, facing it: 'no overlap' {none.mean():.2f}, z {z:.2f} "
            f"(geometric {perfect.ptz(pose)[:, 2].mean():.2f})"
        )
    run.say(
        f"  rules on the matcher: {summary(EncoderRulePolicy(matcher))}; on a perfect encoder with goals "
        f"z >= {min_zoom}: {summary(OraclePTZPolicy(episodes, min_zoom))}"
    )
    if min_zoom == 0.5:
        head = load_policy("assets/weights/policies/2k_ptz_lstm_1.pt", encoder=matcher)
        head.set_action_selection("sample", 0)
        run.say(f"  2k_ptz_lstm_1's head on the matcher: {summary(head)}")
    run.say(f"  ({time.perf_counter() - t0:.0f} s)")
