"""ptzlab.ptz.tta: the symmetries agree with the protocol's labels, the vote and the pooling do what they say."""

import numpy as np
import pytest
import torch

from ptzlab.base.runtime import assets_dir
from ptzlab.ptz.crops import sample_pairs
from ptzlab.ptz.metrics import evaluate_encoder
from ptzlab.ptz.models import PTZEncoder, load_encoder
from ptzlab.ptz.tta import VIEW_SETS, SymmetryTTA, transform_views, unmap_ptz

C = 16


class ShiftOracle(torch.nn.Module):
    """Finds a z = 1 goal (an integer copy, centre in view) by trying every integer shift: exact for such pairs.

    (B, 6, C, C) -> (B, 3) ``(p, t, 1)``: the goal's centre in the current view, in the protocol's units.
    """

    def forward(self, x):
        cur, goal = x[:, :3], x[:, 3:]
        c = x.shape[-1]
        best = torch.full((len(x),), float("inf"))
        out = torch.zeros(len(x), 3)
        for dy in range(-c // 2, c // 2 + 1):
            for dx in range(-c // 2, c // 2 + 1):
                # goal pixel (i, j) sits at current pixel (i + dy, j + dx)
                ys, xs = slice(max(0, dy), min(c, c + dy)), slice(max(0, dx), min(c, c + dx))
                gy, gx = slice(max(0, -dy), min(c, c - dy)), slice(max(0, -dx), min(c, c - dx))
                err = (cur[:, :, ys, xs] - goal[:, :, gy, gx]).abs().mean(dim=(1, 2, 3))
                better = err < best
                best = torch.where(better, err, best)
                out[better] = torch.tensor([(dx + c / 2) / c, (dy + c / 2) / c, 1.0])
        return out


class Scripted(torch.nn.Module):
    """Answers call k (the k-th symmetric view) with ``answers[k]`` for every row of the batch."""

    def __init__(self, answers):
        super().__init__()
        self.answers, self.calls = answers, 0

    def forward(self, x):
        row = torch.tensor(self.answers[self.calls], dtype=torch.float32)
        self.calls += 1
        return row.expand(len(x), 3)


@pytest.fixture(scope="module")
def partial_pairs():
    images = np.random.default_rng(0).integers(0, 256, (6, 2 * C, 2 * C, 3), dtype=np.uint8)
    return sample_pairs(
        images,
        24,
        C,
        overlap_prob=1.0,
        generator=torch.Generator().manual_seed(1),
        in_view_prob=0.0,
    )


def test_every_symmetry_moves_the_label_with_the_pixels(partial_pairs):
    x, y = partial_pairs
    oracle = ShiftOracle()
    assert torch.allclose(oracle(x), y, atol=1e-6)  # the oracle reads the protocol's labels exactly
    for k in range(8):  # ... and on each transformed pair, mapped back, it finds the same goal
        assert torch.allclose(unmap_ptz(oracle(transform_views(x, k)), k), y, atol=1e-6), k
    assert torch.allclose(SymmetryTTA(oracle, 8)(x), y, atol=1e-6)


def test_symmetries_are_the_eight_distinct_ones_and_unmap_inverts_the_point_map():
    x = torch.arange(2 * 6 * 4 * 4, dtype=torch.float32).reshape(2, 6, 4, 4)
    images = {tuple(transform_views(x, k).flatten().tolist()) for k in range(8)}
    assert len(images) == 8
    assert VIEW_SETS[8] == tuple(range(8)) and all(VIEW_SETS[v][:1] == (0,) for v in VIEW_SETS)
    # a one-hot pixel at (row i, col j) has centre ((j + .5) / C, (i + .5) / C); after symmetry k its
    # position, read back through unmap_ptz, is where it started
    c, i, j = 8, 1, 6
    img = torch.zeros(1, 1, c, c)
    img[0, 0, i, j] = 1
    for k in range(8):
        flat = int(transform_views(img, k).flatten().argmax())
        ti, tj = divmod(flat, c)
        back = unmap_ptz(torch.tensor([[(tj + 0.5) / c, (ti + 0.5) / c, 0.7]]), k)
        assert torch.allclose(back, torch.tensor([[(j + 0.5) / c, (i + 0.5) / c, 0.7]])), k


def test_one_view_is_the_encoder_itself():
    torch.manual_seed(0)
    enc = PTZEncoder(width=4, crop_size=C).eval()
    x = torch.rand(5, 6, C, C) * 2 - 1
    with torch.no_grad():
        assert torch.equal(SymmetryTTA(enc, 1)(x), enc(x).float())


def test_no_overlap_from_three_of_eight_votes_else_the_median_of_the_others():
    near_origin, box = (
        [0.01, 0.02, 0.1],
        [0.3, 0.6, 0.8],
    )  # "no overlap" (within 5/64 of (0,0)) / a box
    # two of eight views say no overlap: the answer is the median of the six boxes, mapped back
    answers = [near_origin, near_origin] + [box] * 6
    out = SymmetryTTA(Scripted(answers), 8)(torch.zeros(3, 6, C, C))
    mapped = torch.stack([unmap_ptz(torch.tensor([box]), k)[0] for k in range(2, 8)])
    assert torch.allclose(out, mapped.quantile(0.5, dim=0).expand(3, 3))
    # three of eight: no overlap, answered by the mean of those views' raw answers (inside the radius)
    answers = [near_origin, [0.03, 0.0, 0.2], near_origin] + [box] * 5
    out = SymmetryTTA(Scripted(answers), 8)(torch.zeros(2, 6, C, C))
    assert torch.allclose(
        out, torch.tensor([[(0.01 + 0.03 + 0.01) / 3, 0.04 / 3, 0.4 / 3]]).expand(2, 3)
    )
    # a stricter share needs more votes
    assert SymmetryTTA(Scripted(answers), 8, nonoverlap_share=0.5).votes_needed == 4


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(views=3), "views must be one of"),
        (dict(views=True), "views"),
        (dict(nonoverlap_share=0.0), "nonoverlap_share"),
        (dict(nonoverlap_share=1.5), "nonoverlap_share"),
    ],
)
def test_bad_settings_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SymmetryTTA(torch.nn.Identity(), **kwargs)


