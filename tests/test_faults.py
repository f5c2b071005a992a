"""Faults outside the user's arguments: a full disk (simulated ENOSPC, and a real 2 MB tmpfs where the test may
mount one) and two processes writing one output. Each stops with one line; partial files are removed; the
last training state survives."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from ptzlab import cli
from ptzlab.base import checkpoints, output_files
from ptzlab.base.checkpoints import load_checkpoint, save_atomic
from ptzlab.base.output_files import OutOfSpace, claim_outputs, release_claimed_outputs
from ptzlab.data import sets as datasets

REPO = Path(__file__).resolve().parent.parent
TINY = ["--crop-size", "16", "--width", "4", "--batch-size", "8", "--no-progress"]


def no_space(*_args, **_kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


@pytest.fixture
def images_file(tmp_path):
    path = tmp_path / "images.npy"
    np.save(path, np.random.default_rng(0).integers(0, 256, (16, 32, 32, 3), dtype=np.uint8))
    return path


def run_main(argv, capsys) -> tuple[int, list[str]]:
    code = cli.main([str(a) for a in argv])
    return code, capsys.readouterr().err.strip().splitlines()


def leftovers(folder: Path) -> list[str]:
    """Temporary, partial and lock files in ``folder``."""
    return sorted(
        p.name for p in folder.iterdir() if p.name.endswith((".tmp", ".lock", ".partial.npy"))
    )


def failing_save(fail_when):
    """A ``torch.save`` that writes part of the file, then raises ENOSPC when ``fail_when(target_name)``."""
    real = torch.save

    def save(obj, f, *args, **kwargs):
        if fail_when(
            Path(os.readlink(f"/proc/self/fd/{f.fileno()}")).name
        ):  # the temporary file's name
            f.write(b"partial")
            no_space()
        return real(obj, f, *args, **kwargs)

    return save


# ----------------------------------------------------------------------------------------- checkpoints
def test_a_full_disk_keeps_the_previous_checkpoint_and_leaves_no_partial(tmp_path, monkeypatch):
    target = tmp_path / "enc.pt"
    save_atomic({"format": "ptzlab", "kind": "x", "w": torch.ones(3)}, target)
    before = target.read_bytes()
    monkeypatch.setattr(checkpoints.torch, "save", failing_save(lambda name: True))
    with pytest.raises(OutOfSpace) as err:
        save_atomic({"format": "ptzlab", "kind": "x", "w": torch.zeros(1000)}, target)
    message = str(err.value)
    assert message.startswith(
        f"no space left in folder {str(tmp_path)!r}: writing enc.pt needs about 0.1 MB, "
    )
    assert "\n" not in message and err.value.__suppress_context__  # one line, no chained traceback
    assert target.read_bytes() == before
    assert leftovers(tmp_path) == []


def test_torchs_error_while_handling_enospc_is_a_full_disk_too(tmp_path, monkeypatch):
    """torch's zip writer raises a RuntimeError ('unexpected pos') while handling the ENOSPC of a write."""

    def save(obj, f, *args, **kwargs):
        try:
            no_space()
        except OSError:
            raise RuntimeError(  # noqa: B904 (torch raises its own error this way)
                "[enforce fail at inline_container.cc:672] . unexpected pos 1693248 vs 1693144"
            )

    monkeypatch.setattr(checkpoints.torch, "save", save)
    with pytest.raises(OutOfSpace, match="no space left in folder"):
        save_atomic({"w": torch.zeros(4)}, tmp_path / "x.pt")
    assert leftovers(tmp_path) == []


def test_too_little_free_space_is_refused_before_writing(tmp_path, monkeypatch):
    monkeypatch.setattr(
        output_files.shutil, "disk_usage", lambda _: shutil._ntuple_diskusage(10**9, 10**9, 1000)
    )
    with pytest.raises(OutOfSpace, match=r"writing big\.pt needs about 4\.1 MB, 0\.0 MB free"):
        save_atomic({"w": torch.zeros(10**6)}, tmp_path / "big.pt")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------- training
def test_train_on_a_full_disk_stops_in_one_line_and_keeps_the_last_state(
    tmp_path, images_file, monkeypatch, capsys
):
    out = tmp_path / "enc.pt"
    monkeypatch.setattr(
        checkpoints.torch,
        "save",
        failing_save(
            lambda name: name.startswith("enc.pt.") and not name.startswith("enc.pt.state")
        ),
    )
    code, err = run_main(
        ["train", "--images", images_file, "--steps", "4", "--out", out, *TINY], capsys
    )
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(
        f"python -m ptzlab train: error: no space left in folder {str(tmp_path)!r}: "
        "writing enc.pt needs about "
    )
    assert err[0].endswith(
        f"the last training state {str(out) + '.state'!r} is kept: the same command resumes from it"
    )
    assert load_checkpoint(str(out) + ".state", kind="train_state")["step"] == 4  # every step kept
    assert leftovers(tmp_path) == [] and not out.exists()

    monkeypatch.undo()  # space again: the same command finishes from the kept state
    code, err = run_main(
        ["train", "--images", images_file, "--steps", "4", "--out", out, *TINY], capsys
    )
    assert code == 0, err
    assert load_checkpoint(out, kind="ptz_encoder")["config"]["steps"] == 4
    assert not Path(str(out) + ".state").exists() and leftovers(tmp_path) == []


