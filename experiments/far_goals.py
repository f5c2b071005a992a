"""Far goals: how PTZ encoders answer when the goal is further than the protocol's zoom range covers.

    python experiments/far_goals.py ROW|PATH.pt [...] [threads=2] [out=DIR]    # e.g. all_noise perlin all_noise_wide_zoom

For each Table 1 encoder ``assets/weights/ptz_<ROW>.pt`` (or encoder file PATH.pt):

1. Overlap-IoU on held-out room views (``rooms_test``) and on held-out all-noise images (seed 20000, as
   Table 1's in-domain column), overlap pairs only, with in-view zooms ``z ~ U(0.5, 1)`` (the protocol)
   and ``z ~ U(0.25, 1)``;
2. on the 150 Figure 4 episodes, facing the goal from k = 0..4 forward steps short of it (k = 0 is the
   start, 1.5 m away): the share of "no overlap" answers and the mean z, next to the geometric z of
   ``ptzlab.world.ptz_geometry``;
3. the navigation success of ``PTZRule`` driven by the encoder (``EncoderRulePolicy``), and of the
   shipped ``2k_ptz_lstm_1[_<ROW>]`` policy's head fed the geometric answer (a perfect encoder's). For a
   PATH.pt, which has no shipped policy, a head is trained on D_2k as fig4 does (classroom budget, seed 0)
   and its navigation success with the encoder is printed too.

Then, with no encoder: ``PTZRule`` on a perfect encoder's answers, goals of any size or only z >= 0.5,
walking forward with probability q (0 / 0.2 / 0.35 / 0.5) instead of turning when the goal is unseen
(docs/results.md, "Where PTZ 2k L = 1 loses the rest": under the task rule 0.99 falls to 0.57 as q grows,
within the protocol's zoom or not). Needs the shipped encoders and policies and D_2k; about 1-2 minutes
per encoder.
"""

import numpy as np
import torch
from _common import Run, ptz_head_config

from ptzlab import data as datasets
from ptzlab.navigation import (
    FORWARD_STEPS,
    EncoderRulePolicy,
    OraclePTZPolicy,
    PTZPolicy,
    PTZRule,
    evaluate,
    load_policy,
    make_episodes,
    precompute_ptz_features,
    render_poses,
    train_policy,
)
from ptzlab.ptz import evaluate_encoder, load_encoder, views_to_input
from ptzlab.world import load_exploration

run = Run(__file__)
torch.set_num_threads(run.get("threads", 2, int))
episodes = make_episodes()
rooms = np.array([e.room for e in episodes])
goals = np.array([e.goal for e in episodes])
starts = np.array([e.start for e in episodes])
goal_views = render_poses(rooms, goals, 64)
perfect = OraclePTZPolicy(episodes)
test_sets = {
    "rooms": datasets.load("rooms_test", 500, 128, seed=0, progress=False),
    "noise": datasets.load("all_noise", 500, 128, seed=20_000, progress=False),
}
for row in run.args:
    encoder = load_encoder(row if row.endswith(".pt") else f"assets/weights/ptz_{row}.pt")
    for name, images in test_sets.items():
        iou = {
            mz: evaluate_encoder(encoder, images, passes=2, overlap_prob=1.0, min_zoom=mz)[
                "overlap_iou"
            ][0]
            for mz in (0.5, 0.25)
        }
        run.say(
            f"{row}: {name} overlap-IoU, z in [0.5, 1] {iou[0.5]:.3f}, z in [0.25, 1] {iou[0.25]:.3f}"
        )
    for k in range(FORWARD_STEPS):
        frac = k / FORWARD_STEPS
        pose = np.c_[starts[:, :2] * (1 - frac) + goals[:, :2] * frac, goals[:, 2]]
        with torch.no_grad():
            x = torch.cat(
                [views_to_input(render_poses(rooms, pose, 64), 64), views_to_input(goal_views, 64)],
                1,
            )
            y = encoder(x).numpy()
        none = np.hypot(y[:, 0], y[:, 1]) * 64 < 5
        run.say(
            f"  {FORWARD_STEPS - k} steps short, facing it: 'no overlap' {none.mean():.2f}, "
            f"z {y[~none, 2].mean():.2f} (geometric {perfect.ptz(pose)[:, 2].mean():.2f})"
        )
    rule = evaluate(EncoderRulePolicy(encoder), episodes).summary()["success"]
    name = "2k_ptz_lstm_1" if row == "all_noise" else f"2k_ptz_lstm_1_{row}"
    if row.endswith(".pt"):  # no shipped policy: train the L = 1 head as fig4 does
        data, name = load_exploration("2k"), "the newly trained L = 1 policy"
        feats = {
            s: precompute_ptz_features(encoder, data[s]["frames"], 1) for s in ("train", "val")
        }
        torch.manual_seed(0)
        head = PTZPolicy(encoder, stateless=True)
        train_policy(head, data, ptz_head_config(1, 0), progress=False, ptz_features=feats)
        head.set_action_selection("sample", 0)
        run.say(
            f"  navigation: {name} on this encoder {evaluate(head, episodes).summary()['success']:.3f}"
        )
    else:
        head = load_policy(f"assets/weights/policies/{name}.pt")
    on_perfect = evaluate(OraclePTZPolicy(episodes, head=head), episodes).summary()["success"]
    run.say(
        f"  navigation: rules on this encoder {rule:.3f}; {name}'s head on a perfect encoder {on_perfect:.3f}"
    )

for min_zoom in (0.0, 0.5):
    for q in (0.0, 0.2, 0.35, 0.5):
        rule = PTZRule(search_forward=q)
        success = evaluate(OraclePTZPolicy(episodes, min_zoom, rule=rule), episodes).summary()[
            "success"
        ]
        run.say(
            f"perfect encoder, goals with z >= {min_zoom}, rules walking on unseen goals w.p. {q}: {success:.3f}"
        )
