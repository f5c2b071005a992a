"""PTZ training: budgets, curriculum switch, resume after a kill, NaN stop, bad input, DDP smoke test."""

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

import ptzlab.training.train as train_mod
from ptzlab.base.checkpoints import CheckpointError, load_checkpoint, save_atomic
from ptzlab.base.inputs import InputError
from ptzlab.base.runtime import cpu_vector_isa, repo_root
from ptzlab.noise import fields as noise
from ptzlab.ptz.models import PTZEncoder, load_encoder
from ptzlab.ptz.presets import CLASSROOM
from ptzlab.training.config import RETIRED_SETTINGS
from ptzlab.training.train import TrainConfig, TrainingDiverged, encoder_meta, train_ptz, train_step

C = 16  # tiny crops keep these tests fast
SMALL = dict(crop_size=C, width=4, batch_size=16, eval_every=5, val_pairs=32)


@pytest.fixture(scope="module")
def images():
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, size=(24, 8, 8, 3), dtype=np.uint8)
    return np.repeat(np.repeat(base, 4, axis=1), 4, axis=2)  # blocky 32x32 images (2C)


@pytest.fixture(scope="module")
def images64(images):
    """The same images at 64x64 (crops of 2C = 32): bf16 on the CPU needs crops >= 32."""
    return np.repeat(np.repeat(images, 2, axis=1), 2, axis=2)


class Killed(Exception):
    pass


def test_step_budget_and_history(images):
    result = train_ptz(images, max_steps=12, progress=False, device="cpu", **SMALL)
    assert result.steps == 12 and result.stopped_by == "steps"
    assert not result.model.training
    assert len(result.history["loss"]) > 0 and all(np.isfinite(result.history["loss"]))
    assert result.history["val_step"] == [5, 10]
    assert result.model.crop_size == C


def test_curriculum_switches_stage(images):
    result = train_ptz(
        images, max_steps=20, stage1_fraction=0.5, progress=False, device="cpu", **SMALL
    )
    assert result.switch_step == 10 and result.stage == 2
    stages = result.history["stage"]
    assert stages[0] == 1 and stages[-1] == 2


def test_plateau_switches_before_the_budget_share(images):
    # lr so small that the validation loss soon stops improving by 1 %: a plateau after 2 validations
    result = train_ptz(
        images,
        max_steps=40,
        stage1_fraction=0.9,
        plateau_patience=2,
        lr=1e-9,
        progress=False,
        device="cpu",
        **SMALL,
    )
    assert result.switch_step is not None and result.switch_step < 36  # 36 = the 0.9 budget share


def test_no_curriculum_and_no_nonoverlap_have_one_stage(images, monkeypatch):
    seen = []
    real = train_mod.overlap_prob

    def spy(cfg, stage):
        seen.append(real(cfg, stage))
        return seen[-1]

    monkeypatch.setattr(train_mod, "overlap_prob", spy)
    r = train_ptz(images, max_steps=6, curriculum=False, progress=False, device="cpu", **SMALL)
    assert r.switch_step is None and np.allclose(seen, 2 / 3)
    seen.clear()
    r = train_ptz(images, max_steps=6, nonoverlap=False, progress=False, device="cpu", **SMALL)
    assert r.switch_step is None and set(seen) == {1.0}


