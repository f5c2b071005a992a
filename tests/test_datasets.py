"""ptzlab.data.sets, .cache and .image_folders: composition, chunk independence, the cache (reuse,
interrupted builds), photos, image folders, room delegation and the ``python -m ptzlab noise`` command."""

import json
import sys
import types

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ptzlab.data import cache, image_folders, pair_sets
from ptzlab.data import sets as datasets
from ptzlab.noise import fields as noise


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PTZLAB_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_single_kind_sets_equal_their_generator():
    images = datasets.load("perlin", 5, 64, seed=3, progress=False)
    assert images.dtype == np.uint8 and images.shape == (5, 64, 64, 3)
    assert np.array_equal(images, noise.perlin(5, 64, seed=3))


def test_all_noise_is_a_quarter_perlin_a_quarter_fractal_and_half_shapes():
    images = datasets.build_chunk("all_noise", 0, 16, 128, seed=1)
    slots = [datasets._slot_seed(1, slot, 4) for slot in range(4)]
    assert np.array_equal(images[0::4], noise.perlin(4, 128, seed=slots[0]))
    assert np.array_equal(images[1::4], noise.fractal(4, 128, seed=slots[1]))
    assert np.array_equal(images[2::4], noise.shapes(4, 128, overlapping=True, seed=slots[2]))
    assert np.array_equal(images[3::4], noise.shapes(4, 128, overlapping=False, seed=slots[3]))
    # shapes have white backgrounds; noise fields almost never are pure white
    white = (images == 255).all(axis=3).mean(axis=(1, 2))
    assert (white[2::4] > 0).all() and (white[3::4] > white[2::4]).all()


def test_all_noise_plus_adds_dead_leaves_and_spectral_a_sixth_each():
    images = datasets.build_chunk("all_noise_plus", 0, 12, 64, seed=1)
    slots = [datasets._slot_seed(1, slot, 6) for slot in range(6)]
    assert np.array_equal(images[0::6], noise.perlin(2, 64, seed=slots[0]))
    assert np.array_equal(
        images[1::6], noise.fractal(2, 64, seed=slots[1], octaves=datasets.fitting_octaves(64))
    )
    assert np.array_equal(images[2::6], noise.shapes(2, 64, overlapping=True, seed=slots[2]))
    assert np.array_equal(images[3::6], noise.shapes(2, 64, overlapping=False, seed=slots[3]))
    assert np.array_equal(images[4::6], noise.dead_leaves(2, 64, seed=slots[4]))
    assert np.array_equal(images[5::6], noise.spectral(2, 64, seed=slots[5]))


def test_all_noise_tiled_adds_tiled_noise_a_seventh_of_the_images():
    images = datasets.build_chunk("all_noise_tiled", 0, 14, 64, seed=1)
    slots = [datasets._slot_seed(1, slot, 7) for slot in range(7)]
    assert np.array_equal(images[4::7], noise.dead_leaves(2, 64, seed=slots[4]))
    assert np.array_equal(images[5::7], noise.spectral(2, 64, seed=slots[5]))
    assert np.array_equal(images[6::7], noise.tiled(2, 64, seed=slots[6]))
    assert np.array_equal(
        datasets.build_chunk("tiled", 0, 3, 64, seed=2), noise.tiled(3, 64, seed=2)
    )


@settings(max_examples=8, deadline=None)
@given(cut=st.integers(1, 10))
def test_any_chunking_gives_the_same_bytes(cut):
    whole = datasets.build_chunk("shapes", 0, 11, 64, seed=2)
    parts = np.concatenate(
        [
            datasets.build_chunk("shapes", 0, cut, 64, seed=2),
            datasets.build_chunk("shapes", cut, 11, 64, seed=2),
        ]
    )
    assert np.array_equal(whole, parts)


