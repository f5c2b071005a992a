"""Figure 4's ``*_long`` rows: the stop rule on validation success, its curve, the pause, the learning-rate choice."""

import json

import pytest
import torch
from test_fig4 import tiny_exploration
from test_policy import fake_data, tiny_encoder

from ptzlab.navigation.policy import PTZPolicy, load_policy
from ptzlab.navigation.training import PolicyTrainConfig, train_policy
from ptzlab.paper.fig4 import driver as fig4
from ptzlab.paper.fig4 import long as fig4_long
from ptzlab.training.loop import read_training_state


def scripted(successes):
    """A ``success_fn`` returning ``successes`` in turn (and counting its calls)."""
    calls = []

    def measure(policy):
        calls.append(policy.training)
        return {"success": successes[len(calls) - 1], "mode": "scripted"}

    measure.calls = calls
    return measure


def fresh():
    torch.manual_seed(0)
    return PTZPolicy(tiny_encoder(), hidden_size=8)


CFG = dict(max_len=1, epochs=20, batch_size=8, val_samples=16, success={"patience": 3})


def test_training_stops_when_validation_success_has_not_risen_for_the_patience():
    fn = scripted([0.1, 0.3, 0.3, 0.2, 0.25, 0.9, 0.9])
    info = train_policy(
        fresh(), fake_data(), PolicyTrainConfig(**CFG), device="cpu", progress=False, success_fn=fn
    )
    # 0.3 at the 2nd validation; 0.3, 0.2, 0.25 do not rise above it: stop after the 5th (0.9 never measured)
    assert info["stopped"] == "success_plateau" and len(info["history"]) == 5 and len(fn.calls) == 5
    assert [h["val_success"] for h in info["history"]] == [0.1, 0.3, 0.3, 0.2, 0.25]
    assert (
        info["best_index"] == 2 and info["best_val_success"] == 0.3
    )  # the first to reach the best is kept
    assert info["best_step"] == info["history"][1]["step"]
    assert all(h["val_success_detail"] == {"mode": "scripted"} for h in info["history"])
    assert not any(fn.calls)  # measured in eval mode
    # a rise resets the count: patience 3 is not reached before the cap
    fn = scripted([0.1, 0.2, 0.2, 0.2, 0.3, 0.3, 0.3, 0.4])
    info = train_policy(
        fresh(),
        fake_data(),
        PolicyTrainConfig(**{**CFG, "epochs": 8}),
        device="cpu",
        progress=False,
        success_fn=fn,
    )
    assert (
        info["stopped"] == "epochs" and info["best_val_success"] == 0.4 and info["best_index"] == 8
    )


def test_a_windowed_rule_is_not_stopped_by_one_lucky_validation():
    """On 60 episodes one validation's success is noisy: a rule on single validations stops after a lucky
    high; the mean of the last three goes on while the trend rises and keeps the weights at its best."""
    successes = [0.2, 0.9, 0.2, 0.6, 0.7, 0.7, 0.7, 0.3, 0.3, 0.3, 0.3, 0.3]
    single = train_policy(
        fresh(),
        fake_data(),
        PolicyTrainConfig(**CFG),
        device="cpu",
        progress=False,
        success_fn=scripted(successes),
    )
    assert (
        single["stopped"] == "success_plateau"
        and len(single["history"]) == 5
        and single["best_index"] == 2
    )
    cfg = PolicyTrainConfig(**{**CFG, "success": {"patience": 3, "window": 3}})
    windowed = train_policy(
        fresh(), fake_data(), cfg, device="cpu", progress=False, success_fn=scripted(successes)
    )
    means = [h["val_success_mean"] for h in windowed["history"]]
    assert means == pytest.approx(
        [0.2, 0.55, 0.4333, 0.5667, 0.5, 0.6667, 0.7, 0.5667, 0.4333, 0.3], abs=1e-3
    )
    assert windowed["stopped"] == "success_plateau" and windowed["best_index"] == 7
    assert windowed["best_val_success"] == pytest.approx(0.7)