def test_resume_after_kill_continues_steps_and_loss(images, tmp_path):
    full = train_ptz(
        images,
        max_steps=14,
        stage1_fraction=0.5,
        progress=False,
        device="cpu",
        checkpoint=tmp_path / "full.state",
        checkpoint_every_steps=5,
        **{**SMALL, "eval_every": 100},
    )

    def kill_at_8(step, loss):
        if step == 8:
            raise Killed()

    ckpt = tmp_path / "run.state"
    with pytest.raises(Killed):
        train_ptz(
            images,
            max_steps=14,
            stage1_fraction=0.5,
            progress=False,
            device="cpu",
            checkpoint=ckpt,
            checkpoint_every_steps=5,
            callback=kill_at_8,
            **{**SMALL, "eval_every": 100},
        )
    state = load_checkpoint(ckpt, kind="train_state")
    assert state["step"] == 5  # the last interval before the kill; steps 6-8 are lost, no more
    losses = []
    resumed = train_ptz(
        images,
        max_steps=14,
        stage1_fraction=0.5,
        progress=False,
        device="cpu",
        checkpoint=ckpt,
        checkpoint_every_steps=5,
        callback=lambda s, loss: losses.append((s, loss)),
        **{**SMALL, "eval_every": 100},
    )
    assert losses[0][0] == 6 and resumed.steps == 14
    assert resumed.switch_step == full.switch_step == 7
    # same data stream and weights: the resumed run reproduces the uninterrupted one
    assert np.allclose(resumed.history["loss"], full.history["loss"], rtol=1e-4, atol=1e-6)
    x = torch.rand(4, 6, C, C) * 2 - 1
    assert torch.allclose(resumed.model(x), full.model(x), atol=1e-5)


def test_resume_refuses_other_settings(images, tmp_path):
    ckpt = tmp_path / "a.state"
    train_ptz(images, max_steps=3, progress=False, device="cpu", checkpoint=ckpt, **SMALL)
    with pytest.raises(CheckpointError, match=r"a\.state.*width"):
        train_ptz(
            images,
            max_steps=3,
            progress=False,
            device="cpu",
            checkpoint=ckpt,
            **{**SMALL, "width": 8},
        )


@pytest.mark.parametrize(
    "key, value, default", [("min_zoom", 0.25, 0.5), ("stem_pool", False, True)]
)
def test_a_later_setting_is_a_resume_setting_and_old_states_ran_at_its_default(
    images, tmp_path, key, value, default
):
    ckpt = tmp_path / "s.state"
    result = train_ptz(
        images, max_steps=3, progress=False, device="cpu", checkpoint=ckpt, **{key: value}, **SMALL
    )
    assert {**encoder_meta(result), **result.model.config}[key] == value
    with pytest.raises(CheckpointError, match=rf"s\.state.*{key}={value!r}.*{key}={default!r}"):
        train_ptz(images, max_steps=4, progress=False, device="cpu", checkpoint=ckpt, **SMALL)
    state = load_checkpoint(
        ckpt, kind="train_state"
    )  # a state written before the setting existed ...
    del state["config"][key]
    save_atomic(state, ckpt)
    resumed = train_ptz(images, max_steps=4, progress=False, device="cpu", checkpoint=ckpt, **SMALL)
    assert (
        resumed.steps == 4
    )  # ... resumes a run at the default (min_zoom 0.5: the protocol; a pooled stem)
    assert resumed.model.trunk.stem_pool is True


def test_nan_loss_stops_and_keeps_last_good_checkpoint(images, tmp_path, monkeypatch):
    ckpt = tmp_path / "nan.state"
    real = train_mod.ptz_loss
    calls = {"n": 0}

    def poisoned(pred, target):
        calls["n"] += 1
        loss = real(pred, target)
        return loss * float("nan") if calls["n"] > 6 else loss

    monkeypatch.setattr(train_mod, "ptz_loss", poisoned)
    with pytest.raises(TrainingDiverged, match=r"nan at step 7.*nan\.state.*kept"):
        train_ptz(
            images,
            max_steps=20,
            progress=False,
            device="cpu",
            checkpoint=ckpt,
            checkpoint_every_steps=3,
            **SMALL,
        )
    state = load_checkpoint(ckpt, kind="train_state")
    assert state["step"] == 6
    assert all(torch.isfinite(v).all() for v in state["model"].values() if v.is_floating_point())


