"""Where do Figure 4's end-to-end policies lose their success: in the rooms they were trained in, or in new
rooms? (docs/results.md, "End-to-end rows trained until validation success stops rising")

    python experiments/e2e_room_gap.py [policies=assets/weights/policies] [names=30k_lstm_5,...] [threads=1] [out=DIR]

Rolls each policy out (its recorded action selection) on fresh episodes in the ten training rooms (seed 1,
30 per room: not the validation episodes, which are seed 0 in two of these rooms) and on Figure 4's 150
test episodes (seed 0, five test rooms), and prints both successes with their 95 % intervals, the gap
between them, and the share of the test-room actions that turn left (a policy that learnt to spin turns
left at nearly every step). About a minute per policy on one thread.
"""

import numpy as np
import torch
from _common import Run

from ptzlab import load_policy
from ptzlab.navigation import episodes as navigation
from ptzlab.paper.fig4.long import LONG_FAMILIES
from ptzlab.world.actions import TURN_LEFT
from ptzlab.world.rooms import rooms_of_split

run = Run(__file__)
torch.set_num_threads(run.get("threads", 1, int))
folder = run.get("policies", "assets/weights/policies")
default = [  # each family with *_long rows: the loss-stopped rows and the *_long ones, without and with search
    f"{data}_lstm_{max_len}{kind}"
    for data, max_len in LONG_FAMILIES
    for kind in ("", "_long", "_search", "_search_long")
]
names = run.get("names", ",".join(default)).split(",")
train_eps = navigation.make_episodes(rooms=list(rooms_of_split("train")), per_room=30, seed=1)
test_eps = navigation.make_episodes(per_room=30, seed=0)
for name in names:
    policy = load_policy(f"{folder}/{name}.pt", device="cpu")
    train = navigation.evaluate(policy, train_eps).summary()
    test_result = navigation.evaluate(policy, test_eps)
    test = test_result.summary()
    taken = test_result.actions[test_result.actions >= 0]
    turn_left = float(np.mean(taken == TURN_LEFT)) if taken.size else 0.0
    run.say(
        f"{name:23s} training rooms {train['success']:.2f} [{train['ci95'][0]:.2f}, {train['ci95'][1]:.2f}]"
        f"  test rooms {test['success']:.2f} [{test['ci95'][0]:.2f}, {test['ci95'][1]:.2f}]"
        f"  gap {train['success'] - test['success']:+.2f}  turn left {turn_left:.0%} of test-room actions"
    )
    run.record(
        {
            "policy": name,
            "training_rooms": train,
            "test_rooms": test,
            "test_rooms_turn_left_share": turn_left,
        }
    )