def test_the_kept_weights_are_those_of_the_best_success_not_the_lowest_loss():
    fn = scripted([0.5, 0.1, 0.1, 0.1])
    policy = fresh()
    info = train_policy(
        policy,
        fake_data(),
        PolicyTrainConfig(**{**CFG, "lr": 1e-2}),
        device="cpu",
        progress=False,
        success_fn=fn,
    )
    assert info["best_index"] == 1 and info["stopped"] == "success_plateau"
    first = info["history"][0]["val_loss"]
    again = train_policy(
        policy,
        fake_data(),
        PolicyTrainConfig(max_len=1, epochs=1, batch_size=8, val_samples=16, lr=1e-12),
        device="cpu",
        progress=False,
    )
    assert again["history"][0]["val_loss"] == pytest.approx(first, rel=1e-3)


def test_the_success_rule_is_checked_and_left_out_of_records_when_off():
    with pytest.raises(ValueError, match="patience"):
        PolicyTrainConfig(success={"patience": 3}, patience=6).validate()
    for bad in (
        {"patience": 0},
        {"patience": True},
        {"patience": 2, "every": 3},
        [3],
        {"window": 3},
        {"patience": 2, "window": 0},
    ):
        with pytest.raises(ValueError, match="success must be"):
            PolicyTrainConfig(success=bad).validate()
    assert "success" not in PolicyTrainConfig().recipe()
    assert PolicyTrainConfig(success={"patience": 3}).recipe()["success"] == {"patience": 3}
    with pytest.raises(ValueError, match="success_fn"):
        train_policy(fresh(), fake_data(), PolicyTrainConfig(**CFG), device="cpu", progress=False)
    with pytest.raises(ValueError, match="outside"):
        train_policy(
            fresh(),
            fake_data(),
            PolicyTrainConfig(**CFG),
            device="cpu",
            progress=False,
            success_fn=lambda p: {"success": 1.5},
        )


def test_the_curve_is_in_the_training_state_and_a_paused_run_goes_on_as_an_uninterrupted_one(
    tmp_path,
):
    successes = [0.1, 0.2, 0.3, 0.3, 0.4, 0.4, 0.4, 0.4, 0.4]
    cfg = PolicyTrainConfig(**{**CFG, "epochs": 6, "max_len": 3, "val_every": 0.5})
    full = train_policy(
        fresh(), fake_data(), cfg, device="cpu", progress=False, success_fn=scripted(successes)
    )
    ck = tmp_path / "state.pt"
    paused = train_policy(
        fresh(),
        fake_data(),
        cfg,
        checkpoint=ck,
        device="cpu",
        progress=False,
        success_fn=scripted(successes),
        until_epoch=1.5,
    )
    assert (
        paused["stopped"] == "paused"
        and paused["epochs_done"] == 1.5
        and len(paused["history"]) == 3
    )
    state = read_training_state(ck, "policy_train_state")
    assert [h["val_success"] for h in state["history"]] == [0.1, 0.2, 0.3]
    assert state["stopped"] is None and state["success_plateau"]["bad"] == 0
    resumed = train_policy(
        fresh(),
        fake_data(),
        cfg,
        checkpoint=ck,
        device="cpu",
        progress=False,
        success_fn=scripted(successes[3:]),
    )
    assert resumed["stopped"] == full["stopped"] == "success_plateau"
    assert [h["val_success"] for h in resumed["history"]] == [
        h["val_success"] for h in full["history"]
    ]
    for a, b in zip(full["history"], resumed["history"]):
        assert a["val_loss"] == pytest.approx(b["val_loss"], rel=1e-5) and a["step"] == b["step"]
    assert fig4_long.curve(resumed["history"])[2] == {
        k: resumed["history"][2][k]
        for k in ("step", "epoch", "train_loss", "val_loss", "val_success", "val_success_mean")
    }