def test_cache_is_built_once_with_a_manifest_and_then_reused(private_cache, monkeypatch):
    first = datasets.load("gaussian", 7, 32, seed=5, progress=False)
    folder = datasets.cache_path("gaussian", 7, 32, 5)
    assert folder == private_cache / "gaussian-s32-n7-seed5"
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["complete"] is True
    assert (manifest["name"], manifest["seed"], manifest["count"], manifest["side"]) == (
        "gaussian",
        5,
        7,
        32,
    )
    assert manifest["bytes"] == (folder / "images.npy").stat().st_size
    assert not list(folder.glob("*partial*"))

    def no_building(*args, **kwargs):
        raise AssertionError("a complete cache must be reused, not rebuilt")

    monkeypatch.setattr(datasets, "build_chunk", no_building)
    again = datasets.load("gaussian", 7, 32, seed=5, progress=False)
    assert np.array_equal(first, again)
    mapped = datasets.load("gaussian", 7, 32, seed=5, progress=False, mmap=True)
    assert isinstance(mapped, np.memmap) and np.array_equal(first, mapped)


def test_an_interrupted_build_is_detected_and_rebuilt(monkeypatch):
    real = datasets.build_chunk
    monkeypatch.setattr(datasets, "CHUNK", 4)
    calls = []

    def dies_on_second_chunk(*args):
        calls.append(args)
        if len(calls) == 2:
            raise KeyboardInterrupt("power cut")
        return real(*args)

    monkeypatch.setattr(datasets, "build_chunk", dies_on_second_chunk)
    with pytest.raises(KeyboardInterrupt):
        datasets.load("dead_leaves", 10, 32, seed=1, progress=False)
    folder = datasets.cache_path("dead_leaves", 10, 32, 1)
    assert not (
        folder / "manifest.json"
    ).exists()  # the manifest is written last, when the images are whole
    assert datasets.read_manifest(folder) is None
    assert not list(folder.glob("*partial*"))  # no half-written file left behind

    monkeypatch.setattr(datasets, "build_chunk", real)
    images = datasets.load("dead_leaves", 10, 32, seed=1, progress=False)
    assert np.array_equal(images, noise.dead_leaves(10, 32, seed=1))
    assert datasets.read_manifest(folder)["complete"] is True


def test_a_damaged_images_file_is_never_used():
    good = datasets.load("spectral", 4, 32, seed=0, progress=False)
    images_file = datasets.cache_path("spectral", 4, 32, 0) / "images.npy"
    raw = bytearray(images_file.read_bytes())
    raw[-1] ^= 0xFF  # same size, one flipped byte
    images_file.write_bytes(bytes(raw))
    assert datasets.read_manifest(images_file.parent) is None
    assert np.array_equal(datasets.load("spectral", 4, 32, seed=0, progress=False), good)


def test_a_manifest_without_its_images_is_rebuilt():
    folder = datasets.cache_path("perlin", 3, 32, 0)
    folder.mkdir(parents=True)
    (folder / "manifest.json").write_text(
        json.dumps(
            {
                "complete": True,
                "bytes": 10,
                "sha256": "0",
                "generator_version": datasets.GENERATOR_VERSION,
            }
        )
    )
    assert np.array_equal(datasets.load("perlin", 3, 32, progress=False), noise.perlin(3, 32))


def test_photos_are_windows_of_real_photographs():
    photos = datasets.load("photos", 12, 64, seed=0, progress=False)
    assert photos.shape == (12, 64, 64, 3) and photos.dtype == np.uint8
    assert np.array_equal(photos, datasets.photo_windows(12, 64, seed=0))
    assert not np.array_equal(photos, datasets.photo_windows(12, 64, seed=1))
    assert (photos.reshape(12, -1).std(axis=1) > 5).all()
    # natural images: strongly correlated neighbours, unlike per-pixel noise
    x = photos.astype(float)
    assert np.corrcoef(x[:, :, 1:].ravel(), x[:, :, :-1].ravel())[0, 1] > 0.8
    sources = datasets.source_photos()
    assert len(sources) == len(datasets.PHOTO_SOURCES) >= 5
    assert all(p.ndim == 3 and p.shape[2] == 3 and p.dtype == np.uint8 for p in sources)
    manifest = datasets.read_manifest(datasets.cache_path("photos", 12, 64, 0))
    assert set(manifest["sources"]) == set(datasets.PHOTO_SOURCES)
    assert all(v["licence"] for v in manifest["sources"].values())