@pytest.mark.parametrize(
    "bad, match",
    [
        (dict(max_steps=None, max_seconds=None), "budget"),
        (dict(max_steps=0), "max_steps"),
        (dict(lr=0.0), "lr"),
        (dict(stage1_fraction=1.0), "stage1_fraction"),
        (dict(batch_size=0), "batch_size"),
        (dict(min_zoom=0.0), "min_zoom"),
        (dict(precision="fp16"), "precision"),
    ],
)
def test_bad_settings(images, bad, match):
    with pytest.raises(ValueError, match=match):
        train_ptz(images, progress=False, device="cpu", **{**SMALL, "max_steps": 2, **bad})


def test_bad_images():
    with pytest.raises(ValueError, match="smaller than 2C"):
        train_ptz(np.zeros((4, 20, 20, 3), np.uint8), max_steps=1, progress=False, **SMALL)
    with pytest.raises(ValueError, match="uint8"):
        train_ptz(np.zeros((4, 32, 32, 3), np.float32), max_steps=1, progress=False, **SMALL)
    with pytest.raises(ValueError, match=r"\(N, S, S, 3\)"):
        train_ptz(np.zeros((4, 32, 32), np.uint8), max_steps=1, progress=False, **SMALL)


def test_config_round_trip():
    cfg = TrainConfig(width=8, max_steps=3)
    assert TrainConfig.from_dict({**cfg.as_dict(), "unknown": 1}) == cfg


@pytest.mark.parametrize(
    "option",
    [
        dict(head="flatten"),
        dict(norm="group"),
        dict(input_norm="standardize"),
        dict(ema_decay=0.999),
        dict(lr_schedule="cosine"),
        dict(in_view_prob=0.35),
        dict(coordconv=False),
    ],
)
def test_options_tried_and_not_adopted_are_gone(images, option):
    with pytest.raises(TypeError, match=next(iter(option))):
        train_ptz(images, max_steps=1, progress=False, device="cpu", **SMALL, **option)


@pytest.mark.parametrize(
    "key, value",
    [("head", "flatten"), ("ema_decay", 0.999), ("lr_schedule", "cosine"), ("in_view_prob", 0.35)],
)
def test_a_state_written_with_a_retired_option_is_refused_by_name(images, tmp_path, key, value):
    ckpt = tmp_path / "old.state"
    train_ptz(images, max_steps=2, progress=False, device="cpu", checkpoint=ckpt, **SMALL)
    state = load_checkpoint(ckpt, kind="train_state")
    state["config"][key] = value  # what a run of the option's time recorded
    save_atomic(state, ckpt)
    with pytest.raises(CheckpointError, match=rf"old\.state.*{key}={value!r}.*no longer has"):
        train_ptz(images, max_steps=3, progress=False, device="cpu", checkpoint=ckpt, **SMALL)
    state["config"][key] = RETIRED_SETTINGS[key]  # at the value still trained with: it resumes
    save_atomic(state, ckpt)
    assert (
        train_ptz(images, max_steps=3, progress=False, device="cpu", checkpoint=ckpt, **SMALL).steps
        == 3
    )


def test_defaults_are_the_classroom_preset_and_the_recipe():
    cfg = TrainConfig()
    assert (cfg.crop_size, cfg.width, cfg.batch_size) == (
        CLASSROOM.crop_size,
        CLASSROOM.width,
        CLASSROOM.batch_size,
    )
    assert (cfg.width, cfg.batch_size, cfg.augment, cfg.precision) == (16, 64, True, "auto")


