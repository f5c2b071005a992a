"""Figure 4's PTZ 2k L = 1 policy with a perfect encoder: can 2k transitions teach the LSTM head to navigate
when (p, t, z) is exact?

    python experiments/ptz_perfect_encoder_policy.py [seed ...]   (default seeds 0 1 2)

The D_2k exploration data stores every frame's pose, so ``ptzlab.ptz_geometry.exploration_ptz`` gives the
exact (p, t, z) of each (frame t, frame t+1) training pair. The head (``PTZPolicy``: LSTM(512) -> 4 logits,
stateless, class-balanced cross-entropy, fig4's classroom budget: 40 epochs, batch 64) trains on those
answers instead of an encoder's, and is evaluated on the 150 Figure-4 episodes with the same exact answers
(``OraclePTZPolicy(head=...)``, softmax sampling as fig4). Two perfect encoders: any goal size
(min_zoom 0) and the protocol's range (goals under z = 0.5 read as "no overlap").

Run on 2026-12-14 (2-core CPU, one thread beside another training job), success [95 % CI] over 150 episodes:
any zoom: seed 0 0.760 [0.69, 0.82], seed 1 0.833 [0.77, 0.88], seed 2 0.787 [0.71, 0.84]; mean 0.793
(validation accuracy 1.000; no training pair is "no overlap").
protocol zoom (z >= 0.5): seed 0 0.167, seed 1 0.240, seed 2 0.220; mean 0.209 (validation accuracy 1.000;
0.5 % of training pairs "no overlap").
"""
import sys

import numpy as np
import torch

from ptzlab.fig4 import Fig4Budget, PolicySpec, _train_config, encoder_path
from ptzlab.models import load_encoder
from ptzlab.navigation import evaluate, make_episodes
from ptzlab.policy import PTZPolicy, train_policy
from ptzlab.ptz_geometry import OraclePTZPolicy, exploration_ptz
from ptzlab.world.explore import load_exploration

torch.set_num_threads(1)
seeds = [int(s) for s in sys.argv[1:]] or [0, 1, 2]
data = load_exploration("2k")
episodes = make_episodes()
budget = Fig4Budget.for_preset("classroom")
spec = PolicySpec("2k_ptz_lstm_1", "all_noise", "2k", 1, "a")
encoder = load_encoder(encoder_path("all_noise"))  # only gives the policy its crop size; never called


for min_zoom in (0.0, 0.5):
    feats = {s: exploration_ptz(data[s], 1, min_zoom) for s in ("train", "val")}
    unseen = float((feats["train"][:, :-1, 0, 2] == 0).float().mean())
    scores = []
    for seed in seeds:
        torch.manual_seed(seed)
        policy = PTZPolicy(encoder, encoder_name="perfect", stateless=True)
        info = train_policy(policy, data, _train_config(spec, budget, data, seed), progress=False,
                            ptz_features=feats)
        result = evaluate(OraclePTZPolicy(episodes, min_zoom, head=policy, seed=seed), episodes).summary()
        scores.append(result["success"])
        print(f"min_zoom {min_zoom}, seed {seed}: val acc {info['history'][info['best_epoch'] - 1]['val_acc']:.3f}, "
              f"success {result['success']:.3f} [{result['ci95'][0]:.2f}, {result['ci95'][1]:.2f}]", flush=True)
    print(f"min_zoom {min_zoom}: 'no overlap' in {unseen:.1%} of the training pairs; mean success "
          f"{np.mean(scores):.3f} over seeds {seeds}", flush=True)