def test_long_rows_are_registered_beside_todays_rows():
    long = [s for s in fig4_long.long_specs()]
    specs = {s.name: s for s in fig4.select_specs([*(s.name for s in long), "30k_lstm_5"])}
    whole = {
        s.name for s in fig4.select_specs()
    }  # a run of the whole figure: hours each, so only when named
    assert whole and not any(s.name in whole for s in long) and "30k_lstm_5" in whole
    assert len(long) == 10 and all(s.encoder is None and s.name in specs for s in long)
    assert {s.name for s in long if s.panel == "a"} == {
        "30k_lstm_5_long",
        "60k_lstm_5_long",
        "30k_lstm_15_long",
        "60k_lstm_15_long",
        "60k_lstm_1_long",
    }
    assert all(
        s.name.removesuffix("_long") in whole for s in long
    )  # the paper-recipe rows stay beside them
    cfg = fig4_long.long_config(fig4.train_config(specs["30k_lstm_5"], fig4.Fig4Budget(), 0), 3e-4)
    paper = fig4.train_config(specs["30k_lstm_5"], fig4.Fig4Budget(), 0)
    assert cfg.lr == 3e-4 and cfg.patience is None and cfg.max_seconds is None and cfg.success
    assert (cfg.batch_size, cfg.samples_per_epoch) == (paper.batch_size, paper.samples_per_epoch)
    today = {
        "name": "30k_lstm_5",
        "action_selection": {"chosen": "sample", "validation": {"sample": {"success": 0.6}}},
    }
    assert fig4_long.reference_successes({"policies": [today]}) == {
        fig4_long.LR_PANEL: {"30k_lstm_5, stopped on the loss": 0.6}
    }
    search = dict(today, name="60k_lstm_1_search")
    grouped = fig4_long.reference_successes(
        {"policies": [today, search, {"name": "60k_lstm_1_search_long"}]}
    )  # a family's panel holds the loss-stopped row of each of its long rows
    assert grouped["60k_lstm_1"] == {"60k_lstm_1_search, stopped on the loss": 0.6}
    assert fig4_long.family("60k_lstm_15_search_long") == "60k_lstm_15"


def test_the_learning_rate_is_chosen_on_validation_success_and_the_winner_trains_on(
    tmp_path, monkeypatch
):
    monkeypatch.setattr(fig4_long, "LR_GRID", (1e-3, 3e-2))
    data = tiny_exploration()
    b = fig4.Fig4Budget(
        e2e_width=2,
        e2e_samples=64,
        e2e_epochs=1,
        e2e_pairs_per_batch=16,
        episodes_per_room=1,
        val_samples=16,
        val_episodes_per_room=1,
    )
    kw = dict(
        only=["30k_lstm_5_long"],
        results_path=tmp_path / "fig4.json",
        policies_dir=tmp_path / "pol",
        work_dir=tmp_path / "w",
        budget_override=b,
        load_data=lambda name: data,
        progress=False,
        plots=False,
    )
    logs = []
    out = fig4.run_fig4(log=logs.append, **kw)
    choice = json.loads((tmp_path / "e2e_lr_choice.json").read_text())
    assert [c["lr"] for c in choice["candidates"]] == [1e-3, 3e-2] and choice["chosen"] in (
        1e-3,
        3e-2,
    )
    best = max(choice["candidates"], key=lambda c: (c["best_val_success"], -c["best_step"]))
    assert choice["chosen"] == best["lr"]
    lb = fig4_long.long_budget()
    for c in choice["candidates"]:  # paused at the first validation at or past the choice's budget
        assert (
            c["stopped"] in ("paused", "success_plateau")
            and c["epochs"] < lb.lr_choice_epochs + lb.val_every
        )
        assert all(0 <= p["val_success"] <= 1 and p["val_loss"] > 0 for p in c["curve"])
    (row,) = out["policies"]
    assert row["name"] == "30k_lstm_5_long" and row["train"]["config"]["lr"] == choice["chosen"]
    assert row["provenance"]["recipe"]["train"]["success"] == {
        "patience": lb.patience,
        "window": lb.window,
    }
    curve = row["train"]["curve"]
    assert curve[: len(best["curve"])] == best["curve"]  # the winner's state went on
    assert row["train"]["best_val_success"] == max(p["val_success_mean"] for p in curve)
    assert row["stopped"] in ("success_plateau", "epochs")
    state = tmp_path / "pol" / "training" / f"30k_lstm_5_long.lr-{choice['chosen']:g}.state.pt"
    assert state.is_file() and len(
        read_training_state(state, "policy_train_state")["history"]
    ) == len(curve)
    assert (
        load_policy(tmp_path / "pol" / "30k_lstm_5_long.pt", device="cpu").meta["train"]["curve"]
        == curve
    )
    table = fig4_long.long_table(out)  # the long row beside the paper-recipe row (absent here)
    assert table.splitlines()[2].startswith(f"| 30k_lstm_5 | - | {row['success']:.2f} [")
    assert "End-to-end rows trained until" in fig4_long.long_text(
        out
    ) and "none yet" in fig4_long.long_text({})
    assert (
        f"| {choice['chosen']:g} (chosen) | {best['best_val_success']:.3f} |"
        in fig4_long.lr_choice_table(choice)
    )
    from ptzlab.paper.plots import plot_fig4

    drawn = plot_fig4(out, tmp_path)  # the learning curves of the candidates and the long row
    assert tmp_path / "fig4_e2e_learning_curves.png" in drawn
    panels = fig4_long.learning_curves(out, choice)
    assert set(panels) == {fig4_long.LR_PANEL, "30k_lstm_5"}
    assert set(panels[fig4_long.LR_PANEL]) == {f"lr {c['lr']:g}" for c in choice["candidates"]}
    assert set(panels["30k_lstm_5"]) == {f"30k_lstm_5_long (lr {choice['chosen']:g})"}
    # a second run finds the choice and the row done
    logs.clear()
    again = fig4.run_fig4(log=logs.append, **kw)
    assert again["policies"] == out["policies"] and not any("candidate" in m for m in logs)