def test_bf16_training_follows_fp32_records_its_precision_and_resumes_in_fp32(images64, tmp_path):
    ckpt = tmp_path / "state.pt"
    big, kw = images64, {**SMALL, "crop_size": 2 * C}
    ref = train_ptz(big, max_steps=30, precision="fp32", progress=False, device="cpu", **kw)
    r = train_ptz(
        big, max_steps=30, precision="bf16", checkpoint=ckpt, progress=False, device="cpu", **kw
    )
    assert r.config.precision == "bf16" and encoder_meta(r)["precision"] == "bf16"
    assert all(
        p.dtype == torch.float32 for p in r.model.parameters()
    )  # autocast: the weights stay fp32
    ours, theirs = np.array(r.history["loss"]), np.array(ref.history["loss"])
    assert not np.array_equal(ours, theirs)  # bf16 arithmetic really ran ...
    np.testing.assert_allclose(
        ours, theirs, rtol=0.05
    )  # ... and learns as fp32 does, pair for pair
    # precision is a speed setting, not a resume key: the same run goes on in fp32
    r2 = train_ptz(
        big, max_steps=34, precision="fp32", checkpoint=ckpt, progress=False, device="cpu", **kw
    )
    assert r2.steps == 34 and r2.config.precision == "fp32"


def test_auto_precision_resolves_to_what_the_device_has(images, images64, monkeypatch):
    import ptzlab.base.runtime as runtime

    for native, expected in ((True, "bf16"), (False, "fp32")):
        monkeypatch.setattr(runtime, "has_fast_bf16", lambda device, native=native: native)
        assert runtime.resolve_precision("auto", "cpu") == expected
    r = train_ptz(
        images64,
        max_steps=2,
        precision="auto",
        progress=False,
        device="cpu",
        **{**SMALL, "crop_size": 2 * C},
    )
    assert (
        r.config.precision == "fp32"
    )  # the patched probe said no native bf16; 'auto' is never recorded
    monkeypatch.setattr(runtime, "has_fast_bf16", lambda device: True)
    assert (
        train_ptz(
            images, max_steps=1, precision="auto", progress=False, device="cpu", **SMALL
        ).config.precision
        == "fp32"
    )
    with pytest.raises(
        ValueError, match="crop_size >= 32"
    ):  # tiny crops: oneDNN's bf16 gradients can be NaN
        train_ptz(images, max_steps=1, precision="bf16", progress=False, device="cpu", **SMALL)
    with pytest.raises(ValueError, match="precision must be one of"):
        runtime.resolve_precision("half", "cpu")


def test_augmented_training_runs(images):
    r = train_ptz(images, max_steps=4, augment=True, progress=False, device="cpu", **SMALL)
    assert r.steps == 4 and r.config.augment and encoder_meta(r)["augment"] is True


def _write_images(path, n=16, size=2 * C):
    rng = np.random.default_rng(1)
    np.save(path, rng.integers(0, 256, size=(n, size, size, 3), dtype=np.uint8))


