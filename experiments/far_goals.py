"""Far goals: how PTZ encoders answer when the goal is further than the protocol's zoom range covers.

    python experiments/far_goals.py all_noise perlin all_noise_wide_zoom [PATH.pt ...]

For each Table-1 encoder ``assets/weights/ptz_<row>.pt`` (or encoder file PATH.pt):

1. Overlap-IoU on held-out room views (``rooms_test``) and on held-out all-noise images (seed 20000, as
   Table 1's in-domain column), overlap pairs only, with in-view zooms ``z ~ U(0.5, 1)`` (the protocol)
   and ``z ~ U(0.25, 1)``;
2. on the 150 Figure-4 episodes, facing the goal from k = 0..4 forward steps short of it (k = 0 is the
   start, 1.5 m away): the share of "no overlap" answers and the mean z, next to the geometric z of
   ``ptzlab.ptz_geometry``;
3. the navigation success of ``PTZRule`` driven by the encoder (``EncoderRulePolicy``), and of the
   shipped ``2k_ptz_lstm_1[_<row>]`` policy's head fed the geometric answer (a perfect encoder's). For a
   PATH.pt, which has no shipped policy, a head is trained on D_2k as fig4 does (classroom budget, seed 0)
   and its navigation success with the encoder is printed too.

Then, with no encoder: ``PTZRule`` on a perfect encoder's answers, goals of any size or only z >= 0.5,
walking forward with probability q (0 / 0.2 / 0.35 / 0.5) instead of turning when the goal is unseen: the
best a feed-forward PTZ policy can do under the protocol's zoom range.

Needs the shipped encoders and policies; rooms_test views are rendered on first use.

Run on 2026-12-14 (2-core CPU, 2 threads), 150 episodes:
all_noise: rooms IoU 0.743 (z >= 0.5) / 0.658 (z >= 0.25), noise 0.846 / 0.763; 'no overlap'
0.45 / 0.30 / 0.20 / 0.12 / 0.04 at 5 / 4 / 3 / 2 / 1 steps short; rules 0.073; head on a perfect encoder 0.373.
perlin: rooms 0.619 / 0.531, noise 0.642 / 0.556; 0.01 / 0.01 / 0.00 / 0.00 / 0.00; rules 0.153; head 0.720.
all_noise_wide_zoom: rooms 0.699 / 0.623, noise 0.824 / 0.769; 0.51 / 0.41 / 0.28 / 0.16 / 0.05; rules 0.053;
head 0.453. (55 minutes on z >= 0.25 barely taught the small zooms: 0.769 against 0.763 in-domain.)
Perfect encoder, rules: any zoom q = 0 0.960, 0.2 0.833, 0.35 0.727, 0.5 0.647; z >= 0.5 q = 0 0.327,
0.2 0.453, 0.35 0.467, 0.5 0.460.

Run again on 2026-12-15 (same machine, 2 threads) for the fourth session's all-noise encoder (bf16, 59,329
steps) and its retrained 2k_ptz_lstm_1, ``python experiments/far_goals.py all_noise``:
all_noise: rooms 0.767 / 0.683, noise 0.879 / 0.799; 'no overlap' 0.68 / 0.48 / 0.40 / 0.21 / 0.04
(z 0.63 / 0.64 / 0.66 / 0.74 / 0.82 against geometric 0.42 / 0.47 / 0.53 / 0.61 / 0.74); rules 0.033;
head on a perfect encoder 0.407. The perfect-encoder lines printed as before.

And on 2026-12-15 for the fifth session's all-noise encoder (79,213 steps) and its retrained head:
all_noise: rooms 0.777 / 0.693, noise 0.893 / 0.811; 'no overlap' 0.59 / 0.47 / 0.33 / 0.16 / 0.03
(z 0.67 / 0.67 / 0.73 / 0.73 / 0.83); rules 0.067; head on a perfect encoder 0.427. Perfect-encoder
lines as before.

And on 2026-12-15 (sixth session) for the retrained all_noise_wide_zoom encoder (77,062 bf16 steps, as
many as the protocol encoder above) and its retrained head, ``python experiments/far_goals.py
all_noise_wide_zoom``: rooms 0.752 / 0.678, noise 0.885 / 0.841 (the small zooms learned: 0.841 against
the protocol encoder's 0.811); 'no overlap' 0.51 / 0.41 / 0.31 / 0.16 / 0.03 (z 0.48 / 0.56 / 0.64 /
0.70 / 0.81 against geometric 0.42 / 0.47 / 0.53 / 0.61 / 0.74); rules 0.047; head on a perfect encoder
0.393. Perfect-encoder lines as before.

And on 2026-12-15 (seventh session) for the all-noise encoder without the stem's max-pool (41,326 steps)
and its retrained head, ``python experiments/far_goals.py all_noise`` (84 s, beside a training job):
rooms 0.799 / 0.697, noise 0.902 / 0.800; 'no overlap' 0.55 / 0.38 / 0.23 / 0.10 / 0.02 (z 0.55 / 0.62 /
0.65 / 0.72 / 0.80 against geometric 0.42 / 0.47 / 0.53 / 0.61 / 0.74); rules 0.053; head on a perfect
encoder 0.440. Perfect-encoder lines as before.

And (seventh session) for a candidate all_noise_wide_zoom without the stem pool (38,561 steps; not
shipped, see assets/weights/README.md), ``python experiments/far_goals.py /tmp/cand_wz/w/ptz_all_noise_wide_zoom.pt``:
rooms 0.763 / 0.685, noise 0.889 / 0.854; 'no overlap' 0.40 / 0.30 / 0.22 / 0.07 / 0.01 (z 0.69 / 0.71 /
0.73 / 0.79 / 0.84); a newly trained L = 1 policy on it 0.267.
"""
import sys

