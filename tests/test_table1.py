"""Table 1 command: rows, checkpoint reuse, merging of results, the JSON keys other code reads; bench train."""

import json
import types

import pytest
import torch

from ptzlab.base.runtime import assets_dir, use_channels_last
from ptzlab.paper import table1
from ptzlab.ptz.models import PTZEncoder, save_encoder
from ptzlab.ptz.presets import CLASSROOM, PRESETS
from ptzlab.training.config import RECIPE, recipe_with
from ptzlab.training.train import TrainConfig

KEYS = {
    "train",
    "domain",
    "overlap_iou",
    "nonoverlap_success",
    "in_domain",
    "train_seconds",
    "steps",
    "machine",
    "seed",
}


def test_rows_are_the_papers_and_ours():
    assert list(table1.ROWS) == [
        "shapes",
        "perlin",
        "fractal",
        "all_noise",
        "rooms",
        "rooms_no_nonoverlap",
        "fractal_no_curriculum",
        "gaussian",
        "dead_leaves",
        "spectral",
        "all_noise_wide_zoom",
        "all_noise_plus",
        "all_noise_tiled",
        "noise_rooms",
        "rooms_motion",
    ]
    assert table1.ROWS["rooms_no_nonoverlap"] == table1.RowSpec("rooms_train", nonoverlap=False)
    assert table1.ROWS["fractal_no_curriculum"].curriculum is False
    assert table1.ROWS["all_noise_wide_zoom"] == table1.RowSpec("all_noise", min_zoom=0.25)
    assert all(
        spec.min_zoom == 0.5 for row, spec in table1.ROWS.items() if row != "all_noise_wide_zoom"
    )
    # only the shipped all-noise encoder and its wider-data twin leave the recipe: they drop the stem's max-pool
    long_rows = ("all_noise", "all_noise_plus", "all_noise_tiled")
    assert all(table1.ROWS[row].recipe == (("stem_pool", False),) for row in long_rows)
    motion_rows = (
        "noise_rooms",
        "rooms_motion",
    )  # start from the all-noise encoder: its stem, a shorter stage 1
    assert all(
        table1.ROWS[row].recipe == table1.MOTION_RECIPE
        and ("stem_pool", False) in table1.MOTION_RECIPE
        for row in motion_rows
    )
    assert all(
        not spec.recipe for row, spec in table1.ROWS.items() if row not in long_rows + motion_rows
    )
    assert table1.ROWS["all_noise_plus"].data == "all_noise_plus"
    assert table1.ROWS["all_noise_tiled"].data == "all_noise_tiled"
    assert table1.expected_config("all_noise", CLASSROOM)["stem_pool"] is False
    # a motion row's file must carry the motion settings it was trained with, the reference row its world too
    noise_rooms = table1.expected_config("noise_rooms", CLASSROOM)
    assert (
        noise_rooms["init"] == "all_noise"
        and noise_rooms["train_data"] == "noise_rooms"
        and "world" not in noise_rooms
    )
    assert table1.expected_config("rooms_motion", CLASSROOM)["world"] == table1.world_fingerprint()


def test_only_the_wide_zoom_row_asks_its_checkpoint_for_a_min_zoom():
    # files written before min_zoom existed (all at the protocol's 0.5) still match their rows
    assert "min_zoom" not in table1.expected_config("all_noise", CLASSROOM)
    assert table1.expected_config("all_noise_wide_zoom", CLASSROOM)["min_zoom"] == 0.25


def test_the_recipe_is_the_classroom_preset_and_the_train_config_defaults():
    defaults = TrainConfig()
    assert {key: getattr(defaults, key) for key in RECIPE} == RECIPE
    assert (
        (RECIPE["width"], RECIPE["batch_size"])
        == (CLASSROOM.width, CLASSROOM.batch_size)
        == (16, 64)
    )
    assert defaults.crop_size == CLASSROOM.crop_size and PRESETS["classroom"] is CLASSROOM
    # the options tried and not adopted are no recipe entries, and cannot be set
    for retired in (
        "lr_schedule",
        "norm",
        "input_norm",
        "head",
        "ema_decay",
        "in_view_prob",
        "coordconv",
    ):
        assert retired not in RECIPE
        with pytest.raises(ValueError, match=retired):
            recipe_with({retired: "1"})