@pytest.mark.slow
def test_ddp_two_processes_gloo(tmp_path):
    """torchrun with 2 CPU processes (gloo) trains a tiny paper-preset encoder and rank 0 writes it."""
    data = tmp_path / "imgs.npy"
    _write_images(data, n=12, size=64)
    out = tmp_path / "ddp.pt"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
        "-m",
        "ptzlab",
        "train",
        "--preset",
        "paper",
        "--ddp",
        "--cpu",
        "--steps",
        "3",
        "--width",
        "4",
        "--images",
        str(data),
        "--batch-size",
        "8",
        "--crop-size",
        "32",
        "--out",
        str(out),
        "--no-progress",
    ]
    proc = subprocess.run(
        cmd, cwd=repo_root(), env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    model = load_encoder(out)
    assert model.config["steps"] == 3 and model.config["world_size"] == 2
    assert model.crop_size == 32
    assert model.config["precision"] in ("fp32", "bf16")  # the CLI's default 'auto', as it resolved


def test_cli_no_stem_pool_and_no_augment_write_that_encoder(images, tmp_path):
    data, out = tmp_path / "images.npy", tmp_path / "enc.pt"
    np.save(data, images)
    assert (
        train_mod.cli(
            [
                "--images",
                str(data),
                "--crop-size",
                str(C),
                "--width",
                "4",
                "--batch-size",
                "8",
                "--steps",
                "2",
                "--no-stem-pool",
                "--no-augment",
                "--out",
                str(out),
                "--cpu",
                "--no-progress",
            ]
        )
        == 0
    )
    model = load_encoder(out)
    assert model.config["stem_pool"] is False and model.trunk.stem_pool is False
    assert model.config["augment"] is False
    assert "head" not in model.config and "ema_decay" not in model.config
    assert not (tmp_path / "enc.pt.state").exists()  # finished: the training state is removed


# ----------------------------------------------------------------------------------- bad command lines
@pytest.mark.parametrize(
    "argv, message",
    [
        (["--batch-size", "0"], "argument --batch-size: expected an integer in [1, 65536]"),
        (["--crop-size", "0"], "argument --crop-size: expected an integer in [8, 1024]"),
        (["--width", "-3"], "argument --width: expected an integer in [1, 512]"),
        (["--steps", "0"], "argument --steps: expected an integer in [1, 1000000000]"),
        (["--minutes", "-1"], "argument --minutes: expected a number in (0, 10080]"),
        (["--minutes", "nan"], "argument --minutes: expected a number in (0, 10080]"),
        (
            ["--checkpoint-minutes", "-1"],
            "argument --checkpoint-minutes: expected a number in (0, 10080]",
        ),
        (
            ["--checkpoint-minutes", "0"],
            "argument --checkpoint-minutes: expected a number in (0, 10080]",
        ),
        (["--lr", "0"], "argument --lr: expected a number in (0, 10]"),
        (["--seed", "-1"], "argument --seed: expected an integer in [0, 4294967295]"),
        (["--threads", "0"], "argument --threads: expected an integer in [1, 1024]"),
        (["--preset", "huge"], "argument --preset: invalid choice: 'huge'"),
    ],
)
def test_bad_numbers_are_argparse_errors_not_defaults(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_:
        train_mod.cli(argv)
    assert exit_.value.code == 2 and message in capsys.readouterr().err


@pytest.fixture
def no_data(monkeypatch):
    """Fail the test if the command builds any data (the checks must come first)."""
    monkeypatch.setattr(
        train_mod.datasets, "load", lambda *a, **k: pytest.fail("data were built before the check")
    )
    monkeypatch.setattr(
        train_mod, "train_ptz", lambda *a, **k: pytest.fail("training started before the check")
    )


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda t: ["--out", str(t)], "is a folder"),
        (lambda t: ["--out", str(t / "file" / "x.pt")], "is a file, not a folder"),
        (
            lambda t: ["--out", str(t / "nonexistent" / "dir" / "x.pt")],
            "does not exist (create it, or pass --make-dirs",
        ),
        (lambda t: ["--out", str(t / "x.pt"), "--checkpoint", str(t)], "--checkpoint"),
        (
            lambda t: ["--out", str(t / "x.pt"), "--checkpoint", str(t / "no" / "x.state")],
            "--checkpoint",
        ),
        (
            lambda t: ["--out", str(t / "x.pt"), "--checkpoint", str(t / "x.pt")],
            "is the --out file",
        ),
        (lambda t: ["--data", "nosuchset", "--out", str(t / "x.pt")], "--data must be one of"),
        (lambda t: ["--images", str(t / "none.npy"), "--out", str(t / "x.pt")], "--images"),
        (
            lambda t: ["--min-zoom", "1e-6", "--out", str(t / "x.pt")],
            "min_zoom * crop_size must be >= 4 px",
        ),
    ],
)
def test_bad_outputs_and_settings_fail_before_any_work(tmp_path, no_data, make, message):
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(InputError) as err:
        train_mod.cli(make(tmp_path) + ["--steps", "1", "--no-progress"])
    assert message in str(err.value)
    assert not (tmp_path / "nonexistent").exists()  # no folder is created unasked


