"""Figure 4's PTZ 2k L = 1 policy with a perfect encoder: can 2k transitions teach the LSTM head to navigate
when (p, t, z) is exact? (docs/results.md, "Where PTZ 2k L = 1 loses the rest")

    python experiments/ptz_perfect_encoder_policy.py [SEED ...] [threads=1] [out=DIR]    (default seeds 0 1 2)

The D_2k exploration data stores every frame's pose, so ``ptzlab.world.ptz_geometry.exploration_ptz`` gives the
exact (p, t, z) of each (frame t, frame t+1) training pair. The head (``PTZPolicy``: LSTM(512) -> 4 logits,
stateless, class-balanced cross-entropy, fig4's classroom budget: 40 epochs, batch 64) trains on those
answers instead of an encoder's, and is evaluated on the 150 Figure 4 episodes with the same exact answers
(``OraclePTZPolicy(head=...)``, softmax sampling as fig4). Two perfect encoders: any goal size
(min_zoom 0) and the protocol's range (goals under z = 0.5 read as "no overlap"). Consecutive frames always
overlap, so the head never sees a "no overlap" answer in training and what it does for one is chance: with
goals of any size (seeds 0 and 1) it turns left and navigates at 0.99; within the protocol's range (seed 0,
``fig4.json`` losses row d) it walks forward and finds only the goals in view from the start (0.20). A few
minutes per seed.
"""

import numpy as np
import torch
from _common import Run, ptz_head_config

from ptzlab.navigation import OraclePTZPolicy, PTZPolicy, evaluate, make_episodes, train_policy
from ptzlab.paper.fig4 import encoder_path
from ptzlab.ptz import load_encoder
from ptzlab.world import exploration_ptz, load_exploration

run = Run(__file__)
torch.set_num_threads(run.get("threads", 1, int))
seeds = [int(s) for s in run.args] or [0, 1, 2]
data = load_exploration("2k")
episodes = make_episodes()
encoder = load_encoder(
    encoder_path("all_noise")
)  # only gives the policy its crop size; never called


for min_zoom in (0.0, 0.5):
    feats = {s: exploration_ptz(data[s], 1, min_zoom) for s in ("train", "val")}
    unseen = float((feats["train"][:, :-1, 0, 2] == 0).float().mean())
    scores = []
    for seed in seeds:
        torch.manual_seed(seed)
        policy = PTZPolicy(encoder, encoder_name="perfect", stateless=True)
        info = train_policy(
            policy, data, ptz_head_config(1, seed), progress=False, ptz_features=feats
        )
        result = evaluate(
            OraclePTZPolicy(episodes, min_zoom, head=policy, seed=seed), episodes
        ).summary()
        scores.append(result["success"])
        run.say(
            f"min_zoom {min_zoom}, seed {seed}: val acc {info['history'][info['best_epoch'] - 1]['val_acc']:.3f}, "
            f"success {result['success']:.3f} [{result['ci95'][0]:.2f}, {result['ci95'][1]:.2f}]"
        )
    run.say(
        f"min_zoom {min_zoom}: 'no overlap' in {unseen:.1%} of the training pairs; mean success "
        f"{np.mean(scores):.3f} over seeds {seeds}"
    )
