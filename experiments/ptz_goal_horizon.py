"""A feed-forward PTZ policy trained with goals up to H steps ahead, not only the next frame (docs/results.md,
"Where PTZ 2k L = 1 loses the rest").

    python experiments/ptz_goal_horizon.py [ROW] [H ...] [split=val|test] [threads=2] [out=DIR]    (default all_noise, H = 1 3 5 10)

The L = 1 policy of Figure 4 only ever sees (frame t, frame t+1) pairs, which always overlap, so it never
learns what to do when the goal is out of sight (``experiments/ptz_on_exploration.py``). Here the policy
stays stateless, as Figure 4's L = 1 (one step from a zero LSTM state, previous action "none"). Each
training sample is one (frame t, goal frame t+d) pair with d ~ U{1..H} and target the action exploration
took at t, so far goals and no-overlap pairs appear in training; H = 1 is Figure 4's 2k_ptz_lstm_1 data.
Training: the class-balanced cross-entropy and Adam lr 1e-3 of ``ptzlab.navigation.policy``, batch 64, 40 epochs
of 49 samples per training episode, the last epoch kept. Evaluation: softmax sampling as ``python -m ptzlab
fig4``, on the training-room validation episodes that choose fig4's action selection (``split=val``, the
default: the split to choose H on) or on the 150 test episodes (``split=test``). On the validation
episodes success falls as H grows (0.48 at H = 1, 0.35 at 3, 0.28 at 5 and 10): far goals in training do
not help. About a minute per H.
"""

import time

import numpy as np
import torch
import torch.nn.functional as F
from _common import Run

from ptzlab import navigation
from ptzlab.navigation import PTZPolicy, balanced_class_weights, precompute_ptz_features
from ptzlab.paper.fig4 import Fig4Budget, encoder_path, validation_rooms
from ptzlab.ptz import CLASSROOM, load_encoder
from ptzlab.world import NO_ACTION, load_exploration

run = Run(__file__)
torch.set_num_threads(run.get("threads", 2, int))
row = run.args[0] if run.args else "all_noise"
horizons = [int(h) for h in run.args[1:]] or [1, 3, 5, 10]
b = Fig4Budget.for_preset(CLASSROOM)
train = load_exploration("2k")["train"]
encoder = load_encoder(encoder_path(row))
feats = precompute_ptz_features(encoder, train["frames"], max(horizons))  # (E, T, H, 3)
actions = torch.from_numpy(np.asarray(train["actions"]).astype(np.int64))  # (E, T-1)
E, T = feats.shape[:2]
weights = balanced_class_weights(actions)
split = run.get("split", "val")
if split not in ("val", "test"):
    raise SystemExit(f"split must be val or test, got {split!r}")
episodes = (
    navigation.make_episodes(per_room=b.episodes_per_room, seed=0)
    if split == "test"
    else navigation.make_episodes(
        rooms=validation_rooms(), per_room=b.val_episodes_per_room, seed=0
    )
)
for h in horizons:
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    policy = PTZPolicy(encoder, encoder_name=row, stateless=True)
    opt = torch.optim.Adam(
        [p for n, p in policy.named_parameters() if not n.startswith("encoder")], lr=1e-3
    )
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
    policy.set_action_selection("sample", seed=0)
    s = navigation.evaluate(policy, episodes, image_size=policy.crop_size).summary()
    run.say(
        f"{row} {split} H={h:2d}: success {s['success']:.3f} [{s['ci95'][0]:.2f}, {s['ci95'][1]:.2f}] SPL {s['spl']:.3f}"
        f" steps {s['mean_steps']:.1f} ({time.perf_counter() - t0:.0f} s, {len(episodes)} episodes)"
    )