def test_the_dispatcher_prints_a_bad_train_argument_as_one_line(tmp_path, capsys, no_data):
    from ptzlab.cli import main

    assert main(["train", "--data", "nosuchset", "--out", str(tmp_path / "x.pt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(
        "python -m ptzlab train: error: --data must be one of"
    )


def test_make_dirs_creates_the_output_folders(images, tmp_path):
    data, out = tmp_path / "images.npy", tmp_path / "new" / "deeper" / "enc.pt"
    np.save(data, images)
    assert (
        train_mod.cli(
            [
                "--images",
                str(data),
                "--crop-size",
                str(C),
                "--width",
                "4",
                "--batch-size",
                "8",
                "--steps",
                "1",
                "--out",
                str(out),
                "--make-dirs",
                "--cpu",
                "--no-progress",
            ]
        )
        == 0
    )
    assert load_encoder(out).crop_size == C


def test_given_zero_like_values_are_used_not_replaced_by_defaults(tmp_path):
    """``--width``/``--batch-size``/``--crop-size`` given are used as given (``is None`` picks the default)."""
    args = train_mod._parse(
        ["--width", "1", "--batch-size", "1", "--crop-size", "8", "--steps", "1"]
    )
    cfg = train_mod._cli_config(args, CLASSROOM, args.crop_size)
    assert (cfg.width, cfg.batch_size, cfg.crop_size) == (1, 1, 8)
    args = train_mod._parse(["--steps", "1"])
    cfg = train_mod._cli_config(args, CLASSROOM, 64)
    assert (cfg.width, cfg.batch_size) == (CLASSROOM.width, CLASSROOM.batch_size) == (16, 64)
    assert cfg.augment is True and cfg.precision == "auto"  # the recipe's


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(checkpoint_every_seconds=-60.0), "checkpoint_every_seconds"),
        (dict(checkpoint_every_seconds=0), "checkpoint_every_seconds"),
        (dict(checkpoint_every_steps=0), "checkpoint_every_steps"),
    ],
)
def test_checkpoint_intervals_must_be_positive(images, kw, match):
    with pytest.raises(ValueError, match=match):
        train_ptz(images, progress=False, device="cpu", **{**SMALL, "max_steps": 1}, **kw)


def test_min_zoom_must_keep_goal_crops_of_four_pixels(images):
    with pytest.raises(
        ValueError, match=r"min_zoom=0.2 at crop size 16 gives goal crops of 3.2 px"
    ):
        TrainConfig(**{**SMALL, "max_steps": 1, "min_zoom": 0.2}).validate()
    assert TrainConfig(**{**SMALL, "max_steps": 1, "min_zoom": 0.25}).validate().min_zoom == 0.25


