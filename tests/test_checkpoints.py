"""Checkpoint files: bad configs, shapes and bytes are named errors before anything is built; output paths
are checked up front; temporary files of killed writers are cleaned; the top-level loaders forward their
arguments; the command line prints input errors as one line."""

import inspect
import os
import shutil
import subprocess
import sys
import time
import types
import zipfile
from pathlib import Path

import pytest
import torch

import ptzlab
from ptzlab import cli
from ptzlab.base import runtime
from ptzlab.base.checkpoints import (
    CheckpointError,
    check_container,
    load_checkpoint,
    remove_stale_tmp,
    save_atomic,
)
from ptzlab.base.inputs import InputError
from ptzlab.base.output_files import (
    check_output_dir,
    check_output_file,
    remove_stale_partials,
    writer_alive,
)
from ptzlab.navigation import policy
from ptzlab.navigation.policy import EndToEndPolicy, NavigationPolicy, load_policy, save_policy
from ptzlab.ptz import models
from ptzlab.ptz.models import PTZEncoder, load_encoder, save_encoder

WEIGHTS = runtime.assets_dir() / "weights"
SHIPPED_ENCODER = WEIGHTS / "ptz_all_noise.pt"


@pytest.fixture(scope="module")
def small_encoder_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("enc") / "small.pt"
    torch.manual_seed(0)
    save_encoder(PTZEncoder(width=4, crop_size=16), path)
    return path


def crafted(tmp_path, source, edit, name="crafted.pt"):
    """A copy of checkpoint ``source`` whose dict ``edit`` changed (config fields, tensors ...)."""
    obj = torch.load(source, weights_only=True)
    edit(obj)
    path = tmp_path / name
    torch.save(obj, path)
    return path


# ----------------------------------------------------------------------------------- encoder configs
@pytest.mark.parametrize(
    "field, value, message",
    [
        ("width", 3000, r"width=3000 is outside the range ptzlab builds \(an int in \[1, 512\]\)"),
        ("width", 10**7, r"width=10000000 is outside"),
        ("width", 0, r"width=0 is outside"),
        ("width", 16.0, r"width=16.0 is outside"),
        ("width", True, r"width=True is outside"),
        (
            "crop_size",
            10**6,
            r"crop_size=1000000 is outside the range ptzlab builds \(an int in \[8, 1024\]\)",
        ),
        ("crop_size", "64", r"crop_size='64' is outside"),
        ("norm", "layer", r"norm='layer' is an architecture option this version no longer has"),
        (
            "head",
            "attention",
            r"head='attention' is an architecture option this version no longer has",
        ),
        ("coordconv", "yes", r"coordconv='yes' is an architecture option"),
        ("input_norm", None, r"input_norm=None is an architecture option"),
        ("stem_pool", "yes", r"stem_pool='yes' is not one of \(True, False\)"),
    ],
)
def test_an_encoder_config_outside_its_ranges_is_named_before_building(
    tmp_path, small_encoder_file, field, value, message, monkeypatch
):
    path = crafted(tmp_path, small_encoder_file, lambda o: o["config"].__setitem__(field, value))
    built = []
    monkeypatch.setattr(models.PTZEncoder, "__init__", lambda *a, **k: built.append(1) or 1 / 0)
    with pytest.raises(CheckpointError, match=message) as err:
        load_encoder(path)
    assert str(path) in str(err.value)
    assert built == []  # nothing was built, not even on the meta device


def test_a_missing_architecture_field_is_named(tmp_path, small_encoder_file):
    path = crafted(tmp_path, small_encoder_file, lambda o: o["config"].pop("width"))
    with pytest.raises(
        CheckpointError, match=r"config lacks the field 'width' \(an int in \[1, 512\]\)"
    ):
        load_encoder(path)


