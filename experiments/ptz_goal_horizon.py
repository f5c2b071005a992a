"""Beyond the paper: a feed-forward PTZ policy trained with goals up to H steps ahead (not only the next frame).

    python experiments/ptz_goal_horizon.py [encoder row, default all_noise] [H ...]   (default H = 1 5 15)

The L = 1 policy of Figure 4 only ever sees (frame t, frame t+1) pairs, which always overlap, so it never
learns what to do when the goal is out of sight (experiments/ptz_on_exploration.py). Here the policy stays
stateless (an MLP over (p, t, z) + previous action, like Figure 4's L = 1), but its training
sub-trajectories have lengths 1..H: every step's goal is the sub-trajectory's last frame, so far goals and
no-overlap pairs appear in training. H = 1 is exactly Figure 4's 2k_ptz_lstm_1 recipe. The same D_2k data,
budget, seeded test episodes and softmax sampling as `python -m ptzlab fig4`; nothing is written to assets.
"""
import sys
import time

import torch

from ptzlab import navigation
from ptzlab.fig4 import Fig4Budget, encoder_path
from ptzlab.models import load_encoder
from ptzlab.policy import PolicyTrainConfig, PTZPolicy, precompute_ptz_features, train_policy
from ptzlab.world.explore import load_exploration

torch.set_num_threads(2)
row = sys.argv[1] if len(sys.argv) > 1 else "all_noise"
horizons = [int(h) for h in sys.argv[2:]] or [1, 5, 15]
b = Fig4Budget.for_preset("classroom")
data = load_exploration("2k")
encoder = load_encoder(encoder_path(row))
feats = {s: precompute_ptz_features(encoder, data[s]["frames"], max(horizons)) for s in ("train", "val")}
episodes = navigation.make_episodes(per_room=b.episodes_per_room, seed=0)
for h in horizons:
    torch.manual_seed(0)
    policy = PTZPolicy(encoder, encoder_name=row, stateless=True)
    cfg = PolicyTrainConfig(max_len=h, epochs=b.ptz_epochs, batch_size=b.ptz_batch, val_samples=b.val_samples, seed=0)
    t0 = time.perf_counter()
    train_policy(policy, data, cfg, progress=False, ptz_features=feats)
    policy.eval()
    policy.sampling, policy.sampling_seed = True, 0
    s = navigation.evaluate(policy, episodes, image_size=policy.crop_size).summary()
    print(f"{row} H={h:2d}: success {s['success']:.3f} [{s['ci95'][0]:.2f}, {s['ci95'][1]:.2f}] SPL {s['spl']:.3f}"
          f" steps {s['mean_steps']:.1f} ({time.perf_counter() - t0:.0f} s, {len(episodes)} episodes)", flush=True)