# ------------------------------------------------------------------ the loop's arithmetic is pinned down
# Every step's loss of two 50-step runs (perlin noise, crop 16, width 4, batch 8, fp32; stage 2 from step
# 30), recorded before the loop was split into train_step / fit / TrainingRun, at one torch thread (the
# tests' setting, tests/conftest.py) on each CPU path the suite runs (AVX-512, and AVX2 as
# ONEDNN_MAX_CPU_ISA=AVX2 ATEN_CPU_CAPABILITY=avx2 makes it: no channels-last there, other kernels; thread
# counts and kernels move the last digits of the unaugmented run from step 9 on). The same seed must give
# the same losses, pair for pair and step for step.
PINNED_LOSSES = {  # (augment, ptzlab.base.runtime.cpu_vector_isa()) -> losses of steps 1-50
    (False, "avx512"): [
        0.225334,
        0.195224,
        0.255236,
        0.213333,
        0.295097,
        0.177016,
        0.253315,
        0.210074,
        0.223261,
        0.207663,
        0.193704,
        0.279242,
        0.238818,
        0.202909,
        0.207583,
        0.204726,
        0.178809,
        0.144421,
        0.198595,
        0.234201,
        0.215465,
        0.189467,
        0.14583,
        0.167581,
        0.151628,
        0.173001,
        0.230467,
        0.174255,
        0.157242,
        0.216431,
        0.251641,
        0.31483,
        0.272512,
        0.524803,
        0.327062,
        0.337728,
        0.282925,
        0.402641,
        0.282015,
        0.258404,
        0.364342,
        0.300923,
        0.301054,
        0.249218,
        0.132284,
        0.274092,
        0.240717,
        0.282071,
        0.310873,
        0.26393,
    ],
    (False, "avx2"): [
        0.225334,
        0.195224,
        0.255236,
        0.213333,
        0.295097,
        0.177016,
        0.253315,
        0.210073,
        0.223262,
        0.207663,
        0.193704,
        0.279243,
        0.238819,
        0.202909,
        0.207582,
        0.204726,
        0.178809,
        0.14442,
        0.198597,
        0.234202,
        0.215463,
        0.189464,
        0.145829,
        0.167581,
        0.151623,
        0.172999,
        0.230458,
        0.174292,
        0.157299,
        0.216374,
        0.251795,
        0.31472,
        0.272468,
        0.524649,
        0.32708,
        0.337827,
        0.2829,
        0.402654,
        0.282114,
        0.258178,
        0.364407,
        0.300872,
        0.301278,
        0.24921,
        0.132257,
        0.273978,
        0.241043,
        0.28214,
        0.310687,
        0.263797,
    ],
    (True, "avx512"): [
        0.220128,
        0.214941,
        0.183208,
        0.15399,
        0.202785,
        0.253701,
        0.208787,
        0.246248,
        0.25665,
        0.238622,
        0.221932,
        0.212863,
        0.136441,
        0.199598,
        0.235007,
        0.187077,
        0.176551,
        0.179119,
        0.211295,
        0.1675,
        0.224879,
        0.152051,
        0.17175,
        0.184158,
        0.247126,
        0.188228,
        0.180374,
        0.219972,
        0.189826,
        0.166033,
        0.184439,
        0.466847,
        0.251229,
        0.256609,
        0.224486,
        0.29988,
        0.209428,
        0.401175,
        0.211601,
        0.325949,
        0.192789,
        0.361695,
        0.318714,
        0.383808,
        0.300837,
        0.258533,
        0.275835,
        0.290924,
        0.256048,
        0.279071,
    ],
}
PINNED_LOSSES[True, "avx2"] = PINNED_LOSSES[True, "avx512"]  # the augmented run agrees on both
PINNED = dict(
    crop_size=16,
    width=4,
    batch_size=8,
    max_steps=50,
    eval_every=10,
    val_pairs=16,
    seed=0,
    precision="fp32",
    progress=False,
    device="cpu",
)


@pytest.fixture(scope="module")
def perlin():
    return noise.generate("perlin", 24, 32, seed=0)


def pinned_losses(augment: bool) -> list[float]:
    isa = cpu_vector_isa()
    if (augment, isa) not in PINNED_LOSSES:
        pytest.skip(f"losses recorded on the avx512 and avx2 paths, not {isa!r}")
    return PINNED_LOSSES[augment, isa]


@pytest.mark.parametrize("augment", [False, True])
def test_the_first_50_losses_are_the_recorded_ones(perlin, augment):
    expected = pinned_losses(augment)
    losses = []
    result = train_ptz(
        perlin, augment=augment, callback=lambda step, loss: losses.append(loss), **PINNED
    )
    assert result.switch_step == 30 and len(losses) == 50
    np.testing.assert_allclose(losses, expected, rtol=2e-5, atol=0)


def test_a_resumed_run_repeats_the_uninterrupted_losses(perlin, tmp_path):
    expected = pinned_losses(True)

    def kill_at_23(step, loss):
        if step == 23:
            raise Killed()

    ckpt = tmp_path / "pinned.state"
    with pytest.raises(Killed):
        train_ptz(
            perlin,
            augment=True,
            checkpoint=ckpt,
            checkpoint_every_steps=20,
            callback=kill_at_23,
            **PINNED,
        )
    losses = []
    resumed = train_ptz(
        perlin,
        augment=True,
        checkpoint=ckpt,
        checkpoint_every_steps=20,
        callback=lambda step, loss: losses.append(loss),
        **PINNED,
    )
    assert resumed.steps == 50 and resumed.switch_step == 30 and len(losses) == 30  # steps 21-50
    np.testing.assert_allclose(losses, expected[20:], rtol=2e-5, atol=0)


