"""Figure 4's PTZ policies with their encoder pooled over 8 views at test time (kept as run, outside the package)

    python experiments/pooled_encoder_navigation.py [policy names ...]   # default 2k_ptz_lstm_1

Loads a shipped PTZ policy (``assets/weights/policies/<name>.pt``), runs Figure 4's navigation episodes
(``ptzlab.navigation.make_episodes()``: 5 test rooms x 30, seed 0, sampled actions seeded as in
``python -m ptzlab fig4``) once with its encoder as trained and once with the same encoder wrapped in
``ptzlab.tta.SymmetryTTA(encoder, 8)``; the LSTM head is not retrained. Prints success, its 95 % Wilson
interval and SPL.

Run on 2026-12-15 (2-core CPU, idle), two threads:

    2k_ptz_lstm_1 alone  0.327 [0.257, 0.405]  SPL 0.273
    2k_ptz_lstm_1 pooled 0.253 [0.190, 0.328]  SPL 0.222

The pooled encoder scores higher on Table 1's pairs, but the head learnt on the single encoder's answers
(including its habits on far goals), so swapping the inputs under it does not help navigation; the
intervals overlap. A head trained on pooled answers would be the fair test (not run).
"""
import sys

import torch

from ptzlab import navigation
from ptzlab.policy import load_policy
from ptzlab.runtime import assets_dir
from ptzlab.tta import SymmetryTTA


def main(names):
    torch.set_num_threads(2)
    episodes = navigation.make_episodes()
    for name in names or ["2k_ptz_lstm_1"]:
        for pooled in (False, True):
            policy = load_policy(assets_dir() / "weights" / "policies" / f"{name}.pt")
            if pooled:
                policy.encoder = SymmetryTTA(policy.encoder, 8)
            policy.sampling, policy.sampling_seed = True, 0  # as python -m ptzlab fig4 evaluates
            s = navigation.evaluate(policy, episodes, image_size=policy.crop_size).summary()
            lo, hi = s["ci95"]
            print(f"{name} {'pooled' if pooled else 'alone '} {s['success']:.3f} [{lo:.3f}, {hi:.3f}]  "
                  f"SPL {s['spl']:.3f}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