def test_a_plausible_config_whose_tensors_do_not_fit_is_caught_on_the_meta_device(
    tmp_path, small_encoder_file, monkeypatch
):
    """width=512 in a 100 KB file: the shapes differ, and no real width-512 network (~2.8 GB) is allocated."""
    path = crafted(tmp_path, small_encoder_file, lambda o: o["config"].__setitem__("width", 512))
    real_init = models.PTZEncoder.__init__
    devices = []

    def spy(self, *a, **k):
        real_init(self, *a, **k)
        devices.append(next(self.parameters()).device.type)

    monkeypatch.setattr(models.PTZEncoder, "__init__", spy)
    with pytest.raises(
        CheckpointError,
        match=r"weight trunk\.stem\.0\.conv\.weight has shape \(4, 8, 7, 7\), "
        r"the recorded PTZEncoder\(width=512.*needs \(512, 8, 7, 7\)",
    ):
        load_encoder(path)
    assert devices == ["meta"]


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda o: o["state_dict"].pop("head.bias"), r"missing \['head\.bias'\]"),
        (
            lambda o: o["state_dict"].__setitem__("extra.weight", torch.zeros(1)),
            r"unexpected \['extra\.weight'\]",
        ),
        (
            lambda o: o["state_dict"].__setitem__("head.bias", torch.zeros(4)),
            r"head\.bias has shape \(4,\)",
        ),
        (
            lambda o: o["state_dict"].__setitem__("head.bias", [0.0, 0.0, 0.0]),
            r"head\.bias is a list, not a tensor",
        ),
        (
            lambda o: o["state_dict"].__setitem__("head.bias", torch.zeros(3, dtype=torch.int64)),
            r"head\.bias has dtype torch\.int64",
        ),
        (lambda o: o.__setitem__("state_dict", [1, 2]), r"no 'config'/'state_dict' dicts"),
    ],
)
def test_tensors_that_do_not_fit_the_config_are_named(tmp_path, small_encoder_file, edit, message):
    path = crafted(tmp_path, small_encoder_file, edit)
    with pytest.raises(CheckpointError, match=message):
        load_encoder(path)


def test_an_unpooled_stem_encoder_round_trips(tmp_path):
    torch.manual_seed(1)
    model = PTZEncoder(width=4, crop_size=32, stem_pool=False).eval()
    path = save_encoder(model, tmp_path / "unpooled.pt")
    back = load_encoder(path)
    x = torch.rand(2, 6, 32, 32) * 2 - 1
    torch.testing.assert_close(back(x), model(x))


# ----------------------------------------------------------------------------------- policy configs
@pytest.fixture(scope="module")
def e2e_policy_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("pol") / "e2e.pt"
    torch.manual_seed(0)
    save_policy(EndToEndPolicy(width=2, crop_size=16, hidden_size=8), path)
    return path


@pytest.mark.parametrize(
    "field, value, message",
    [
        (
            "hidden_size",
            10**7,
            r"hidden_size=10000000 is outside the range ptzlab builds \(an int in \[1, 4096\]\)",
        ),
        ("hidden_size", 0, r"hidden_size=0 is outside"),
        (
            "crop_size",
            0,
            r"crop_size=0 is outside the range ptzlab builds \(an int in \[8, 1024\]\)",
        ),
        ("width", 3000, r"width=3000 is outside the range ptzlab builds \(an int in \[1, 512\]\)"),
        ("type", "transformer", r"type='transformer' is not one of \('ptz', 'end_to_end'\)"),
        ("stateless", "no", r"stateless='no' is not one of \(True, False\)"),
    ],
)
def test_a_policy_config_outside_its_ranges_is_named_before_building(
    tmp_path, e2e_policy_file, field, value, message, monkeypatch
):
    path = crafted(tmp_path, e2e_policy_file, lambda o: o["config"].__setitem__(field, value))
    built = []
    monkeypatch.setattr(
        policy.NavigationPolicy, "__init__", lambda *a, **k: built.append(1) or 1 / 0
    )
    with pytest.raises(CheckpointError, match=message) as err:
        load_policy(path, device="cpu")
    assert str(path) in str(err.value) and built == []


def test_policy_tensors_that_do_not_fit_are_named(tmp_path, e2e_policy_file):
    path = crafted(
        tmp_path, e2e_policy_file, lambda o: o["config"].__setitem__("hidden_size", 4000)
    )
    with pytest.raises(
        CheckpointError,
        match=r"weight lstm\.weight_ih_l0 has shape \(32, 20\), the recorded "
        r"end_to_end policy \(crop_size=16, hidden_size=4000, width=2\) needs "
        r"\(16000, 20\)",
    ):
        load_policy(path, device="cpu")


