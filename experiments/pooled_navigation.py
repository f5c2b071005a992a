"""Figure 4's 2k L = 1 PTZ policy with its encoder's answers pooled over 8 views (docs/results.md, "Where PTZ 2k L = 1 loses the rest").

    python experiments/pooled_navigation.py [threads=2] [out=DIR]

Two tests on Figure 4's 150 episodes (sampled actions, seed 0):

1. the shipped ``2k_ptz_lstm_1`` policy run once with its encoder as trained and once with the same encoder
   wrapped in ``ptzlab.ptz.tta.SymmetryTTA(encoder, 8)``, the head not retrained;
2. the fair test: the same head trained twice by Figure 4's recipe (classroom budget, D_2k, seed 0,
   features precomputed by ``precompute_ptz_features``), once on the shipped all-noise encoder's answers
   and once on the pooled ones (heads kept in memory in float32, so the first line need not equal
   fig4.json's exactly).

The pooled answers predict the exploration data's actions better (lower validation loss), but navigation
success is level (the intervals overlap): the search for goals out of view limits this head, not the
precision of the boxes. About two minutes on two cores.
"""

import tempfile
from pathlib import Path

import torch
from _common import Run, ptz_head_config

from ptzlab import load_encoder, navigation
from ptzlab.base import assets_dir
from ptzlab.navigation import PTZPolicy, load_policy, precompute_ptz_features, train_policy
from ptzlab.ptz import SymmetryTTA
from ptzlab.world import load_exploration

run = Run(__file__)
torch.set_num_threads(run.get("threads", 2, int))
episodes = navigation.make_episodes()


def success(policy) -> dict:
    policy.set_action_selection("sample", 0)  # as python -m ptzlab fig4 evaluates
    return navigation.evaluate(policy, episodes, image_size=policy.crop_size).summary()


def line(label: str, s: dict, extra: str = "") -> None:
    run.say(
        f"{label:28s} {extra}success {s['success']:.3f} [{s['ci95'][0]:.3f}, {s['ci95'][1]:.3f}]  SPL {s['spl']:.3f}"
    )
    run.record({"policy": label, "success": s["success"], "ci95": list(s["ci95"]), "spl": s["spl"]})


for pooled in (False, True):
    policy = load_policy(assets_dir() / "weights" / "policies" / "2k_ptz_lstm_1.pt")
    if pooled:
        policy.encoder = SymmetryTTA(policy.encoder, 8)
    line("shipped head, " + ("8 views pooled" if pooled else "one answer"), success(policy))

data = load_exploration("2k")
base = load_encoder(assets_dir() / "weights" / "ptz_all_noise.pt")
for label, encoder in (
    ("retrained head, one answer", base),
    ("retrained head, 8 views", SymmetryTTA(base, 8)),
):
    torch.manual_seed(0)
    policy = PTZPolicy(encoder, encoder_name="all_noise", stateless=True)
    feats = {
        split: precompute_ptz_features(encoder, data[split]["frames"], 1)
        for split in ("train", "val")
    }
    with tempfile.TemporaryDirectory() as tmp:
        info = train_policy(
            policy,
            data,
            ptz_head_config(1, 0),
            checkpoint=Path(tmp) / "state.pt",
            progress=False,
            ptz_features=feats,
        )
    policy.eval()
    line(label, success(policy), f"val loss {info['best_val_loss']:.3f}  ")