@pytest.mark.parametrize("row", list(table1.ROWS))
def test_every_shipped_encoder_is_reused_by_its_row(row, monkeypatch):
    """What ``python -m ptzlab table1`` (under the test flag too) decides for each shipped file: reuse it."""
    monkeypatch.setenv("PTZLAB_TEST", "1")
    path = table1.weights_path(row)
    if not path.exists():
        pytest.skip(f"{path} not shipped")
    assert table1.matching_checkpoint(
        path, table1.expected_config(row, CLASSROOM, table1.row_recipe(row))
    ) == (True, "")


def test_a_shipped_row_is_not_retrained(monkeypatch, tmp_path):
    monkeypatch.setenv("PTZLAB_TEST", "1")
    monkeypatch.setattr(
        table1, "train_row", lambda *a, **k: pytest.fail("a shipped row was retrained")
    )
    monkeypatch.setattr(
        table1,
        "evaluate_row",
        lambda *a, **k: {"photos": "skipped", "rooms": "skipped", "in_domain": "skipped"},
    )
    assert (
        table1.run_table1(["fractal"], out_dir=tmp_path, weights_dir=assets_dir() / "weights") == []
    )


@pytest.mark.parametrize(
    "key, value",
    [
        ("head", "flatten"),
        ("norm", "group"),
        ("lr_schedule", "cosine"),
        ("ema_decay", 0.999),
        ("in_view_prob", 0.35),
    ],
)
def test_a_file_of_a_retired_option_is_trained_again(tmp_path, key, value):
    path = tmp_path / "ptz_fractal.pt"
    exp = table1.expected_config("fractal", CLASSROOM)
    meta = {k: v for k, v in exp.items() if k not in ("width", "crop_size")}
    save_encoder(PTZEncoder(width=exp["width"], crop_size=64), path, **meta)
    assert table1.matching_checkpoint(path, exp) == (True, "")
    ckpt = torch.load(path, weights_only=True)
    ckpt["config"][key] = value
    torch.save(ckpt, path)
    ok, why = table1.matching_checkpoint(path, exp)
    assert not ok and f"{key}={value!r}" in why


def test_merge_keeps_other_rows_and_replaces_rerun_ones():
    old = [
        {"train": "fractal", "domain": "photos", "v": 1},
        {"train": "shapes", "domain": "rooms", "v": 2},
        {"train": "shapes", "domain": "photos", "v": 3},
    ]
    new = [{"train": "fractal", "domain": "photos", "v": 9}]
    merged = table1.merge_rows(old, new)
    assert [(r["train"], r["domain"], r["v"]) for r in merged] == [
        ("shapes", "photos", 3),
        ("shapes", "rooms", 2),
        ("fractal", "photos", 9),
    ]


def test_matching_checkpoint_checks_config(tmp_path):
    path = tmp_path / "ptz_fractal.pt"
    assert table1.matching_checkpoint(path, {})[0] is False
    exp = table1.expected_config("fractal", CLASSROOM)
    meta = {k: v for k, v in exp.items() if k not in ("width", "crop_size")}
    save_encoder(PTZEncoder(width=exp["width"], crop_size=64), path, **meta)
    assert table1.matching_checkpoint(path, exp) == (True, "")
    ok, why = table1.matching_checkpoint(
        path, table1.expected_config("fractal_no_curriculum", CLASSROOM)
    )
    assert not ok and "curriculum" in why or "table1_row" in why
    path.write_text("junk")
    ok, why = table1.matching_checkpoint(path, exp)
    assert not ok and "ptz_fractal.pt" in why


def test_unknown_row_is_rejected(tmp_path):
    with pytest.raises(ValueError, match="unknown Table 1 rows"):
        table1.run_table1(["noise"], out_dir=tmp_path)


