"""The PTZ encoder: shapes and ranges, exact save/load round trip, clear errors for wrong files."""

import pytest
import torch

from ptzlab.base.checkpoints import CheckpointError, save_atomic
from ptzlab.ptz.models import (
    RETIRED_ARCH_OPTIONS,
    CoordConv2d,
    PTZEncoder,
    ResNetTrunk,
    load_encoder,
    save_encoder,
)


def test_trunk_returns_eight_width_features():
    trunk = ResNetTrunk(6, 8)
    out = trunk(torch.randn(3, 6, 64, 64))
    assert out.shape == (3, 64)
    assert trunk.out_features == 64
    # ResNet-18 topology: 4 stages x 2 basic blocks
    assert [len(stage) for stage in trunk.layers] == [2, 2, 2, 2]


def test_trunk_of_other_channels_has_a_coordconv_stem():
    trunk = ResNetTrunk(3, 4)
    assert isinstance(trunk.stem[0], CoordConv2d) and isinstance(
        trunk.stem[1], torch.nn.BatchNorm2d
    )
    assert trunk(torch.randn(2, 3, 32, 32)).shape == (2, 32)
    with pytest.raises(ValueError, match="expected input"):
        trunk(torch.randn(2, 6, 32, 32))


def test_coordconv_sees_position():
    conv = CoordConv2d(1, 1, 1)
    with torch.no_grad():
        conv.conv.weight.zero_()
        conv.conv.weight[0, 2] = 1.0  # column coordinate only
    out = conv(torch.zeros(1, 1, 4, 5))[0, 0]
    assert torch.allclose(out[0], torch.linspace(-1, 1, 5))
    assert torch.allclose(out[:, 0], torch.full((4,), -1.0))


def test_encoder_output_shape_and_range():
    torch.manual_seed(0)
    model = PTZEncoder(width=8, crop_size=32).eval()
    x = torch.rand(5, 6, 32, 32) * 2 - 1
    y = model(x)
    assert y.shape == (5, 3) and y.dtype == torch.float32
    assert bool(((y > 0) & (y < 1)).all())
    assert model.crop_size == 32 and model.width == 8


def test_encoder_rejects_wrong_channels():
    with pytest.raises(ValueError, match=r"\(N, 6, C, C\)"):
        PTZEncoder(width=4, crop_size=16)(torch.zeros(1, 3, 16, 16))


@pytest.mark.parametrize(
    "kwargs, match",
    [(dict(width=0), "width"), (dict(crop_size=-1), "crop_size"), (dict(width=2.5), "width")],
)
def test_encoder_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PTZEncoder(**kwargs)


@pytest.mark.parametrize("option", ["norm", "input_norm", "head", "coordconv"])
def test_options_tried_and_not_adopted_are_not_arguments(option):
    with pytest.raises(TypeError, match=option):
        PTZEncoder(width=4, crop_size=16, **{option: RETIRED_ARCH_OPTIONS[option]})


@pytest.mark.parametrize("stem_pool", [True, False])
def test_saved_then_loaded_reproduces_outputs_exactly(tmp_path, stem_pool):
    torch.manual_seed(1)
    model = PTZEncoder(width=4, crop_size=16, stem_pool=stem_pool)
    model.train()
    for _ in range(2):  # move BN running stats away from their defaults
        model(torch.randn(8, 6, 16, 16))
    model.eval()
    path = save_encoder(model, tmp_path / "enc.pt", train_data="fractal", steps=12, seed=3)
    loaded = load_encoder(path)
    x = torch.rand(4, 6, 16, 16) * 2 - 1
    assert not loaded.training
    assert loaded.crop_size == 16
    assert loaded.config["train_data"] == "fractal" and loaded.config["steps"] == 12
    assert loaded.config["stem_pool"] is stem_pool and set(model.config) == {
        "width",
        "crop_size",
        "stem_pool",
    }
    assert torch.equal(model(x), loaded(x))
    # the public entry point goes through the same loader
    import ptzlab

    assert torch.equal(ptzlab.load_encoder(path)(x), model(x))


def test_half_precision_file_is_smaller_and_close(tmp_path):
    torch.manual_seed(2)
    model = PTZEncoder(width=8, crop_size=16).eval()
    full = save_encoder(model, tmp_path / "f32.pt")
    half = save_encoder(model, tmp_path / "f16.pt", half=True)
    assert half.stat().st_size < 0.7 * full.stat().st_size
    x = torch.rand(4, 6, 16, 16) * 2 - 1
    loaded = load_encoder(half)
    assert next(loaded.parameters()).dtype == torch.float32
    assert torch.allclose(loaded(x), model(x), atol=1e-2)


def test_meta_cannot_override_architecture(tmp_path):
    with pytest.raises(ValueError, match="architecture keys"):
        save_encoder(PTZEncoder(width=4, crop_size=16), tmp_path / "x.pt", width=64)


def test_crop_size_mismatch_is_named(tmp_path):
    path = save_encoder(PTZEncoder(width=4, crop_size=16), tmp_path / "enc.pt")
    with pytest.raises(CheckpointError, match=r"enc\.pt.*crop size 16.*32"):
        load_encoder(path, crop_size=32)
    assert load_encoder(path, crop_size=16).crop_size == 16