def test_a_state_save_on_a_full_disk_keeps_the_one_before(
    tmp_path, images_file, monkeypatch, capsys
):
    saves = []

    def fail_second(name):
        saves.append(name)
        return len(saves) >= 2

    monkeypatch.setattr(checkpoints.torch, "save", failing_save(fail_second))
    out = tmp_path / "enc.pt"
    code, err = run_main(
        [
            "train",
            "--images",
            images_file,
            "--steps",
            "6",
            "--checkpoint-minutes",
            "1e-9",
            "--out",
            out,
            *TINY,
        ],
        capsys,
    )
    assert code == 2 and len(err) == 1, err
    assert "writing enc.pt.state needs about" in err[0] and err[0].endswith(
        "the same command resumes from it"
    )
    assert load_checkpoint(str(out) + ".state", kind="train_state")["step"] == 1
    assert leftovers(tmp_path) == []


# ----------------------------------------------------------------------------------------- the data cache
@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("PTZLAB_CACHE", str(folder))
    return folder


def test_a_cache_build_without_room_stops_before_the_memory_map(cache, monkeypatch):
    monkeypatch.setattr(
        output_files.shutil, "disk_usage", lambda _: shutil._ntuple_diskusage(10**9, 10**9, 10**6)
    )
    with pytest.raises(OutOfSpace) as err:
        datasets.load("fractal", 20, 64, progress=False)
    folder = datasets.cache_path("fractal", 20, 64)
    assert str(err.value).startswith(
        f"no space left in folder {str(folder)!r}: building fractal (20 images of 64 px) "
        "needs about 1.3 MB, 1.0 MB free"
    )
    assert leftovers(folder) == []


def test_a_disk_that_fills_during_the_build_is_caught_when_blocks_are_reserved(cache, monkeypatch):
    monkeypatch.setattr(datasets.os, "posix_fallocate", no_space)
    with pytest.raises(
        OutOfSpace, match=r"building fractal \(20 images of 64 px\) needs about 1\.3 MB"
    ):
        datasets.load("fractal", 20, 64, progress=False)
    folder = datasets.cache_path("fractal", 20, 64)
    assert leftovers(folder) == [] and not (folder / "images.npy").exists()


def disk_fills_at(monkeypatch, target: str) -> None:
    """Make the output layer's write of ``target`` (a file name) find a full disk: its temporary file is
    created and written, then ``fsync`` reports ENOSPC (as delayed allocation does)."""
    real = os.fsync

    def fsync(fd):
        if Path(os.readlink(f"/proc/self/fd/{fd}")).name.startswith(f"{target}."):
            no_space()
        return real(fd)

    monkeypatch.setattr(output_files.os, "fsync", fsync)


def test_a_manifest_write_on_a_full_disk_leaves_no_empty_temporary_file(cache, monkeypatch):
    disk_fills_at(monkeypatch, "manifest.json")
    with pytest.raises(OutOfSpace, match="writing manifest.json"):
        datasets.load("fractal", 4, 64, progress=False)
    folder = datasets.cache_path("fractal", 4, 64)
    # no images file without the manifest that vouches for it: the rerun finds its space
    assert [p.name for p in folder.iterdir()] == []
    monkeypatch.undo()
    monkeypatch.setenv("PTZLAB_CACHE", str(cache))
    assert datasets.load("fractal", 4, 64, progress=False).shape == (4, 64, 64, 3)
    assert datasets.read_manifest(folder)["complete"] is True


# ------------------------------------------------------------------------------------------ a real tmpfs
@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB tmpfs (needs root and a mount-permitting container; skipped otherwise)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    proc = (
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(disk)],
            capture_output=True,
            text=True,
        )
        if shutil.which("mount")
        else None
    )
    if proc is None or proc.returncode != 0:
        pytest.skip(
            f"cannot mount a tmpfs here ({proc.stderr.strip() if proc else 'no mount command'})"
        )
    yield disk
    subprocess.run(["umount", str(disk)], check=False)