def test_a_malformed_choice_file_is_one_line_naming_it(tmp_path):
    from ptzlab.base.inputs import InputError

    bad = tmp_path / "e2e_lr_choice.json"
    bad.write_text(json.dumps({"candidates": [], "chosen": 0.5}))
    with pytest.raises(InputError, match="chose lr 0.5"):
        fig4_long.read_lr_choice(bad)
    bad.write_text("{")
    with pytest.raises(InputError, match="not a JSON file"):
        fig4_long.read_lr_choice(bad)
    assert fig4_long.read_lr_choice(tmp_path / "missing.json") == {}


def test_a_search_long_row_takes_the_share_its_search_row_chose(tmp_path):
    from ptzlab.base.inputs import InputError
    from ptzlab.navigation.policy import EndToEndPolicy, save_policy
    from ptzlab.paper.results import PolicySpec

    spec = PolicySpec("30k_lstm_5_search_long", None, "30k", 5, "c")
    with pytest.raises(InputError, match="fig4 --only 30k_lstm_5_search"):
        fig4_long.long_search_settings(spec, tmp_path)
    chosen = {"label": "turn_left", "share": 0.3, "pool": 2048}
    save_policy(
        EndToEndPolicy(width=2, crop_size=16),
        tmp_path / "30k_lstm_5_search.pt",
        search={"chosen": chosen},
    )
    assert fig4_long.long_search_settings(spec, tmp_path) == chosen
    assert (
        fig4_long.long_search_settings(PolicySpec("30k_lstm_5_long", None, "30k", 5, "a"), tmp_path)
        is None
    )
    record = {
        "name": spec.name,
        "data": "30k",
        "encoder": None,
        "max_len": 5,
        "train": {"config": {"search": chosen}},
    }
    from ptzlab.paper.fig4.report import _search_choice

    assert _search_choice(record) == "turn_left, 0.3"


def test_results_md_states_the_learning_rate_choice_as_its_file_records_it():
    from ptzlab.base.runtime import assets_dir, repo_root

    choice = fig4_long.read_lr_choice(assets_dir() / "results" / fig4_long.LR_CHOICE_FILE)
    text = (repo_root() / "docs" / "results.md").read_text()
    header = fig4_long.lr_choice_table({}).splitlines()[0]
    if not choice.get("candidates"):
        assert header not in text  # no table without the file's numbers
    else:
        assert fig4_long.lr_choice_table(choice) in text


def test_a_second_process_does_not_make_the_same_choice(tmp_path):
    from types import SimpleNamespace

    from ptzlab.base.output_files import OutputBusy, output_lock
    from ptzlab.paper.results import PolicySpec

    run = SimpleNamespace(
        specs=[PolicySpec("30k_lstm_5_long", None, "30k", 5, "a")],
        results_path=tmp_path / "fig4.json",
    )
    with output_lock(
        tmp_path / "e2e_lr_choice.json", "another run's choice"
    ):  # as another process would hold it
        with pytest.raises(OutputBusy):
            fig4_long.ensure_lr_choice(run)
    run.specs = [PolicySpec("30k_lstm_5", None, "30k", 5, "a")]
    fig4_long.ensure_lr_choice(run)  # no *_long row selected: nothing to choose, nothing locked