def test_other_architecture_is_rejected(tmp_path):
    path = save_encoder(PTZEncoder(width=4, crop_size=16), tmp_path / "enc.pt")
    ckpt = torch.load(path, weights_only=True)
    ckpt["config"]["width"] = 8  # weights of width 4 under a width-8 config
    save_atomic(ckpt, tmp_path / "lie.pt")
    with pytest.raises(CheckpointError, match=r"lie\.pt.*shape"):
        load_encoder(tmp_path / "lie.pt")
    ckpt["config"]["width"] = 4
    ckpt["state_dict"] = {"fc.weight": torch.zeros(3, 3)}
    save_atomic(ckpt, tmp_path / "keys.pt")
    with pytest.raises(CheckpointError, match=r"keys\.pt.*another architecture"):
        load_encoder(tmp_path / "keys.pt")


def test_other_kind_truncated_and_foreign_files(tmp_path):
    save_atomic({"format": "ptzlab", "kind": "policy", "config": {}}, tmp_path / "policy.pt")
    with pytest.raises(CheckpointError, match=r"policy\.pt.*'policy'"):
        load_encoder(tmp_path / "policy.pt")
    good = save_encoder(PTZEncoder(width=4, crop_size=16), tmp_path / "good.pt")
    (tmp_path / "cut.pt").write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(CheckpointError, match=r"cut\.pt"):
        load_encoder(tmp_path / "cut.pt")
    (tmp_path / "notes.pt").write_text("hello, not a checkpoint")
    with pytest.raises(CheckpointError, match=r"notes\.pt"):
        load_encoder(tmp_path / "notes.pt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "plain.pt")
    with pytest.raises(CheckpointError, match=r"plain\.pt.*not a ptzlab"):
        load_encoder(tmp_path / "plain.pt")
    with pytest.raises(CheckpointError, match="does not exist"):
        load_encoder(tmp_path / "missing.pt")


def test_predict_batches_and_restores_mode():
    model = PTZEncoder(width=4, crop_size=16)
    model.train()
    x = torch.rand(10, 6, 16, 16) * 2 - 1
    out = model.predict(x, batch_size=3)
    assert out.shape == (10, 3)
    assert model.training
    model.eval()
    assert torch.allclose(out, model(x), atol=1e-6)


def test_stem_without_pool_doubles_every_later_map_and_round_trips(tmp_path):
    pooled, unpooled = ResNetTrunk(6, 4), ResNetTrunk(6, 4, stem_pool=False)
    x = torch.randn(2, 6, 64, 64)
    # layer4's map: 2 x 2 after the pool, 4 x 4 without (the paper's size at C = 128)
    assert pooled.layers(pooled.stem(x)).shape[-2:] == (2, 2)
    assert unpooled.layers(unpooled.stem(x)).shape[-2:] == (4, 4)
    assert unpooled(x).shape == pooled(x).shape == (2, 32)
    torch.manual_seed(0)
    model = PTZEncoder(width=4, crop_size=16, stem_pool=False).eval()
    path = save_encoder(model, tmp_path / "enc.pt")
    loaded = load_encoder(path)
    assert loaded.config["stem_pool"] is False and loaded.trunk.stem_pool is False
    x = torch.rand(3, 6, 16, 16) * 2 - 1
    assert torch.equal(loaded(x), model(x))


def test_files_written_before_stem_pool_existed_load_pooled(tmp_path):
    path = save_encoder(PTZEncoder(width=4, crop_size=16).eval(), tmp_path / "old.pt")
    ckpt = torch.load(path, weights_only=True)
    del ckpt["config"]["stem_pool"]
    save_atomic(ckpt, tmp_path / "old.pt")
    assert load_encoder(tmp_path / "old.pt").trunk.stem_pool is True


@pytest.mark.parametrize(
    "key, value",
    [
        ("head", "flatten"),
        ("norm", "group"),
        ("input_norm", "standardize"),
        ("coordconv", False),
        ("head", 1),
    ],
)
def test_a_file_of_a_retired_architecture_is_refused_by_name(tmp_path, key, value):
    path = save_encoder(PTZEncoder(width=4, crop_size=16).eval(), tmp_path / "enc.pt")
    ckpt = torch.load(path, weights_only=True)
    ckpt["config"][key] = value  # what a file of the option's time recorded
    save_atomic(ckpt, tmp_path / "retired.pt")
    with pytest.raises(CheckpointError, match=rf"retired\.pt.*{key}={value!r}.*no longer"):
        load_encoder(tmp_path / "retired.pt")


def test_files_that_record_the_retired_options_at_the_kept_values_load(tmp_path):
    # the shipped encoders were written while the options existed and record them at these values
    model = PTZEncoder(width=4, crop_size=16).eval()
    path = save_encoder(model, tmp_path / "enc.pt")
    ckpt = torch.load(path, weights_only=True)
    ckpt["config"].update(RETIRED_ARCH_OPTIONS)
    assert RETIRED_ARCH_OPTIONS == {
        "norm": "batch",
        "input_norm": "none",
        "coordconv": True,
        "head": "pool",
    }
    save_atomic(ckpt, tmp_path / "old.pt")
    x = torch.rand(3, 6, 16, 16) * 2 - 1
    assert torch.equal(load_encoder(tmp_path / "old.pt")(x), model(x))