def test_train_step_is_one_adam_step_on_the_l1_loss():
    torch.manual_seed(0)
    model = PTZEncoder(width=4, crop_size=16).train()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    x, y = torch.rand(8, 6, 16, 16) * 2 - 1, torch.rand(8, 3)
    before = [p.detach().clone() for p in model.parameters()]
    with torch.no_grad():
        expected = float(
            torch.nn.functional.l1_loss(model(x), y)
        )  # BatchNorm in training mode, as the step
    loss = train_step(model, optimizer, x, y)
    assert isinstance(loss, float) and loss == pytest.approx(expected, rel=1e-6)
    assert any(not torch.equal(a, b) for a, b in zip(before, model.parameters()))
    with pytest.raises(TrainingDiverged, match="nan"):
        train_step(model, optimizer, x, torch.full_like(y, float("nan")))


# ------------------------------------------------------------------ pre-rendered pairs (motion pairs)
@pytest.fixture(scope="module")
def motion_pairs():
    from ptzlab.data.motion_pairs import render_motion_pairs
    from ptzlab.world.noise_rooms import noise_layout

    layouts = [noise_layout("noise-val-0"), noise_layout("noise-val-1")]
    return render_motion_pairs(layouts, 96, 16, seed=0), render_motion_pairs(
        layouts, 32, 16, seed=1
    )


def test_training_on_rendered_pairs_runs_the_curriculum_and_can_start_from_an_encoder(
    motion_pairs, tmp_path
):
    from ptzlab.ptz.models import save_encoder

    pairs, val = motion_pairs
    settings = dict(
        crop_size=16,
        width=8,
        batch_size=8,
        eval_every=5,
        val_pairs=16,
        precision="fp32",
        progress=False,
        stem_pool=False,
    )
    scratch = train_ptz(pairs, val, max_steps=12, stage1_fraction=0.5, **settings)
    assert scratch.steps == 12 and scratch.switch_step == 6 and scratch.history["val_loss"]
    start = tmp_path / "start.pt"
    save_encoder(scratch.model, start)
    tuned = train_ptz(
        pairs, val, max_steps=1, init_weights=start, lr=1e-12, stage2_lr=1e-12, **settings
    )
    for name, tensor in scratch.model.state_dict().items():
        if (
            tensor.is_floating_point() and "running" not in name
        ):  # BatchNorm statistics move in a step
            torch.testing.assert_close(tuned.model.state_dict()[name], tensor, atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match="does not match the run's"):
        train_ptz(pairs, val, max_steps=1, init_weights=start, **{**settings, "width": 16})
    with pytest.raises(ValueError, match="needs val_images"):
        train_ptz(pairs, None, max_steps=1, **settings)
    with pytest.raises(ValueError, match="motion pairs are 16 px"):
        train_ptz(pairs, val, max_steps=1, **{**settings, "crop_size": 32})


def test_importing_the_trainer_loads_neither_the_world_nor_the_policy():
    """``import ptzlab.training.train`` (lesson 3) leaves pymunk, the renderer and the policy unloaded: only
    a run on rendered motion pairs imports them."""
    code = (
        "import sys, ptzlab.training.train\n"
        "print('pymunk' in sys.modules)\n"
        "print(sorted(m for m in ('ptzlab.world.render', 'ptzlab.navigation.policy',"
        " 'ptzlab.data.motion_pairs') if m in sys.modules))\n"
        "import ptzlab.data.motion_pairs\n"
        "print('pymunk' in sys.modules)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(repo_root()), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=repo_root(), env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    # the last line shows the check can fail: the motion-pair module does load pymunk
    assert proc.stdout.split("\n")[:3] == ["False", "[]", "True"], proc.stdout