def test_a_ptz_policy_is_checked_before_its_encoder_is_loaded(
    tmp_path, small_encoder_file, monkeypatch
):
    torch.manual_seed(0)
    enc = load_encoder(small_encoder_file)
    good = save_policy(
        policy.PTZPolicy(enc, hidden_size=8, encoder_path=str(small_encoder_file)),
        tmp_path / "p.pt",
    )
    assert load_policy(good, device="cpu").hidden_size == 8
    bad = crafted(tmp_path, good, lambda o: o["config"].__setitem__("hidden_size", 64))
    monkeypatch.setattr(
        policy, "load_encoder", lambda *a, **k: pytest.fail("encoder loaded before the check")
    )
    with pytest.raises(
        CheckpointError, match=r"lstm\.weight_ih_l0 has shape \(32, 7\).*needs \(256, 7\)"
    ):
        load_policy(bad, device="cpu")


def test_shipped_policies_have_exactly_the_shapes_their_configs_describe():
    for path in sorted((WEIGHTS / "policies").glob("*.pt")):
        ck = load_checkpoint(path, kind="policy")
        cfg = policy.validate_policy_config(ck["config"], path)
        with torch.device("meta"):
            skeleton = (
                EndToEndPolicy(cfg["width"], cfg["crop_size"], cfg["hidden_size"])
                if cfg["type"] == "end_to_end"
                else NavigationPolicy(3, cfg["hidden_size"], cfg["crop_size"])
            )
        assert {k: tuple(v.shape) for k, v in skeleton.state_dict().items()} == {
            k: tuple(v.shape) for k, v in ck["state_dict"].items()
        }, path


# ----------------------------------------------------------------------------------- corrupt bytes
def flip_inside_member(src: Path, dst: Path, member_suffix: str, count: int = 64) -> str:
    """Copy ``src`` to ``dst`` with ``count`` bytes inverted in the middle of the largest zip member whose
    name ends with ``member_suffix``; returns that member's name."""
    shutil.copyfile(src, dst)
    with zipfile.ZipFile(dst) as archive:
        info = max(
            (i for i in archive.infolist() if i.filename.endswith(member_suffix)),
            key=lambda i: i.file_size,
        )
    with open(dst, "r+b") as fh:
        fh.seek(info.header_offset + 26)
        name_len, extra_len = (
            int.from_bytes(fh.read(2), "little"),
            int.from_bytes(fh.read(2), "little"),
        )
        start = info.header_offset + 30 + name_len + extra_len + info.file_size // 2
        fh.seek(start)
        block = bytes(b ^ 0xFF for b in fh.read(count))
        fh.seek(start)
        fh.write(block)
    return info.filename


def test_flipped_bytes_in_a_shipped_encoder_are_a_checkpoint_error(tmp_path):
    bad = tmp_path / "ptz_all_noise.pt"
    member = flip_inside_member(SHIPPED_ENCODER, bad, "", 64)
    # torch alone reads the damaged tensor without complaint: only the CRC tells
    damaged = torch.load(bad, weights_only=True)["state_dict"]
    good = torch.load(SHIPPED_ENCODER, weights_only=True)["state_dict"]
    assert any(not torch.equal(damaged[k], good[k]) for k in good)
    with pytest.raises(
        CheckpointError, match=rf"{bad}.*corrupt checkpoint: member '{member}' fails its CRC"
    ):
        load_encoder(bad)
    with pytest.raises(CheckpointError, match="CRC"):
        load_checkpoint(bad)


def test_a_damaged_zip_header_is_a_checkpoint_error(tmp_path):
    bad = tmp_path / "hdr.pt"
    data = bytearray(SHIPPED_ENCODER.read_bytes())
    data[-30:-10] = b"\xff" * 20  # inside the end-of-central-directory record
    bad.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=str(bad)):
        load_checkpoint(bad)


def test_every_shipped_file_passes_the_container_check():
    files = sorted(WEIGHTS.rglob("*.pt"))
    assert len(files) >= 13
    for path in files:
        check_container(path)  # raises on a damaged file


# ----------------------------------------------------------------------------------- top-level loaders
def test_top_level_loaders_forward_every_argument(small_encoder_file):
    for top, real in (
        (ptzlab.load_encoder, models.load_encoder),
        (ptzlab.load_policy, policy.load_policy),
    ):
        top_params = list(inspect.signature(top).parameters)
        assert top_params == list(inspect.signature(real).parameters)
    enc = ptzlab.load_encoder(small_encoder_file, crop_size=16, device="cpu")
    assert enc.crop_size == 16
    with pytest.raises(CheckpointError, match="crop size 32 was asked for"):
        ptzlab.load_encoder(small_encoder_file, crop_size=32)
    pol = ptzlab.load_policy(
        WEIGHTS / "policies" / "2k_ptz_lstm_1.pt",
        encoder=ptzlab.load_encoder(SHIPPED_ENCODER),
        device="cpu",
    )
    assert pol.crop_size == 64