def test_train_and_a_cache_build_on_a_real_full_disk(small_disk, images_file):
    env = {**os.environ, "PTZLAB_CACHE": str(small_disk / "cache")}
    base = [
        sys.executable,
        "-m",
        "ptzlab",
        "train",
        "--steps",
        "2",
        "--crop-size",
        "16",
        "--batch-size",
        "8",
        "--no-progress",
    ]
    # width 16: a training state of about 8.6 MB, four times the disk
    proc = subprocess.run(
        base + ["--images", str(images_file), "--width", "16", "--out", str(small_disk / "e.pt")],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert (
        f"no space left in folder {str(small_disk)!r}: writing e.pt.state needs about"
        in proc.stderr
    )
    assert sorted(p.name for p in small_disk.iterdir()) == []

    proc = subprocess.run(
        base
        + [
            "--data",
            "fractal",
            "--width",
            "4",
            "--num-images",
            "800",  # 2.5 MB of images
            "--out",
            str(small_disk / "e.pt"),
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "building fractal (800 images of 32 px) needs about" in proc.stderr
    assert [
        p for p in (small_disk / "cache").rglob("*") if p.is_file() and p.name != "manifest.json"
    ] == []


# ------------------------------------------------------------------------------------------- two writers
HOLDER = textwrap.dedent("""
    import sys
    from ptzlab.base.output_files import claim_outputs
    claim_outputs([(sys.argv[1], "--out")])
    print("holding", flush=True)
    sys.stdin.read()  # until the test closes our stdin
""")


@pytest.fixture
def holder(tmp_path):
    """Start a process that holds the lock of a path; yields a function taking the path."""
    procs = []

    def hold(path):
        proc = subprocess.Popen(
            [sys.executable, "-c", HOLDER, str(path)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            cwd=REPO,
        )
        procs.append(proc)
        assert proc.stdout.readline().strip() == "holding"
        return proc

    yield hold
    for proc in procs:
        proc.stdin.close()
        proc.wait(timeout=60)


@pytest.mark.parametrize("held, option", [("enc.pt", "--out"), ("enc.pt.state", "--checkpoint")])
def test_a_second_writer_of_an_output_refuses(tmp_path, images_file, holder, capsys, held, option):
    other = holder(tmp_path / held)
    code, err = run_main(
        ["train", "--images", images_file, "--steps", "1", "--out", tmp_path / "enc.pt", *TINY],
        capsys,
    )
    assert code == 2 and len(err) == 1
    assert err[0] == (
        f"python -m ptzlab train: error: {option} {str(tmp_path / held)!r} is being written by another "
        f"running ptzlab process (process {other.pid}); wait for it to finish or choose another {option}"
    )
    assert not (tmp_path / "enc.pt").exists()
    other.stdin.close()
    other.wait(timeout=60)  # the writer is gone: the same command now runs
    code, err = run_main(
        ["train", "--images", images_file, "--steps", "1", "--out", tmp_path / "enc.pt", *TINY],
        capsys,
    )
    assert code == 0, err
    assert (tmp_path / "enc.pt").is_file() and leftovers(tmp_path) == []


def test_a_killed_writer_never_blocks_the_next_one(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(tmp_path / "x.pt")],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=REPO,
    )
    assert proc.stdout.readline().strip() == "holding"
    proc.kill()
    proc.wait(timeout=60)
    assert (tmp_path / "x.pt.lock").exists()  # left behind by the kill, but no longer locked
    try:
        claim_outputs([(tmp_path / "x.pt", "--out")])
    finally:
        release_claimed_outputs()
    assert not (tmp_path / "x.pt.lock").exists()


def test_one_process_may_claim_its_own_output_twice(tmp_path):
    try:
        claim_outputs([(tmp_path / "x.pt", "--out")])
        claim_outputs(
            [(tmp_path / "x.pt", "--out")]
        )  # the same command called twice in one process
    finally:
        release_claimed_outputs()
    with output_files.output_lock(tmp_path / "y.pt"):  # but the lock is real for other processes
        proc = subprocess.run(
            [sys.executable, "-c", HOLDER, str(tmp_path / "y.pt")],
            input="",
            text=True,
            capture_output=True,
            cwd=REPO,
            timeout=120,
        )
    assert (
        proc.returncode == 1
        and "OutputBusy: --out" in proc.stderr
        and f"(process {os.getpid()})" in proc.stderr
    )
    assert leftovers(tmp_path) == []


def test_a_png_set_on_a_full_disk_stops_in_one_line(tmp_path, monkeypatch, capsys):
    disk_fills_at(monkeypatch, "00002.png")
    code, err = run_main(
        [
            "noise",
            "--kind",
            "gaussian",
            "--count",
            "5",
            "--size",
            "32",
            "--out",
            tmp_path / "set",
            "--no-progress",
        ],
        capsys,
    )
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(
        f"python -m ptzlab noise: error: no space left in folder {str(tmp_path / 'set')!r}: "
        "writing 00002.png and the 2 PNG files after it needs about 0.0 MB"
    )
    assert "--help" not in err[0]
    assert sorted(p.name for p in (tmp_path / "set").iterdir()) == [
        "00000.png",
        "00001.png",
        "manifest.json",
    ]
    assert '"complete": false' in (tmp_path / "set" / "manifest.json").read_text()
