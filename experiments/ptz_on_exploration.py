"""What a PTZ policy gets to see: encoder outputs on consecutive exploration frames, and the L = 1 policy's
action probabilities for a few hand-set (p, t, z) inputs (docs/results.md, "Where PTZ 2k L = 1 loses the rest").

    python experiments/ptz_on_exploration.py ENCODER.pt [...] [policy=assets/weights/policies/2k_ptz_lstm_1.pt] [out=DIR]

Needs D_2k (``python -m ptzlab collect --dataset 2k``). For each encoder: mean +/- std of p, t, z over the
D_2k validation transitions grouped by the action taken (forward / left / right; collisions apart), and the
share answered "no overlap". Then the softmax of the L = 1 policy (order stop, forward, left, right) for
each probe input. An ideal encoder answers p = t = 0.5, z < 1 for a forward step and, for a 20 degree
turn, p = 0.5 -/+ tan(20)/2 = 0.32 / 0.68, z = 1. Under a minute.
"""

import numpy as np
import torch
from _common import Run

from ptzlab.navigation import load_policy
from ptzlab.ptz import load_encoder, views_to_input
from ptzlab.world import load_exploration

run = Run(__file__)
torch.set_num_threads(1)
split = load_exploration("2k")["val"]
frames, actions, collided = (np.asarray(split[k]) for k in ("frames", "actions", "collided"))
current = frames[:, :-1].reshape(-1, *frames.shape[2:])
following = frames[:, 1:].reshape(-1, *frames.shape[2:])
actions, collided = actions.reshape(-1), collided.reshape(-1)
for path in run.args:
    encoder = load_encoder(path)
    with torch.no_grad():
        x = torch.cat([views_to_input(current, 64), views_to_input(following, 64)], 1)
        y = torch.cat([encoder(x[i : i + 512]) for i in range(0, len(x), 512)]).numpy()
    run.say(path)
    for action, name in [(1, "forward"), (2, "left"), (3, "right")]:
        m = (actions == action) & ~collided
        nonoverlap = (np.hypot(y[m, 0], y[m, 1]) * 64 < 5).mean()
        run.say(
            f"  {name:8s} n={m.sum():4d}  p {y[m, 0].mean():.2f} ± {y[m, 0].std():.2f}  t {y[m, 1].mean():.2f}"
            f"  z {y[m, 2].mean():.2f} ± {y[m, 2].std():.2f}  'no overlap' {nonoverlap:.2f}"
        )
policy = load_policy(run.get("policy", "assets/weights/policies/2k_ptz_lstm_1.pt")).eval()
run.say("policy softmax (stop, forward, left, right), previous action none:")
for ptz in [
    (0, 0, 0),
    (0.5, 0.5, 1.0),
    (0.5, 0.5, 0.9),
    (0.5, 0.5, 0.6),
    (0.3, 0.5, 1.0),
    (0.7, 0.5, 1.0),
]:
    with torch.no_grad():
        logits, _ = policy.core(
            torch.tensor(ptz, dtype=torch.float32).view(1, 1, 3), torch.tensor([[-1]])
        )
    probs = torch.softmax(logits[0, 0], -1).tolist()
    run.say(f"  (p, t, z) = {ptz}: " + " ".join(f"{v:.2f}" for v in probs))
