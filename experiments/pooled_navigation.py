"""Figure 4's 2k L = 1 PTZ head retrained on its encoder's pooled answers (kept as run, outside the package)

    python experiments/pooled_head_navigation.py [threads=2]

The fair test of pooling for navigation (``experiments/pooled_encoder_navigation.py`` only swapped the
pooled encoder under a head trained on single answers). Trains the ``2k_ptz_lstm_1`` head twice by
Figure 4's own recipe (``ptzlab.fig4``: the classroom budget, D_2k, seed 0, features precomputed by
``precompute_ptz_features``), once on the shipped all-noise encoder and once on
``SymmetryTTA(encoder, 8)``, and runs each on Figure 4's 150 episodes (sampled actions, seed 0). Both
heads stay in memory (float32); ``fig4`` evaluates its float16 file, so the first line need not equal
fig4.json's 0.33 exactly.

Run on 2026-12-15 (2-core CPU, idle), two threads (about a minute):

    single answers  val loss 0.320  success 0.327 [0.257, 0.405]  SPL 0.273
    8 views pooled  val loss 0.279  success 0.313 [0.245, 0.391]  SPL 0.253

The pooled answers predict the exploration data's actions better (validation loss 0.279 against 0.320),
but navigation success is level: what limits this head is the far goals, which both read as "no overlap"
(README, Figure 4), not the precision of the boxes it does see.
"""
import sys
import tempfile
from pathlib import Path

import torch

from ptzlab import navigation
from ptzlab.fig4 import Fig4Budget, _train_config, select_specs
from ptzlab.models import load_encoder
from ptzlab.policy import PTZPolicy, precompute_ptz_features, train_policy
from ptzlab.runtime import assets_dir
from ptzlab.tta import SymmetryTTA
from ptzlab.world.explore import load_exploration


def main(argv):
    opts = dict(a.split("=", 1) for a in argv)
    torch.set_num_threads(int(opts.get("threads", 2)))
    spec = select_specs(["2k_ptz_lstm_1"])[0]
    budget = Fig4Budget.for_preset("classroom")
    data = load_exploration(spec.data)
    episodes = navigation.make_episodes(per_room=budget.episodes_per_room, seed=0)
    base = load_encoder(assets_dir() / "weights" / "ptz_all_noise.pt")
    for label, encoder in (("single answers", base), ("8 views pooled", SymmetryTTA(base, 8))):
        torch.manual_seed(0)
        policy = PTZPolicy(encoder, encoder_name="all_noise", stateless=True)
        feats = {split: precompute_ptz_features(encoder, data[split]["frames"], spec.max_len)
                 for split in ("train", "val")}
        with tempfile.TemporaryDirectory() as tmp:
            info = train_policy(policy, data, _train_config(spec, budget, data, 0), checkpoint=Path(tmp) / "s.pt",
                                progress=False, ptz_features=feats)
        policy.eval()
        policy.sampling, policy.sampling_seed = True, 0
        s = navigation.evaluate(policy, episodes, image_size=policy.crop_size).summary()
        lo, hi = s["ci95"]
        print(f"{label:15s} val loss {info['best_val_loss']:.3f}  success {s['success']:.3f} [{lo:.3f}, {hi:.3f}]"
              f"  SPL {s['spl']:.3f}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