def test_a_candidate_is_recorded_within_the_choice_budget_even_after_its_row_trained_on():
    point = lambda step, epoch, mean: {
        "step": step,
        "epoch": epoch,
        "train_loss": 1.0,
        "val_loss": 1.0 - mean,
        "val_success": mean,
        "val_success_mean": mean,
    }
    curve = [point(10, 0.5, 0.2), point(20, 1.0, 0.5), point(30, 1.5, 0.5), point(40, 2.0, 0.9)]
    info = {"curve": curve, "seconds": 5.0, "stopped": "success_plateau"}
    within = fig4_long.candidate_record(1e-3, {}, info, until_epoch=1.2)
    assert (
        within["curve"] == curve[:3] and within["stopped"] == "paused" and within["epochs"] == 1.5
    )
    assert (within["best_step"], within["best_val_success"], within["best_val_loss"]) == (
        20,
        0.5,
        0.5,
    )
    whole = fig4_long.candidate_record(1e-3, {}, info, until_epoch=6.0)
    assert (
        whole["curve"] == curve
        and whole["stopped"] == "success_plateau"
        and whole["best_step"] == 40
    )


def test_results_md_states_the_long_rows_and_their_curves_as_fig4_json_records_them():
    from ptzlab.base.runtime import assets_dir, repo_root
    from ptzlab.paper.results import load_fig4

    results = load_fig4(assets_dir() / "results" / "fig4.json")
    text = (repo_root() / "docs" / "results.md").read_text()
    if not any(r["name"].endswith(fig4_long.LONG_SUFFIX) for r in results["policies"]):
        assert "| row | epoch | step |" not in text  # no curves without the file's rows
    else:
        assert fig4_long.long_table(results) in text
        assert fig4_long.curve_table(results) in text


def test_the_curve_table_shows_whole_epochs_and_the_last_validation():
    point = {"train_loss": 0.5, "val_loss": 0.4, "val_success": 0.6, "val_success_mean": 0.55}
    curve = [{**point, "step": 10 * i, "epoch": 0.5016 * i} for i in range(1, 8)]
    rows = {
        "policies": [{"name": "30k_lstm_5_long", "train": {"curve": curve}}, {"name": "30k_lstm_5"}]
    }
    table = fig4_long.curve_table(rows).splitlines()
    assert [line.split(" | ")[1] for line in table[2:]] == ["1.0", "2.0", "3.0", "3.5"]
    assert fig4_long.curve_table({"policies": [{"name": "30k_lstm_5"}]}) == ""


def test_a_search_long_row_sits_after_its_search_row_in_panel_c_beside_its_long_row():
    from ptzlab.paper.fig4.search import panel_c_records
    from ptzlab.paper.plots import fig4c_rows, search_label

    def row(name, panel="c"):
        return {"name": name, "panel": panel, "data": "30k", "max_len": 5, "encoder": None}

    long_search = row("30k_lstm_5_search_long")
    long_search["train"] = {"config": {"search": {"label": "turn_left", "share": 0.3}}}
    results = {
        "policies": [
            long_search,
            row("60k_lstm_5_search"),
            row("30k_lstm_5_search"),
            row("30k_lstm_5_long", panel="a"),
        ]
    }
    assert [r["name"] for r in panel_c_records(results)] == [
        "30k_lstm_5_search",
        "30k_lstm_5_search_long",
        "60k_lstm_5_search",
    ]
    (pair,) = [(r["name"], b["name"]) for r, b in fig4c_rows(results) if b is not None]
    assert pair == (
        "30k_lstm_5_search_long",
        "30k_lstm_5_long",
    )  # the light bar: no search, same rule
    assert search_label(long_search) == (
        "end-to-end, 30k, L=5 + search pairs (turn left, share 0.3), stopped on validation success"
    )
    assert not search_label(row("30k_lstm_5_search")).endswith("validation success")