def test_tiny_run_writes_json_and_markdown_then_reuses_weights(tmp_path):
    w, r = tmp_path / "w", tmp_path / "r"
    args = [
        "--rows",
        "gaussian",
        "--weights-dir",
        str(w),
        "--out-dir",
        str(r),
        "--no-progress",
        "--minutes-per-row",
        "0.01",
        "--cpu",
    ]
    assert table1.cli(args) == 0
    data = json.loads((r / "table1.json").read_text())
    rows = data["rows"]
    assert {row["domain"] for row in rows} <= {"photos", "rooms"} and rows
    for row in rows:
        assert KEYS <= set(row)
        assert row["train"] == "gaussian"
        for key in ("overlap_iou", "nonoverlap_success"):
            mean, std = row[key]
            assert 0.0 <= mean <= 1.0 and std >= 0.0
        assert set(row["in_domain"]) == {"overlap_iou", "nonoverlap_success"}
        assert set(row["in_domain_grey"]) == {"overlap_iou", "nonoverlap_success"}
        tta = row["tta"]  # the same pairs, answers pooled over the 8 symmetries (table1.TTA_VIEWS)
        assert tta["views"] == table1.TTA_VIEWS == 8 and tta["nonoverlap_share"] == 0.3
        assert all(0.0 <= tta[key][0] <= 1.0 for key in ("overlap_iou", "nonoverlap_success"))
    assert (w / "ptz_gaussian.pt").exists()
    md = (r / "table1.md").read_text()
    assert "Gaussian" in md and "photos" in md and "pooled views" in md
    assert f"{100 * rows[0]['tta']['overlap_iou'][0]:.1f} / " in md
    stamp = (w / "ptz_gaussian.pt").stat().st_mtime_ns
    # second run: loads the matching checkpoint instead of training again, and merges
    (r / "table1.json").write_text(
        json.dumps(
            {
                "rows": rows
                + [
                    {
                        "train": "shapes",
                        "domain": "photos",
                        "overlap_iou": [0.5, 0.0],
                        "nonoverlap_success": [0.5, 0.0],
                    }
                ]
            }
        )
    )
    assert table1.cli(args) == 0
    assert (w / "ptz_gaussian.pt").stat().st_mtime_ns == stamp
    trains = [row["train"] for row in json.loads((r / "table1.json").read_text())["rows"]]
    assert trains.count("shapes") == 1 and trains.count("gaussian") == len(rows)


def test_bench_train_records(monkeypatch):
    from ptzlab.bench import train as bench_train

    recs = bench_train.run(types.SimpleNamespace(seconds=0.5, extra=["--threads", "1"]))
    names = [r["name"] for r in recs]
    expected = [
        "train/5min",
        "train/15min",
        "train/throughput/classroom",
        "train/throughput/paper",
        "train/throughput/table1_recipe",
    ]
    if use_channels_last(
        "cpu"
    ):  # what the memory format buys, measured only where training uses it
        expected.append("train/throughput/channels_last")
    assert names == expected
    for rec in recs:
        assert rec["value"] > 0 and {"unit", "baseline", "ratio"} <= set(rec)
    assert 0 <= recs[0]["nonoverlap_success"][0] <= 1
    for rec in recs[
        :2
    ]:  # ... and each trained encoder is also scored with 8 pooled views, on the same pairs
        assert rec["tta"]["views"] == 8
        assert all(0 <= rec["tta"][key][0] <= 1 for key in ("overlap_iou", "nonoverlap_success"))
    # the time-to-accuracy runs and the recipe's throughput use the shipped all-noise row's recipe (its stem)
    recipe = table1.row_recipe("all_noise")
    assert recs[0]["config"] == recipe and recs[1]["config"] == recipe
    assert (recs[0]["row"], recs[0]["data"]) == ("all_noise", "all_noise")
    assert (
        recs[4]["stem_pool"] == recipe.get("stem_pool", True)
        and recs[4]["width"] == recipe["width"]
    )
    # the classroom record keeps the width and batch it was always measured at (not the preset's 16 / 64)
    assert (recs[2]["width"], recs[2]["batch_size"], recs[2]["stem_pool"]) == (32, 128, True)
    assert (recs[3]["width"], recs[3]["batch_size"]) == (64, 512)
    for rec in recs[2:5]:  # throughput: the fp32 step of the same process is the baseline
        assert rec["baseline_precision"] == "fp32" and rec["precision"] in ("fp32", "bf16")
        assert rec["baseline"] > 0 and rec["ratio"] == pytest.approx(rec["value"] / rec["baseline"])
    for rec in recs[5:]:  # channels-last: the contiguous step at the same precision is the baseline
        assert rec["baseline_memory_format"] == "contiguous" and rec["precision"] in (
            "fp32",
            "bf16",
        )
        assert rec["baseline"] > 0 and rec["ratio"] == pytest.approx(rec["value"] / rec["baseline"])