def test_a_photo_window_is_a_resized_piece_of_a_source():
    window = datasets.photo_windows(1, 300, seed=4)[0]
    sources = datasets.source_photos()
    # at S = 300 the window is at most a 1:1 crop or an enlargement; its mean colour is a source's
    means = [s.reshape(-1, 3).mean(axis=0) for s in sources]
    assert min(np.abs(m - window.reshape(-1, 3).mean(axis=0)).max() for m in means) < 60


def test_room_sets_delegate_to_the_world(monkeypatch):
    seen = []

    def room_views(split, count, size, seed):
        seen.append((split, count, size, seed))
        return np.full((count, size, size, 3), 7, dtype=np.uint8)

    fake = types.ModuleType("ptzlab.world.views")
    fake.room_views = room_views
    monkeypatch.setitem(sys.modules, "ptzlab.world.views", fake)
    images = datasets.load("rooms_test", 3, 16, seed=2, progress=False)
    assert seen == [("test", 3, 16, 2)] and (images == 7).all()


def test_room_sets_check_what_the_world_returns(monkeypatch):
    fake = types.ModuleType("ptzlab.world.views")
    fake.room_views = lambda split, count, size, seed: np.zeros((count, size, size), dtype=np.uint8)
    monkeypatch.setitem(sys.modules, "ptzlab.world.views", fake)
    with pytest.raises(datasets.DatasetUnavailableError, match="expected uint8"):
        datasets.load("rooms_train", 2, 16, progress=False)


def test_missing_room_world_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ptzlab.world.views", None)  # import raises ImportError
    with pytest.raises(ValueError, match="ptzlab.world.views.room_views"):
        datasets.load("rooms_train", 2, 16, progress=False)


@pytest.mark.parametrize(
    "args, message",
    [
        (("clouds", 4, 32), "name must be one of"),
        (("perlin", 0, 32), "count"),
        (("perlin", 4, -3), "size"),
        (("perlin", 4, 32, -1), "seed"),
    ],
)
def test_bad_load_arguments(args, message):
    with pytest.raises(ValueError, match=message):
        datasets.load(*args, progress=False)


def test_cli_writes_pngs_and_a_manifest(tmp_path, capsys):
    out = tmp_path / "fractal_pngs"
    code = image_folders.cli(
        [
            "--kind",
            "fractal",
            "--count",
            "5",
            "--size",
            "128",
            "--out",
            str(out),
            "--seed",
            "4",
            "--no-progress",
        ]
    )
    assert code == 0 and "wrote 5 fractal images" in capsys.readouterr().out
    files = sorted(out.glob("*.png"))
    assert [f.name for f in files] == [f"{i:05d}.png" for i in range(5)]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] is True and manifest["count"] == 5 and manifest["side"] == 128
    assert np.array_equal(image_folders.load_image_folder(out), noise.fractal(5, 128, seed=4))


def test_cli_rejects_bad_arguments(tmp_path):
    with pytest.raises(SystemExit):
        image_folders.cli(["--kind", "clouds", "--count", "5", "--out", str(tmp_path)])
    with pytest.raises(SystemExit):
        image_folders.cli(
            ["--kind", "perlin", "--count", "0", "--out", str(tmp_path), "--no-progress"]
        )
    with pytest.raises(
        SystemExit
    ):  # periods that do not divide the side: refused before writing anything
        image_folders.cli(
            [
                "--kind",
                "fractal",
                "--count",
                "2",
                "--size",
                "100",
                "--out",
                str(tmp_path / "f"),
                "--no-progress",
            ]
        )
    assert not (tmp_path / "f").exists()


def test_cli_is_reachable_through_python_m_ptzlab(tmp_path):
    from ptzlab.cli import main

    assert (
        main(
            [
                "noise",
                "--kind",
                "gaussian",
                "--count",
                "2",
                "--size",
                "16",
                "--out",
                str(tmp_path),
                "--no-progress",
            ]
        )
        == 0
    )
    assert len(list(tmp_path.glob("*.png"))) == 2


