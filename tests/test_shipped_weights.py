"""Regression guard for the shipped all-noise encoders (the protocol's, the wide-zoom row's and the wider mixes'):
each beats stated Overlap-IoU and non-overlap floors on photos.

The floor sits above what a network that learned nothing reaches: a random network scores far below it
(~0.3), and so does always predicting the average label (0.5, 0.5, 0.875) (~0.51 IoU) - both are asserted to fail it.
"""

import pytest
import torch

from ptzlab.base.runtime import assets_dir
from ptzlab.ptz.metrics import evaluate_encoder
from ptzlab.ptz.models import PTZEncoder, encoder_from_config, load_encoder

WEIGHTS = assets_dir() / "weights" / "ptz_all_noise.pt"
WIDE_ZOOM_WEIGHTS = (
    assets_dir() / "weights" / "ptz_all_noise_wide_zoom.pt"
)  # shipped: 0.80 / 0.76 on this sample
# the wider mixes, ptz_all_noise_plus.pt (0.85 / 0.86 on this sample) and ptz_all_noise_tiled.pt, take the same floors
# The shipped encoder scores IoU_FLOOR + margin on this sample (see assets/weights/README.md); the floor is
# loose enough for CPU noise but above the ~0.5 IoU of a constant "mean box" prediction.
IOU_FLOOR = (
    0.70  # shipped: 0.84 on this sample (0.86 in Table 1); mean box ~0.51, random network ~0.3
)
NONOVERLAP_FLOOR = (
    0.60  # shipped: 0.84; the mean box and a random network never answer "no overlap"
)


class MeanBox(torch.nn.Module):
    """Predicts the average overlap label for every pair (what an encoder that learned nothing converges to)."""

    crop_size = 64

    def forward(self, x):
        return torch.tensor([[0.5, 0.5, 0.875]]).expand(len(x), 3)


@pytest.fixture(scope="module")
def photos():
    from ptzlab.data import sets as datasets

    return datasets.load("photos", 64, 128, seed=0, progress=False)


def _scores(model, photos):
    res = evaluate_encoder(
        model, photos, crop_size=64, passes=2, pairs_per_pass=300, seed=11, device="cpu"
    )
    return res["overlap_iou"][0], res["nonoverlap_success"][0]


@pytest.mark.skipif(
    not WIDE_ZOOM_WEIGHTS.exists(), reason="assets/weights/ptz_all_noise_wide_zoom.pt not shipped"
)
def test_shipped_wide_zoom_encoder_beats_the_same_floors(photos):
    model = load_encoder(WIDE_ZOOM_WEIGHTS, crop_size=64)
    assert model.config["train_data"] == "all_noise" and model.config["min_zoom"] == 0.25
    iou, nonoverlap = _scores(model, photos)  # scored by the protocol (z from 0.5), like Table 1
    assert iou >= IOU_FLOOR and nonoverlap >= NONOVERLAP_FLOOR


@pytest.mark.parametrize("data", ["all_noise_plus", "all_noise_tiled"])
def test_shipped_wider_mix_encoders_beat_the_same_floors(photos, data):
    path = assets_dir() / "weights" / f"ptz_{data}.pt"
    if not path.exists():
        pytest.skip(f"{path} not shipped")
    model = load_encoder(path, crop_size=64)
    assert model.config["train_data"] == data and model.config["stem_pool"] is False
    iou, nonoverlap = _scores(model, photos)
    assert iou >= IOU_FLOOR and nonoverlap >= NONOVERLAP_FLOOR


@pytest.mark.skipif(not WEIGHTS.exists(), reason="assets/weights/ptz_all_noise.pt not shipped yet")
def test_shipped_all_noise_encoder_beats_floor_and_baselines_do_not(photos):
    # one torch thread: the autouse fixture of tests/conftest.py
    model = load_encoder(WEIGHTS, crop_size=64)
    assert (
        model.config["train_data"] == "all_noise" and model.config["stem_pool"] is False
    )  # ROWS["all_noise"]
    iou, nonoverlap = _scores(model, photos)
    assert iou >= IOU_FLOOR and nonoverlap >= NONOVERLAP_FLOOR
    torch.manual_seed(0)
    random_net = encoder_from_config(model.config).eval()
    assert isinstance(random_net, PTZEncoder)
    assert _scores(random_net, photos)[0] < IOU_FLOOR
    mean_box_iou, mean_box_nonoverlap = _scores(MeanBox(), photos)
    assert mean_box_iou < IOU_FLOOR
    assert mean_box_nonoverlap < NONOVERLAP_FLOOR


# ------------------------------------------- every shipped file loads after the retired options went away
SHIPPED_ENCODERS = sorted((assets_dir() / "weights").glob("ptz_*.pt"))
SHIPPED_POLICIES = sorted((assets_dir() / "weights" / "policies").glob("*.pt"))


@pytest.mark.parametrize("path", SHIPPED_ENCODERS, ids=lambda p: p.name)
def test_every_shipped_encoder_loads(path):
    # written while the retired options existed: they record norm 'batch', input_norm 'none', head 'pool' ...
    model = load_encoder(path, crop_size=64)
    assert (
        model.config.get("norm", "batch") == "batch" and model.config.get("head", "pool") == "pool"
    )
    assert model(torch.zeros(2, 6, 64, 64)).shape == (2, 3)


@pytest.mark.parametrize("path", SHIPPED_POLICIES, ids=lambda p: p.name)
def test_every_shipped_policy_loads(path):
    from ptzlab.navigation.policy import load_policy

    assert load_policy(path) is not None


def test_the_shipped_files_are_there():
    from ptzlab.paper.results import load_fig4

    assert len(SHIPPED_ENCODERS) >= 13
    recorded = {r["name"] for r in load_fig4(assets_dir() / "results" / "fig4.json")["policies"]}
    assert len(recorded) >= 19 and recorded == {
        p.stem for p in SHIPPED_POLICIES
    }  # a file for every result, no other
