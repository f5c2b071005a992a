"""Search or approach: where Figure 4's policies fail, split by whether the goal is in view at the start
(docs/results.md, "Where PTZ 2k L = 1 loses the rest").

    python experiments/search_and_approach.py [policy ...] [split=test|val] [threads=2] [out=DIR]

The start heading is uniform, so in most episodes the goal is out of view at the start and a policy must
first search (turn until it appears), then approach. For each policy (default: the shipped ``2k_ptz_lstm_1``
and ``30k_lstm_5``, the best end-to-end policy; names of ``assets/weights/policies/``), and for the
references (three rules on a perfect encoder within the protocol's zoom, the three rules on the shipped
all-noise encoder's answers, the 2k L = 1 head fed perfect answers, random), success on the episodes whose
goal is in view from the start (``ptzlab.world.ptz_geometry.true_ptz`` at the start pose, zoom >= 0.5) and on the
others, with 95 % intervals. ``split=val`` uses the training-room validation episodes that choose each
policy's action selection (``ptzlab.paper.fig4.driver.validation_rooms``); ``split=test`` (default) Figure 4's 150 test
episodes. About a minute per policy on two cores.
"""

import torch
from _common import Run

from ptzlab.base import assets_dir
from ptzlab.navigation import (
    EncoderRulePolicy,
    OraclePTZPolicy,
    RandomPolicy,
    evaluate,
    load_policy,
    make_episodes,
)
from ptzlab.paper.fig4 import (
    PerfectAnswerPolicy,
    encoder_path,
    split_by_start_view,
    validation_rooms,
)
from ptzlab.ptz import load_encoder
from ptzlab.world import goal_in_view_at_start

run = Run(__file__)
torch.set_num_threads(run.get("threads", 2, int))
split = run.get("split", "test")
if split not in ("test", "val"):
    raise SystemExit(f"split must be test or val, got {split!r}")
names = run.args or ["2k_ptz_lstm_1", "30k_lstm_5"]
episodes = (
    make_episodes() if split == "test" else make_episodes(rooms=validation_rooms(), per_room=30)
)

in_view = goal_in_view_at_start(episodes, min_zoom=0.5)
run.say(
    f"{split} episodes: {len(episodes)}, goal in view at the start (zoom >= 0.5): {in_view.sum()}"
)


def report(label, result):
    parts = split_by_start_view(result, in_view)
    row = {"policy": label, "split": split, "success": float(result.success.mean()), **parts}
    text = [f"{label:42s} all {row['success']:.2f}"]
    for name, part in parts.items():
        rate = "-" if part["success"] is None else f"{part['success']:.2f}"
        text.append(
            f"{name} {rate} [{part['ci95'][0]:.2f}, {part['ci95'][1]:.2f}] ({part['episodes']})"
        )
    run.say("  ".join(text))
    run.record(row)


encoder = load_encoder(encoder_path("all_noise"))
policies_dir = assets_dir() / "weights" / "policies"
head = load_policy(policies_dir / "2k_ptz_lstm_1.pt", encoder=encoder)
report(
    "rules on a perfect encoder (zoom >= 0.5)",
    evaluate(OraclePTZPolicy(episodes, min_zoom=0.5), episodes),
)
report("rules on the shipped all-noise encoder", evaluate(EncoderRulePolicy(encoder), episodes))
report(
    "2k_ptz_lstm_1 head on perfect answers", evaluate(PerfectAnswerPolicy(episodes, head), episodes)
)
report("random", evaluate(RandomPolicy(seed=0, actions=(1, 2, 3)), episodes))
for name in names:
    policy = load_policy(policies_dir / f"{name}.pt", encoder=encoder if "ptz" in name else None)
    report(f"{name} ({policy.action_selection})", evaluate(policy, episodes))