def test_load_image_folder_errors_name_the_folder_or_file(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        image_folders.load_image_folder(tmp_path / "nowhere")
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("no images here")
    with pytest.raises(ValueError, match="empty.*holds no image files"):
        image_folders.load_image_folder(empty)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "a.png").write_bytes(b"not a png at all")
    with pytest.raises(ValueError, match="cannot read image file .*a.png"):
        image_folders.load_image_folder(broken)


def test_load_image_folder_shapes(tmp_path):
    rgb = np.zeros((40, 60, 3), np.uint8)
    rgb[..., 0] = 200  # red in RGB
    cv2.imwrite(str(tmp_path / "wide.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(tmp_path / "grey.png"), np.full((30, 30), 90, np.uint8))
    with pytest.raises(ValueError, match="not square"):
        image_folders.load_image_folder(tmp_path)
    images = image_folders.load_image_folder(tmp_path, size=16)
    assert images.shape == (2, 16, 16, 3) and images.dtype == np.uint8
    assert (images[0] == 90).all()  # grey.png (sorted first) became RGB
    assert (images[1, ..., 0] == 200).all() and (images[1, ..., 1:] == 0).all()  # RGB order kept


def test_small_sides_draw_only_the_octaves_that_fit():
    assert datasets.fitting_octaves(128) == (1, 2, 3, 4, 5)
    assert datasets.fitting_octaves(64) == (1, 2, 3, 4)
    assert datasets.fitting_octaves(100) == ()
    images = datasets.load("all_noise", 8, 64, seed=0, progress=False)
    assert images.shape == (8, 64, 64, 3)
    slot = datasets._slot_seed(0, 1, 4)
    assert np.array_equal(images[1::4], noise.fractal(2, 64, octaves=(1, 2, 3, 4), seed=slot))
    # at multiples of 128 the paper's settings are used unchanged
    assert np.array_equal(datasets.build_chunk("fractal", 0, 3, 128), noise.fractal(3, 128))
    with pytest.raises(ValueError, match="divide the side"):
        datasets.load("fractal", 2, 100, progress=False)


def test_grey_images_equal_channels_and_bad_input():
    from ptzlab.data.sets import grey_images

    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (3, 8, 8, 3), dtype=np.uint8)
    grey = grey_images(images)
    assert grey.shape == images.shape and grey.dtype == np.uint8
    assert (grey[..., 0] == grey[..., 1]).all() and (grey[..., 1] == grey[..., 2]).all()
    assert np.abs(grey[..., 0].astype(float) - images.astype(float).mean(-1)).max() <= 0.5
    with pytest.raises(ValueError, match="uint8"):
        grey_images(images.astype(np.float32))


# ----------------------------------------------------------------------------------- stale partial files
def _pid(alive: bool):
    import subprocess

    proc = subprocess.Popen(
        [sys.executable, "-c", "import time; time.sleep(60)" if alive else "pass"]
    )
    if not alive:
        proc.wait()
    return proc


def test_partials_of_killed_builds_are_removed_and_live_ones_kept(private_cache):
    folder = datasets.cache_path("gaussian", 4, 16, 0)
    folder.mkdir(parents=True)
    dead, live = _pid(False), _pid(True)
    try:
        stale = folder / f".images.{dead.pid}.partial.npy"
        stale_json = folder / f".manifest.json.{dead.pid}.tmp"
        running = folder / f".images.{live.pid}.partial.npy"
        for f in (stale, stale_json, running):
            f.write_bytes(b"half written")
        images = datasets.load("gaussian", 4, 16, 0, progress=False)
        assert images.shape == (4, 16, 16, 3)
        assert not stale.exists() and not stale_json.exists()
        assert running.exists()  # another process may still be writing it
        assert datasets.read_manifest(folder) is not None
    finally:
        live.kill()
        live.wait()


# ----------------------------------------------------------------------------------- manifests are the truth
def _write(folder, name, value=0, side=8):
    cv2.imwrite(str(folder / name), np.full((side, side, 3), value, np.uint8))


def test_load_image_folder_reads_exactly_the_files_its_manifest_lists(tmp_path):
    out = tmp_path / "set"
    image_folders.write_png_folder("gaussian", 3, 16, out, progress=False)
    _write(out, "99999.png", side=16)  # a file that is not part of the set
    images = image_folders.load_image_folder(out)
    assert np.array_equal(images, noise.gaussian(3, 16))
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["file_names"] == ["00000.png", "00001.png", "00002.png"]


def test_an_incomplete_manifest_is_refused(tmp_path):
    out = tmp_path / "set"
    image_folders.write_png_folder("gaussian", 3, 16, out, progress=False)
    manifest = json.loads((out / "manifest.json").read_text())
    (out / "manifest.json").write_text(json.dumps({**manifest, "complete": False}))
    with pytest.raises(
        ValueError, match=r"set' is incomplete: its manifest.json says complete=False"
    ):
        image_folders.load_image_folder(out)


def test_a_file_the_manifest_lists_must_exist(tmp_path):
    out = tmp_path / "set"
    image_folders.write_png_folder("gaussian", 3, 16, out, progress=False)
    (out / "00001.png").unlink()
    with pytest.raises(
        ValueError, match=r"1 file\(s\) its manifest.json lists are missing, e.g. '.*00001.png'"
    ):
        image_folders.load_image_folder(out)


def test_manifests_written_before_file_names_existed_still_list_their_files(tmp_path):
    out = tmp_path / "old"
    out.mkdir()
    for i in range(3):
        _write(out, f"{i:05d}.png", i)
    _write(out, "00007.png", 7)  # stale, beyond the count
    (out / "manifest.json").write_text(
        json.dumps({"count": 3, "files": "00000.png … 00002.png", "complete": True})
    )
    assert [int(img[0, 0, 0]) for img in image_folders.load_image_folder(out)] == [0, 1, 2]


def test_a_folder_without_a_manifest_is_read_whole(tmp_path):
    for name in ("b.png", "a.png"):
        _write(tmp_path, name, 5)
    assert image_folders.load_image_folder(tmp_path).shape == (2, 8, 8, 3)


def test_noise_out_replaces_an_earlier_set_and_removes_its_extra_files(tmp_path):
    out = tmp_path / "set"
    image_folders.write_png_folder("gaussian", 5, 16, out, progress=False)
    (out / "notes.txt").write_text("mine")
    assert (
        image_folders.cli(
            ["--kind", "perlin", "--count", "2", "--size", "16", "--out", str(out), "--no-progress"]
        )
        == 0
    )
    assert sorted(p.name for p in out.iterdir()) == [
        "00000.png",
        "00001.png",
        "manifest.json",
        "notes.txt",
    ]
    assert np.array_equal(image_folders.load_image_folder(out), noise.perlin(2, 16))


def test_noise_out_refuses_a_folder_of_somebody_elses_images(tmp_path, capsys):
    for name in ("00000.png", "holiday.png"):
        _write(tmp_path, name, 9)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    with pytest.raises(SystemExit) as exit_:
        image_folders.cli(
            [
                "--kind",
                "gaussian",
                "--count",
                "2",
                "--size",
                "16",
                "--out",
                str(tmp_path),
                "--no-progress",
            ]
        )
    assert exit_.value.code == 2
    assert "holds 2 image file(s) (e.g. '00000.png') and no manifest" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # nothing touched


def test_noise_out_refuses_images_its_manifest_does_not_list(tmp_path):
    out = tmp_path / "set"
    image_folders.write_png_folder("gaussian", 2, 16, out, progress=False)
    _write(out, "holiday.png")
    with pytest.raises(
        ValueError,
        match=r"1 image file\(s\) that its manifest does not list \(e.g. 'holiday.png'\)",
    ):
        image_folders.write_png_folder("gaussian", 2, 16, out, progress=False)
    assert (out / "holiday.png").exists()


def test_noise_out_paths_are_checked(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    for out, message in (
        (tmp_path / "file", "is a file, not a folder"),
        (tmp_path / "no" / "such" / "dir", "does not exist (create it, or pass --make-dirs"),
    ):
        with pytest.raises(SystemExit):
            image_folders.cli(
                [
                    "--kind",
                    "gaussian",
                    "--count",
                    "2",
                    "--size",
                    "16",
                    "--out",
                    str(out),
                    "--no-progress",
                ]
            )
        assert message in capsys.readouterr().err
    assert not (tmp_path / "no").exists()
    assert (
        image_folders.cli(
            [
                "--kind",
                "gaussian",
                "--count",
                "2",
                "--size",
                "16",
                "--out",
                str(tmp_path / "no" / "x"),
                "--make-dirs",
                "--no-progress",
            ]
        )
        == 0
    )
    assert len(image_folders.load_image_folder(tmp_path / "no" / "x")) == 2


def test_an_unknown_data_set_is_an_input_error():
    from ptzlab.base.inputs import InputError

    with pytest.raises(InputError, match="data set name must be one of"):
        datasets.load("nosuchset", 4, 16)


def test_room_sets_record_the_world_and_rebuild_in_another(monkeypatch):
    builds = []

    def room_views(split, count, size, seed):
        builds.append(split)
        return np.full((count, size, size, 3), 7, dtype=np.uint8)

    fake = types.ModuleType("ptzlab.world.views")
    fake.room_views = room_views
    monkeypatch.setitem(sys.modules, "ptzlab.world.views", fake)
    datasets.load("rooms_train", 2, 16, seed=5, progress=False)
    datasets.load("rooms_train", 2, 16, seed=5, progress=False)
    assert builds == ["train"]  # reused in the same world
    monkeypatch.setattr(cache, "_room_world", lambda: "another-world")
    datasets.load("rooms_train", 2, 16, seed=5, progress=False)
    assert builds == ["train", "train"]
    assert (
        datasets.read_manifest(datasets.cache_path("rooms_train", 2, 16, 5))["world"]
        == "another-world"
    )


def test_noise_rooms_pairs_are_cached_with_a_manifest_of_noise_textures(private_cache, monkeypatch):
    from ptzlab.data import pair_sets as pair_datasets

    monkeypatch.setattr(pair_datasets, "TRAIN_NOISE_ROOMS", 2)
    pairs = pair_sets.load_pairs("noise_rooms", 40, 16, seed=3)
    assert len(pairs) == 40 and pairs.current.shape == (40, 16, 16, 3) and pairs.overlap.any()
    folder = pair_datasets.pair_cache_path(
        "noise_rooms", 40, 16, 3, pair_datasets.DEFAULT_AWAY_SHARE
    )
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["complete"] and manifest["rooms"] == ["noise-train-0", "noise-train-1"]
    assert all(
        v.startswith("noise:") for room in manifest["textures"].values() for v in room.values()
    )
    calls = []
    monkeypatch.setattr(pair_datasets, "render_motion_pairs", lambda *a, **k: calls.append(a))
    again = pair_sets.load_pairs("noise_rooms", 40, 16, seed=3)  # from the cache: nothing rendered
    assert (
        calls == []
        and np.array_equal(again.goal, pairs.goal)
        and np.array_equal(again.ptz, pairs.ptz)
    )
    (folder / "pairs.npz").write_bytes(b"damaged")
    with pytest.raises(
        AttributeError
    ):  # the damaged file is not used: the set is rendered again (stubbed)
        pair_sets.load_pairs("noise_rooms", 40, 16, seed=3)
    assert len(calls) == 1
    with pytest.raises(
        ValueError, match="rendered pairs, not images: use ptzlab.data.pair_sets.load_pairs"
    ):
        datasets.load("rooms_motion", 4, 32)
    views = datasets.load(
        "noise_rooms", 4, 32, progress=False
    )  # the image set: views of noise rooms
    assert views.shape == (4, 32, 32, 3) and views.std() > 10
    with pytest.raises(ValueError, match="pair set name must be one of"):
        pair_sets.load_pairs("photos", 4, 16)