import numpy as np
import torch

from ptzlab import datasets
from ptzlab.metrics import evaluate_encoder
from ptzlab.models import load_encoder
from ptzlab.navigation import FORWARD_STEPS, evaluate, make_episodes, render_poses
from ptzlab.fig4 import Fig4Budget, PolicySpec, _train_config
from ptzlab.policy import PTZPolicy, load_policy, precompute_ptz_features, train_policy, views_to_input
from ptzlab.world.explore import load_exploration
from ptzlab.ptz_geometry import EncoderRulePolicy, OraclePTZPolicy, PTZRule

torch.set_num_threads(2)
episodes = make_episodes()
rooms = np.array([e.room for e in episodes])
goals = np.array([e.goal for e in episodes])
starts = np.array([e.start for e in episodes])
goal_views = render_poses(rooms, goals, 64)
perfect = OraclePTZPolicy(episodes)
test_sets = {"rooms": datasets.load("rooms_test", 500, 128, seed=0, progress=False),
             "noise": datasets.load("all_noise", 500, 128, seed=20_000, progress=False)}
for row in sys.argv[1:]:
    encoder = load_encoder(row if row.endswith(".pt") else f"assets/weights/ptz_{row}.pt")
    for name, images in test_sets.items():
        iou = {mz: evaluate_encoder(encoder, images, passes=2, overlap_prob=1.0, min_zoom=mz)["overlap_iou"][0]
               for mz in (0.5, 0.25)}
        print(f"{row}: {name} overlap-IoU, z in [0.5, 1] {iou[0.5]:.3f}, z in [0.25, 1] {iou[0.25]:.3f}")
    for k in range(FORWARD_STEPS):
        frac = k / FORWARD_STEPS
        pose = np.c_[starts[:, :2] * (1 - frac) + goals[:, :2] * frac, goals[:, 2]]
        with torch.no_grad():
            x = torch.cat([views_to_input(render_poses(rooms, pose, 64), 64), views_to_input(goal_views, 64)], 1)
            y = encoder(x).numpy()
        none = np.hypot(y[:, 0], y[:, 1]) * 64 < 5
        print(f"  {FORWARD_STEPS - k} steps short, facing it: 'no overlap' {none.mean():.2f}, "
              f"z {y[~none, 2].mean():.2f} (geometric {perfect.ptz(pose)[:, 2].mean():.2f})")
    rule = evaluate(EncoderRulePolicy(encoder), episodes).summary()["success"]
    name = "2k_ptz_lstm_1" if row == "all_noise" else f"2k_ptz_lstm_1_{row}"
    if row.endswith(".pt"):  # no shipped policy: train the L = 1 head as fig4 does
        data, name = load_exploration("2k"), "the newly trained L = 1 policy"
        feats = {s: precompute_ptz_features(encoder, data[s]["frames"], 1) for s in ("train", "val")}
        torch.manual_seed(0)
        head = PTZPolicy(encoder, stateless=True)
        spec = PolicySpec("2k_ptz_lstm_1", "x", "2k", 1, "a")
        train_policy(head, data, _train_config(spec, Fig4Budget.for_preset("classroom"), data, 0), progress=False,
                     ptz_features=feats)
        head.sampling, head.sampling_seed = True, 0
        print(f"  navigation: {name} on this encoder {evaluate(head, episodes).summary()['success']:.3f}")
    else:
        head = load_policy(f"assets/weights/policies/{name}.pt")
    on_perfect = evaluate(OraclePTZPolicy(episodes, head=head), episodes).summary()["success"]
    print(f"  navigation: rules on this encoder {rule:.3f}; {name}'s head on a perfect encoder {on_perfect:.3f}")

for min_zoom in (0.0, 0.5):
    for q in (0.0, 0.2, 0.35, 0.5):
        rule = PTZRule(search_forward=q)
        success = evaluate(OraclePTZPolicy(episodes, min_zoom, rule=rule), episodes).summary()["success"]
        print(f"perfect encoder, goals with z >= {min_zoom}, rules walking on unseen goals w.p. {q}: {success:.3f}")
