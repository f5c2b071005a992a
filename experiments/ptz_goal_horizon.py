"""Beyond the paper: a feed-forward PTZ policy trained with goals up to H steps ahead (not only the next frame).

    python experiments/ptz_goal_horizon.py [encoder row, default all_noise] [H ...]   (default H = 1 3 5 10)

The L = 1 policy of Figure 4 only ever sees (frame t, frame t+1) pairs, which always overlap, so it never
learns what to do when the goal is out of sight (experiments/ptz_on_exploration.py). Here the policy stays
stateless, as Figure 4's L = 1 (one step from a zero LSTM state, previous action "none"). Each training
sample is one (frame t, goal frame t+d) pair with d ~ U{1..H} and target the action exploration took at t.
Far goals and no-overlap pairs therefore appear in training. H = 1 is Figure 4's 2k_ptz_lstm_1 data.
Training: the class-balanced cross-entropy and Adam lr 1e-3 of ``ptzlab.policy``, batch 64, 40 epochs
of 49 samples per training episode, the last epoch kept (no validation pick). Evaluation: the same
D_2k data, seeded test episodes and softmax sampling as `python -m ptzlab fig4`. Nothing is written to
assets.

Run on 2026-12-14 (idle 2-core CPU, 2 threads; shipped all-noise encoder), success [95 % CI] over 150 episodes:
H = 1 0.253 [0.19, 0.33], H = 3 0.300 [0.23, 0.38], H = 5 0.247 [0.18, 0.32], H = 10 0.207 [0.15, 0.28].
Far goals in training do not help: the intervals overlap, and H = 1 matches fig4's 0.26.
"""
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

from ptzlab import navigation
from ptzlab.fig4 import Fig4Budget, encoder_path
from ptzlab.models import load_encoder
from ptzlab.policy import NO_ACTION, PTZPolicy, balanced_class_weights, precompute_ptz_features
from ptzlab.world.explore import load_exploration

torch.set_num_threads(2)
row = sys.argv[1] if len(sys.argv) > 1 else "all_noise"
horizons = [int(h) for h in sys.argv[2:]] or [1, 3, 5, 10]
b = Fig4Budget.for_preset("classroom")
train = load_exploration("2k")["train"]
encoder = load_encoder(encoder_path(row))
feats = precompute_ptz_features(encoder, train["frames"], max(horizons))  # (E, T, H, 3)
actions = torch.from_numpy(np.asarray(train["actions"]).astype(np.int64))  # (E, T-1)
E, T = feats.shape[:2]
weights = balanced_class_weights(actions)
episodes = navigation.make_episodes(per_room=b.episodes_per_room, seed=0)
for h in horizons:
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    policy = PTZPolicy(encoder, encoder_name=row, stateless=True)
    opt = torch.optim.Adam([p for n, p in policy.named_parameters() if not n.startswith("encoder")], lr=1e-3)
    t0 = time.perf_counter()
    policy.train()
    for _ in range(b.ptz_epochs * (E * (T - 1)) // b.ptz_batch):
        d = rng.integers(1, h + 1, size=b.ptz_batch)
        t = (rng.random(b.ptz_batch) * (T - d)).astype(np.int64)  # goal t + d <= T - 1
        e = rng.integers(0, E, size=b.ptz_batch)
        x = feats[e, t, d - 1][:, None]
        logits, _ = policy.core(x, torch.full((b.ptz_batch, 1), NO_ACTION))
        loss = F.cross_entropy(logits[:, 0], actions[e, t], weight=weights)
        opt.zero_grad()
        loss.backward()
        opt.step()
    policy.eval()
    policy.sampling, policy.sampling_seed = True, 0
    s = navigation.evaluate(policy, episodes, image_size=policy.crop_size).summary()
    print(f"{row} H={h:2d}: success {s['success']:.3f} [{s['ci95'][0]:.2f}, {s['ci95'][1]:.2f}] SPL {s['spl']:.3f}"
          f" steps {s['mean_steps']:.1f} ({time.perf_counter() - t0:.0f} s, {len(episodes)} episodes)", flush=True)