# ----------------------------------------------------------------------------------- output paths
def test_an_output_file_that_is_a_folder_or_under_a_file_is_refused(tmp_path):
    with pytest.raises(InputError, match=rf"--out '{tmp_path}' is a folder"):
        check_output_file(tmp_path)
    (tmp_path / "plain").write_text("x")
    with pytest.raises(InputError, match=r"'.*plain' is a file, not a folder"):
        check_output_file(tmp_path / "plain" / "sub" / "x.pt", "--checkpoint")


def test_missing_folders_are_created_only_when_asked(tmp_path):
    target = tmp_path / "a" / "b" / "x.pt"
    with pytest.raises(
        InputError, match=r"folder '.*a/b' does not exist \(create it, or pass --make-dirs"
    ):
        check_output_file(target)
    assert not (tmp_path / "a").exists()
    assert check_output_file(target, make_dirs=True) == target
    assert (tmp_path / "a" / "b").is_dir() and not target.exists()
    assert list((tmp_path / "a" / "b").iterdir()) == []  # the probe file is gone


def test_an_unwritable_folder_is_refused(tmp_path, monkeypatch):
    import tempfile

    def refuse(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    with pytest.raises(
        InputError,
        match=r"folder .* is not writable \(creating a file there fails: Permission denied\)",
    ):
        check_output_file(tmp_path / "x.pt")
    with pytest.raises(InputError, match=r"is not writable"):
        check_output_dir(tmp_path / "out")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(InputError, match="is not writable"):
            check_output_file(ro / "x.pt")
    finally:
        ro.chmod(0o755)


def test_output_folders(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(InputError, match="is a file, not a folder"):
        check_output_dir(tmp_path / "f", "--out-dir")
    with pytest.raises(InputError, match="does not exist"):
        check_output_dir(tmp_path / "no" / "out")
    assert check_output_dir(
        tmp_path / "out"
    ).is_dir()  # the folder itself is the command's to create
    assert check_output_dir(tmp_path / "p" / "q", make_dirs=True).is_dir()


# ----------------------------------------------------------------------------------- stale temporary files
@pytest.fixture
def dead_pid():
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


@pytest.fixture
def live_pid():
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    time.sleep(0.05)
    yield proc.pid
    proc.kill()
    proc.wait()


def test_save_atomic_names_its_temporary_file_for_its_process(tmp_path, monkeypatch):
    seen = []
    real_replace = os.replace
    monkeypatch.setattr(os, "replace", lambda a, b: seen.append(Path(a).name) or real_replace(a, b))
    save_atomic({"format": "ptzlab"}, tmp_path / "x.pt")
    assert (
        len(seen) == 1 and seen[0].startswith(f"x.pt.{os.getpid()}.") and seen[0].endswith(".tmp")
    )


def test_stale_temporary_files_of_dead_writers_are_removed_at_the_next_save(
    tmp_path, dead_pid, live_pid
):
    dead = tmp_path / f"x.pt.{dead_pid}.abc123.tmp"
    live = tmp_path / f"x.pt.{live_pid}.def456.tmp"
    mine = tmp_path / f"x.pt.{os.getpid()}.ghi789.tmp"
    other_file = tmp_path / f"y.pt.{dead_pid}.abc123.tmp"
    for f in (dead, live, mine, other_file):
        f.write_bytes(b"partial")
    save_atomic({"format": "ptzlab", "kind": "k"}, tmp_path / "x.pt")
    assert not dead.exists()
    assert live.exists() and mine.exists()  # processes that may still be writing
    assert other_file.exists()  # another file's temporaries are that file's saves' business
    assert load_checkpoint(tmp_path / "x.pt")["kind"] == "k"
    assert remove_stale_tmp(tmp_path / "y.pt") == [other_file]


def test_a_reused_pid_does_not_protect_an_old_partial(tmp_path, live_pid):
    """The id of a process that started after the file was last written cannot be its writer."""
    old = tmp_path / f"x.pt.{live_pid}.abc.tmp"
    old.write_bytes(b"partial")
    os.utime(old, (1_000_000_000, 1_000_000_000))  # written in 2001
    assert writer_alive(live_pid) and not writer_alive(live_pid, old.stat().st_mtime)
    assert remove_stale_partials(tmp_path, r"x\.pt\.(?P<pid>\d+)\.\w+\.tmp") == [old]


# ----------------------------------------------------------------------------------- the command line
def fake_command(monkeypatch, exc):
    module = types.ModuleType("ptzlab_fake_command")

    def run(argv):
        raise exc

    module.cli = run
    monkeypatch.setitem(sys.modules, "ptzlab_fake_command", module)
    monkeypatch.setitem(cli.COMMANDS, "fake", ("ptzlab_fake_command", "a test command"))


def test_input_errors_are_one_line_and_exit_2(monkeypatch, capsys):
    fake_command(monkeypatch, CheckpointError("weights.pt is a corrupt checkpoint"))
    assert cli.main(["fake"]) == 2
    err = capsys.readouterr().err
    assert err == "python -m ptzlab fake: error: weights.pt is a corrupt checkpoint\n"


@pytest.mark.parametrize(
    "exc", [RuntimeError("a bug"), ValueError("a bug deep inside"), KeyError("k")]
)
def test_other_errors_keep_their_traceback(monkeypatch, exc):
    fake_command(monkeypatch, exc)
    with pytest.raises(type(exc)):
        cli.main(["fake"])


def test_a_corrupt_checkpoint_through_python_m_ptzlab_is_one_line(tmp_path):
    bad = tmp_path / "bad.pt.state"
    flip_inside_member(SHIPPED_ENCODER, bad, "", 64)
    images = tmp_path / "images.npy"
    import numpy as np

    np.save(images, np.zeros((4, 32, 32, 3), np.uint8))
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "ptzlab",
            "train",
            "--images",
            str(images),
            "--crop-size",
            "16",
            "--width",
            "2",
            "--steps",
            "1",
            "--out",
            str(tmp_path / "bad.pt"),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PTZLAB_TEST": "1"},
    )
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr
    assert out.stderr.strip().splitlines() == [
        f"python -m ptzlab train: error: {bad} is a corrupt checkpoint: member "
        f"{out.stderr.split('member ')[1].split(' fails')[0]} fails its CRC check (the file was damaged after it "
        "was written)"
    ]


# ------------------------------------------------------------------------- non-finite weights, raw torch text
@pytest.mark.parametrize("fill, kind", [(float("nan"), "NaN"), (float("inf"), "infinite")])
def test_non_finite_weights_are_named(tmp_path, small_encoder_file, fill, kind):
    def poison(obj):
        for tensor in obj["state_dict"].values():
            if tensor.is_floating_point():
                tensor.fill_(fill)

    path = crafted(tmp_path, small_encoder_file, poison)
    with pytest.raises(CheckpointError) as err:
        load_encoder(path)
    first = next(
        k
        for k, v in torch.load(path, weights_only=True)["state_dict"].items()
        if v.is_floating_point()
    )
    assert str(err.value).startswith(f"{path}: weight {first} holds ")
    assert f"non-finite values ({kind}); the file comes from a diverged or damaged training" in str(
        err.value
    )


def test_one_nan_in_one_policy_tensor_is_named(tmp_path, e2e_policy_file):
    key = {}

    def poison(obj):
        key["name"], tensor = next(
            (k, v) for k, v in obj["state_dict"].items() if v.is_floating_point()
        )
        tensor.view(-1)[0] = float("nan")

    path = crafted(tmp_path, e2e_policy_file, poison)
    with pytest.raises(
        CheckpointError,
        match=rf"weight {key.get('name', '.*')} holds 1 of \d+ non-finite values \(NaN\)",
    ):
        load_policy(path)


@pytest.mark.parametrize(
    "content, reason",
    [
        (b"hello world" * 10, "it is not a torch zip archive"),
        (None, "its zip archive is truncated or damaged"),
    ],
)
def test_an_unreadable_file_is_named_without_torchs_raw_text(tmp_path, content, reason, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(content if content is not None else SHIPPED_ENCODER.read_bytes()[:200_000])
    with pytest.raises(CheckpointError) as err:
        load_encoder(bad)
    assert str(err.value) == (
        f"{bad} is not a readable ptzlab checkpoint: {reason} "
        "(a truncated, corrupt or foreign file)"
    )
    assert err.value.__cause__ is not None  # torch's own message stays in the chain for debugging
