"""Photometric pair augmentation: same transform on both views, range kept, reproducible, bad input."""

import pytest
import torch

from ptzlab.ptz.augment import augment_pairs, box_blur


def _pairs(b=16, c=16):
    view = torch.rand(b, 3, c, c) * 2 - 1
    return torch.cat([view, view], dim=1)  # goal == current


def test_same_transform_on_both_views_and_range():
    x = _pairs()
    y = augment_pairs(x, torch.Generator().manual_seed(0), p_blur=0.5)
    assert y.shape == x.shape and y.dtype == torch.float32
    assert torch.equal(y[:, :3], y[:, 3:])
    assert float(y.min()) >= -1.0 and float(y.max()) <= 1.0
    assert not torch.allclose(y, x)


def test_reproducible_under_a_seed():
    x = _pairs()
    a = augment_pairs(x, torch.Generator().manual_seed(3))
    b = augment_pairs(x, torch.Generator().manual_seed(3))
    assert torch.equal(a, b)


def test_grayscale_always_gives_equal_channels():
    y = augment_pairs(_pairs(), torch.Generator().manual_seed(1), p_gray=1.0, p_blur=0.0)
    assert torch.allclose(y[:, 0], y[:, 1]) and torch.allclose(y[:, 1], y[:, 2])


def test_box_blur_smooths_and_keeps_constants():
    x = torch.zeros(1, 1, 8, 8)
    x[0, 0, 4, 4] = 9.0
    out = box_blur(x)
    assert out[0, 0, 4, 4] == pytest.approx(1.0) and out[0, 0, 3, 3] == pytest.approx(1.0)
    assert torch.allclose(box_blur(torch.full((1, 2, 5, 5), 0.3), 2), torch.full((1, 2, 5, 5), 0.3))


def test_bad_input():
    with pytest.raises(ValueError, match=r"\(B, 6, C, C\)"):
        augment_pairs(torch.zeros(2, 3, 8, 8))
    with pytest.raises(ValueError, match="p_gray"):
        augment_pairs(_pairs(), p_gray=1.5)
    with pytest.raises(ValueError, match="passes"):
        box_blur(torch.zeros(1, 1, 4, 4), 0)


def test_saturation_mixes_towards_grey_and_keeps_the_grey_image():
    x = _pairs()
    grey_in = x.reshape(16, 2, 3, 16, 16).mean(dim=2)
    kept = augment_pairs(
        x,
        torch.Generator().manual_seed(2),
        p_gray=0.0,
        saturation=(1.0, 1.0),
        contrast=(1.0, 1.0),
        brightness=0.0,
        p_blur=0.0,
    )
    faded = augment_pairs(
        x,
        torch.Generator().manual_seed(2),
        p_gray=0.0,
        saturation=(0.3, 0.3),
        contrast=(1.0, 1.0),
        brightness=0.0,
        p_blur=0.0,
    )
    # without contrast/brightness/blur only the channel order changes at saturation 1 ...
    assert torch.allclose(kept.reshape(16, 2, 3, 16, 16).mean(dim=2), grey_in, atol=1e-6)
    assert torch.allclose(kept.sort(dim=1).values, x.sort(dim=1).values, atol=1e-6)
    # ... and saturation s scales every pixel's distance from its grey value by s
    spread = lambda t: (
        (t.reshape(16, 2, 3, 16, 16) - t.reshape(16, 2, 3, 16, 16).mean(dim=2, keepdim=True))
        .abs()
        .sum()
    )
    assert float(spread(faded)) == pytest.approx(0.3 * float(spread(kept)), rel=1e-4)
    with pytest.raises(ValueError, match="saturation"):
        augment_pairs(x, saturation=(0.8, 0.2))


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"p_gray": 1.0},
        {"p_gray": 0.0, "saturation": (0.2, 0.7)},
        {"contrast": (1.0, 1.0), "brightness": 0.0},
        {"contrast": (0.2, 2.5)},
    ],
)
def test_fused_affine_map_equals_the_op_by_op_composition(kwargs):
    from ptzlab.bench.augment import reference_augment_pairs

    x = torch.rand(32, 6, 12, 12, generator=torch.Generator().manual_seed(7)) * 2 - 1
    fused = augment_pairs(x, torch.Generator().manual_seed(11), **kwargs)
    reference = reference_augment_pairs(x, torch.Generator().manual_seed(11), **kwargs)
    assert torch.allclose(fused, reference, atol=2e-6), float((fused - reference).abs().max())
    assert not torch.allclose(fused, x)


def test_augment_bench_record():
    import types

    from ptzlab.bench import augment as bench

    (rec,) = bench.run(
        types.SimpleNamespace(seconds=0.02, extra=["--crop-size", "16", "--batch-size", "8"])
    )
    assert rec["name"] == "augment" and rec["unit"] == "pairs/s"
    assert (
        rec["value"] > 0
        and rec["baseline"] > 0
        and rec["ratio"] == pytest.approx(rec["value"] / rec["baseline"])
    )
    assert rec["crop_size"] == 16 and rec["batch_size"] == 8