def test_bad_input_shape_is_named():
    tta = SymmetryTTA(PTZEncoder(width=4, crop_size=C).eval(), 8)
    with pytest.raises(ValueError, match=r"\(B, 6, C, C\).*\(2, 3, 16, 16\)"):
        tta(torch.zeros(2, 3, C, C))
    with pytest.raises(ValueError, match="square"):
        tta(torch.zeros(2, 6, C, C + 2))


WEIGHTS = assets_dir() / "weights" / "ptz_all_noise.pt"


@pytest.mark.skipif(not WEIGHTS.exists(), reason="assets/weights/ptz_all_noise.pt not shipped")
def test_pooling_the_shipped_encoder_over_eight_views_raises_both_scores_on_photos():
    from ptzlab.data import sets as datasets

    photos = datasets.load("photos", 64, 128, seed=0, progress=False)
    model = load_encoder(WEIGHTS, crop_size=64)
    tta = SymmetryTTA(model, 8)
    assert tta.crop_size == 64 and tta.config["tta_views"] == 8
    score = lambda net: evaluate_encoder(
        net, photos, passes=1, pairs_per_pass=600, seed=11, device="cpu"
    )
    plain, pooled = score(model), score(tta)  # the same pairs
    # shipped, this sample: IoU 0.857 -> 0.885, non-overlap 0.84 -> 0.89 (margins below: ~1/5 of the gains)
    assert pooled["overlap_iou"][0] > plain["overlap_iou"][0] + 0.005
    assert pooled["nonoverlap_success"][0] > plain["nonoverlap_success"][0] + 0.01