def test_bench_train_row_picks_the_recipe_and_the_training_data(monkeypatch):
    from ptzlab.bench import train as bench_train

    calls = []

    def fake_time_to_accuracy(seconds, recipe, num_images, **kwargs):
        calls.append((recipe, kwargs["data"]))
        return {"overlap_iou": [0.5, 0.0], "nonoverlap_success": [0.5, 0.0]}

    monkeypatch.setattr(bench_train, "time_to_accuracy", fake_time_to_accuracy)
    monkeypatch.setattr(bench_train, "throughput", lambda *a, **k: 1.0)
    recs = bench_train.run(types.SimpleNamespace(seconds=0.5, extra=["--row", "all_noise_plus"]))
    assert calls == [(table1.row_recipe("all_noise_plus"), "all_noise_plus")] * 2
    assert [(r["row"], r["data"]) for r in recs[:2]] == [("all_noise_plus", "all_noise_plus")] * 2
    with pytest.raises(SystemExit):
        bench_train.run(types.SimpleNamespace(seconds=0.5, extra=["--row", "fractal"]))


def test_recipe_overrides_are_typed_and_checked():
    recipe = recipe_with({"width": "32", "stem_pool": "0", "lr": "3e-4"})
    assert (
        recipe["width"] == 32
        and recipe["stem_pool"] is False
        and recipe["lr"] == pytest.approx(3e-4)
    )
    assert recipe_with() == RECIPE and recipe_with() is not RECIPE
    for bad, match in [
        ({"width": "wide"}, "width='wide' is not a int"),
        ({"stem_pool": "maybe"}, "not a bool"),
        ({"data": "photos"}, "cannot override 'data'"),
        ({"no_such": 1}, "cannot override 'no_such'"),
    ]:
        with pytest.raises(ValueError, match=match):
            recipe_with(bad)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--rows", "gaussian", "--set", "width"], "--set needs KEY=VALUE, got ['width']"),
        (
            ["--rows", "gaussian", "--set", "width=wide"],
            "--set: recipe entry width='wide' is not a int",
        ),
        (["--rows", "nosuch"], "argument --rows: invalid choice: 'nosuch'"),
        (["--preset", "huge"], "argument --preset: invalid choice: 'huge'"),
        (
            ["--minutes-per-row", "-1"],
            "argument --minutes-per-row: expected a number in (0, 10080]",
        ),
        (["--num-images", "0"], "argument --num-images: expected an integer in [1, 10000000]"),
        (["--threads", "0"], "argument --threads: expected an integer in [1, 1024]"),
    ],
)
def test_bad_arguments_are_one_line_errors_before_any_work(argv, message, capsys, monkeypatch):
    monkeypatch.setattr(table1, "run_table1", lambda *a, **k: pytest.fail("ran before the check"))
    with pytest.raises(SystemExit) as exit_:
        table1.cli(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and message in err and "Traceback" not in err


def test_unwritable_folders_are_refused_before_any_work(tmp_path, capsys, monkeypatch):
    from ptzlab.cli import main

    monkeypatch.setattr(table1, "run_table1", lambda *a, **k: pytest.fail("ran before the check"))
    (tmp_path / "file").write_text("x")
    for flag, folder, message in (
        ("--out-dir", tmp_path / "file", "is a file, not a folder"),
        ("--weights-dir", tmp_path / "no" / "w", "does not exist"),
    ):
        assert main(["table1", "--rows", "gaussian", flag, str(folder)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert (
            len(err) == 1
            and err[0].startswith(f"python -m ptzlab table1: error: {flag}")
            and message in err[0]
        )
    assert not (tmp_path / "no").exists()


def test_an_overridden_recipe_trains_its_architecture_and_the_default_recipe_refuses_that_file(
    tmp_path,
):
    w, r = tmp_path / "w", tmp_path / "r"
    args = [
        "--rows",
        "gaussian",
        "--weights-dir",
        str(w),
        "--out-dir",
        str(r),
        "--no-progress",
        "--minutes-per-row",
        "0.01",
        "--cpu",
        "--set",
        "stem_pool=0",
        "--set",
        "width=8",
    ]
    assert table1.cli(args) == 0
    config = torch.load(w / "ptz_gaussian.pt", weights_only=True)["config"]
    assert config["stem_pool"] is False and config["width"] == 8
    assert table1.matching_checkpoint(
        w / "ptz_gaussian.pt",
        table1.expected_config(
            "gaussian", CLASSROOM, recipe_with({"stem_pool": False, "width": 8})
        ),
    )[0]
    ok, why = table1.matching_checkpoint(
        w / "ptz_gaussian.pt", table1.expected_config("gaussian", CLASSROOM)
    )
    assert not ok and "width=8" in why


def test_a_rows_own_recipe_entries_sit_between_the_recipe_and_the_overrides(monkeypatch):
    monkeypatch.setitem(
        table1.ROWS, "gaussian", table1.RowSpec("gaussian", recipe=(("stem_pool", False),))
    )
    assert table1.row_recipe("gaussian")["stem_pool"] is False
    assert table1.row_recipe("gaussian")["width"] == RECIPE["width"]
    assert table1.expected_config("gaussian", CLASSROOM)["stem_pool"] is False
    assert table1.row_recipe("gaussian", {"stem_pool": "1"})["stem_pool"] is True
    assert "stem_pool" not in table1.expected_config(
        "fractal", CLASSROOM
    )  # other rows: RECIPE as it is


def test_rooms_results_and_room_trained_encoders_record_the_world(monkeypatch, tmp_path):
    from ptzlab.ptz.models import ARCH_KEYS, PTZEncoder, save_encoder
    from ptzlab.world import rooms

    today = rooms.world_fingerprint()
    assert table1.expected_config("rooms", CLASSROOM)["world"] == today  # trained on room views
    assert "world" not in table1.expected_config(
        "all_noise", CLASSROOM
    )  # noise rows: not world-dependent
    path = tmp_path / "ptz_rooms.pt"
    meta = {
        k: v for k, v in table1.expected_config("rooms", CLASSROOM).items() if k not in ARCH_KEYS
    }
    save_encoder(PTZEncoder(width=4, crop_size=64), path, **meta)
    only_meta = lambda: {
        k: v for k, v in table1.expected_config("rooms", CLASSROOM).items() if k in meta
    }
    assert table1.matching_checkpoint(path, only_meta())[0]
    monkeypatch.setattr(table1, "world_fingerprint", lambda: "another-world")
    ok, why = table1.matching_checkpoint(path, only_meta())
    assert not ok and "world" in why  # the world changed: the row retrains
    rows = [
        {"train": "all_noise", "domain": "rooms", "world": today},
        {"train": "fractal", "domain": "photos"},
        {"train": "shapes", "domain": "rooms"},
    ]
    assert table1.stale_rooms_rows(rows) == ["all_noise", "shapes"]


def test_rooms_only_re_evaluates_just_the_rooms_column_of_reused_encoders(monkeypatch, tmp_path):
    from ptzlab.world import rooms

    score = {"overlap_iou": [0.5, 0.0], "nonoverlap_success": [0.5, 0.0]}
    calls = []

    def fake_evaluate_row(model, row, preset, eval_images, domains=table1.EVAL_DOMAINS, **kw):
        calls.append(tuple(domains))
        out = {d: dict(score) for d in domains}
        if "in_domain" in domains:
            out["in_domain_grey"] = dict(score)
        return out

    monkeypatch.setattr(table1, "evaluate_row", fake_evaluate_row)
    recorded = {"overlap_iou": [0.9, 0.0], "nonoverlap_success": [0.9, 0.0]}
    old = [
        {
            "train": "fractal",
            "domain": d,
            "world": "another-world",
            "in_domain": recorded,
            "in_domain_grey": recorded,
            **score,
        }
        for d in ("photos", "rooms")
    ]
    (tmp_path / "table1.json").write_text(json.dumps({"rows": old}))
    new = table1.run_table1(
        ["fractal"],
        out_dir=tmp_path,
        weights_dir=assets_dir() / "weights",
        rooms_only=True,
        tta_views=0,
    )
    assert calls == [("rooms",)]
    assert [(r["domain"], r["world"], r["in_domain"]) for r in new] == [
        ("rooms", rooms.world_fingerprint(), recorded)
    ]
    kept = json.loads((tmp_path / "table1.json").read_text())["rows"]
    assert {(r["domain"], r.get("world")) for r in kept} == {
        ("photos", "another-world"),
        ("rooms", rooms.world_fingerprint()),
    }
    table1.run_table1(
        ["fractal"], out_dir=tmp_path, weights_dir=assets_dir() / "weights", tta_views=0
    )
    assert calls[-1] == table1.EVAL_DOMAINS  # without the flag: every domain
